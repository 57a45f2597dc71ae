"""Skeletal dynamics (13), generalized: any tree of revolute joints in 3-D
(:mod:`nmsim.skeleton.chain`, Featherstone's CRBA and RNEA). The paper's planar
closed form is kept as a test oracle (``tests/oracles/two_link.py``)."""

from nmsim.skeleton.chain import (
    CHAIN_BAD_SIZE,
    CHAIN_NONFINITE,
    CHAIN_NOT_POSITIVE_DEFINITE,
    CHAIN_OK,
    CHAIN_STATUS_REASON,
    Chain,
    bias,
    bias_forces,
    build_chain,
    crba,
    forward_dynamics,
    forward_dynamics_py,
    inverse_dynamics,
    make_workspace,
    mass_matrix,
    rnea,
    rotation_xyz,
    workspace_size,
)

__all__ = ["CHAIN_BAD_SIZE", "CHAIN_NONFINITE", "CHAIN_NOT_POSITIVE_DEFINITE", "CHAIN_OK",
           "CHAIN_STATUS_REASON", "Chain", "bias", "bias_forces", "build_chain", "crba",
           "forward_dynamics", "forward_dynamics_py", "inverse_dynamics", "make_workspace", "mass_matrix",
           "rnea", "rotation_xyz", "workspace_size"]
