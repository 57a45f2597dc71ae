"""Musculotendon paths: lengths lmt(q) and moment arms R(q) = -d lmt/dq ((14)-(15) or polynomial)."""

from nmsim.geometry.paths import PathTable, build_path_table, moment_arms, musculotendon_lengths, path_eval

__all__ = ["PathTable", "build_path_table", "moment_arms", "musculotendon_lengths", "path_eval"]
