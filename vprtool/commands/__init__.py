"""The bodies of the ``vprtool`` commands, one module per group (:mod:`.inspect`, :mod:`.data`,
:mod:`.chain`), their shared options (:mod:`.common`) and the help polish (:mod:`.help`).
:mod:`vprtool.cli` builds the app and registers them.
"""
