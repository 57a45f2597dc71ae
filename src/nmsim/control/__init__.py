"""nmsim.control."""
