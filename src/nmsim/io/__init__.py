"""Input and output: result Datasets and NetCDF files, safe output targets and
memory bounds.

Submodules are imported on first use, so that the output checks of
:mod:`nmsim.io.safety` (used by the ``nmsim`` command before any work) do not
pay for importing xarray.
"""

import importlib

_LAZY = {"VARIABLE_META": "dataset", "annotate": "dataset", "read_netcdf": "dataset",
         "records_to_dataset": "dataset", "write_netcdf": "dataset",
         "atomic_write": "safety", "check_output_target": "safety",
         "check_output_size": "limits", "estimate_run_bytes": "limits"}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f"nmsim.io.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'nmsim.io' has no attribute {name!r}")
