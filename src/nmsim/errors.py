"""Exceptions raised at nmsim's public boundary.

Inner loops never raise: they return status codes that the boundary turns into
these exceptions (bad input) or into flags in the result (numerical events).
"""


class NmsimError(Exception):
    """Base class of nmsim's user-facing errors."""


class ModelFileError(NmsimError, ValueError):
    """A model file (or model text) is malformed. The message names the file and
    the field, on one line."""
