"""The named choices of the config (``Literal`` types), in one light module.

The modules that implement each choice import its name from here, and a test checks each
registry against it (tests/core/test_choices.py); :mod:`vprtool.config` imports only this
module, so loading a config (and ``vprtool --help``) does not import the particle filter,
numba and scipy.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["ClusterMode", "DetectorName", "Metric", "ScoreModel"]

#: How clusters become initial poses: ``thesis`` (centroid of the largest, database yaws) or
#: ``default`` (votes, yaw from the rotation, top-K hypotheses, optional scan check).
ClusterMode = Literal["thesis", "default"]
#: Every detector ``vprtool detect`` offers (config ``detect.detector``).
DetectorName = Literal["max-weight", "scan-fit", "entropy", "wfast-wslow"]
#: Descriptor distance of retrieval (config ``retrieval.metric``).
Metric = Literal["euclidean", "cosine"]
#: The filter's per-beam score (config ``filter.score_model``).
ScoreModel = Literal["field", "occlusion"]
