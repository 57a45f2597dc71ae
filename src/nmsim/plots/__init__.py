"""nmsim.plots."""
