"""Closed-loop simulation: settings, the reference (NumPy) and compiled (numba) paths."""
