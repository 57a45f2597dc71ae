"""nmsim: closed-loop neuromusculoskeletal simulation.

Implements Rengifo, Aoustin, Plestan & Chevallereau (2010), J. Biomech. Eng.
132(4): Hill-type musculotendon units, the instantaneous force envelope, and a
cascade controller with a per-step force-sharing quadratic program, on any
revolute tree with constant or polynomial muscle paths (the paper's two-joint
six-muscle arm and a three-joint arm are built in).

The public names (``simulate``, ``simulate_batch``, ``forward``, ``load_model``, ``Model``,
``summarize``, ``write_netcdf``, ``read_netcdf``, the errors) and the
subpackages are imported on first use, so ``import nmsim`` (and the ``nmsim``
command's checks of its options and output paths) stays cheap.
"""

__version__ = "0.3.0"

import importlib as _importlib
import importlib.util as _importlib_util
import os as _os
import sys as _sys

#: Public name -> module that defines it.
_LAZY = {
    "Model": "nmsim.models",
    "load_model": "nmsim.models",
    "ModelFileError": "nmsim.errors",
    "NmsimError": "nmsim.errors",
    "simulate": "nmsim.simulation.api",
    "simulate_batch": "nmsim.simulation.batch",
    "forward": "nmsim.simulation.forward",
    "static_optimization": "nmsim.analysis.static_optimization",
    "track": "nmsim.analysis.track",
    "inverse_dynamics": "nmsim.analysis.inverse_dynamics",
    "read_external_loads": "nmsim.io.external_loads",
    "summarize": "nmsim.analysis.summary",
    "write_netcdf": "nmsim.io.dataset",
    "read_netcdf": "nmsim.io.dataset",
    "SampledTrajectory": "nmsim.control.trajectory",
    "ReachingTrajectory": "nmsim.control.trajectory",
    "PaperTrajectory": "nmsim.control.trajectory",
    "HandReach": "nmsim.control.reaching",
    "reach": "nmsim.control.reaching",
    "PointForce": "nmsim.simulation.perturbation",
    "ForceField": "nmsim.simulation.perturbation",
    "CoordinateTorque": "nmsim.simulation.perturbation",
    "UserCriterion": "nmsim.control.force_sharing.criteria",
    "criterion_terms": "nmsim.control.force_sharing.criteria",
}

__all__ = sorted(_LAZY) + ["__version__"]


def _running_as_command() -> bool:
    """True when this process is the ``nmsim`` command (console script or ``python -m nmsim``)."""
    argv0 = _os.path.basename(_sys.argv[0]) if _sys.argv else ""
    orig = getattr(_sys, "orig_argv", [])
    return argv0 == "nmsim" or any(orig[i:i + 2] == ["-m", "nmsim"] for i in range(len(orig)))


def _exit_interrupted(signum=None, frame=None):
    """SIGINT while the ``nmsim`` command is still importing: one line, exit 130,
    no traceback. Installed below for the command only; ``nmsim.cli.main.main``
    puts Python's own handler back as soon as it starts."""
    print("nmsim: interrupted", file=_sys.stderr)
    raise SystemExit(130)


if _running_as_command():
    import signal as _signal

    try:
        if _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:
            _signal.signal(_signal.SIGINT, _exit_interrupted)
    except ValueError:   # not the main thread
        pass

try:
    from nmsim import _jit_cache

    _jit_cache.configure()  # before any compiled module is imported
except KeyboardInterrupt:
    if not _running_as_command():
        raise
    _exit_interrupted()


def __getattr__(name):
    if name in _LAZY:
        value = getattr(_importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if not name.startswith("_") and _importlib_util.find_spec(f"nmsim.{name}") is not None:
        return _importlib.import_module(f"nmsim.{name}")
    raise AttributeError(f"module 'nmsim' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
