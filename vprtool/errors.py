"""One exception type per area. Messages say what is wrong and how to fix it.

They are caught only in ``vprtool.cli``, printed as one line, exit code 1.
"""

from __future__ import annotations


class VprError(Exception):
    """Base class of every error vprtool raises for bad input or environment."""


class BagError(VprError):
    """A bag cannot be opened, read, or lacks what was asked for."""


class MapError(VprError):
    """A map_server map (YAML + image) is missing or malformed."""


class DatabaseError(VprError):
    """An image database folder is missing, incomplete or incompatible."""


class ConfigError(VprError):
    """A configuration file or ``--set`` override is invalid."""


class ModelError(VprError):
    """A descriptor backbone or its weights cannot be loaded."""


class GroundTruthError(VprError):
    """A ground-truth file is malformed or does not cover a run."""


class RunError(VprError):
    """A run folder lacks results, or a pipeline stage cannot proceed."""


class SimError(VprError):
    """The simulator was given an impossible world or setting."""


class TfError(VprError):
    """A transform cannot be looked up (no path between frames, or time outside the buffer)."""
