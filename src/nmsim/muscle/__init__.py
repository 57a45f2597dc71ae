"""Hill-type musculotendon units: curves (4), (5), (8); activation (1);
contraction (2), (9)-(11); force envelope (12).

The names below are NumPy views (numba ufuncs) of the compiled laws in
:mod:`nmsim.muscle.families`. They are imported on first use (PEP 562), so that
the families, which every model load and every kernel needs, do not pay for
building the ufuncs (about 0.6 s of each fresh process's start).
"""

import importlib

_WHERE = {
    "activation": ("activation_rate", "activation_step", "excitation_for_activation"),
    "contraction": ("equilibrium_residual", "fiber_velocity", "fv_star", "output_force", "tendon_force",
                    "tendon_length"),
    "curves": ("A_MIN", "FV_MAX", "FV_MIN", "V_MAX", "V_MIN", "fl", "fp", "fv", "gcd"),
    "envelope": ("force_envelope",),
}
_MODULE_OF = {name: mod for mod, names in _WHERE.items() for name in names}

__all__ = [
    "A_MIN", "FV_MAX", "FV_MIN", "V_MAX", "V_MIN",
    "activation_rate", "activation_step", "excitation_for_activation",
    "equilibrium_residual", "fiber_velocity", "fv_star", "output_force",
    "tendon_force", "tendon_length", "fl", "fp", "fv", "gcd", "force_envelope",
]
assert sorted(__all__) == sorted(_MODULE_OF)


def __getattr__(name):
    mod = _MODULE_OF.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
