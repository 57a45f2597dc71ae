"""Skeletal dynamics (13), generalized: any tree of joint models in 3-D
(:mod:`nmsim.skeleton.joints`, :mod:`nmsim.skeleton.tree`: Featherstone's CRBA, RNEA
and ABA), with coupled and locked coordinates eliminated
(:mod:`nmsim.skeleton.reduction`); the plant uses these. :mod:`nmsim.skeleton.chain`
(revolute joints only, the plant of version 0.3) is kept as a reference for the tree's
tests. The paper's planar closed form is a test oracle (``tests/oracles/two_link.py``)."""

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
