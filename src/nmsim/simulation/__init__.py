"""Closed-loop simulation: settings, the compiled (numba) kernel and its drivers (one run, a
batch, open-loop forward runs), and the Python driver of non-compiled integrators (the oracles)."""
