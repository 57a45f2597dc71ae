"""Command-line interface (``nmsim``)."""
