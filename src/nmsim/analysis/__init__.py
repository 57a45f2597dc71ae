"""nmsim.analysis: numbers drawn from result Datasets (tracking errors, envelope
violations, activation saturation, QP statistics), for single runs and batches."""

from nmsim.analysis.summary import (
    batch_member,
    envelope_text,
    is_batch,
    muscle_fo,
    out_of_envelope_windows,
    summarize,
    summary_lines,
    window_overlap,
)

__all__ = ["batch_member", "envelope_text", "is_batch", "muscle_fo", "out_of_envelope_windows",
           "summarize", "summary_lines", "window_overlap"]
