"""nmsim.analysis: numbers drawn from result Datasets (tracking errors, envelope
violations, activation saturation, QP statistics)."""

from nmsim.analysis.summary import muscle_fo, out_of_envelope_windows, summarize, window_overlap

__all__ = ["muscle_fo", "out_of_envelope_windows", "summarize", "window_overlap"]
