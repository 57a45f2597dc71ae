"""Reproduce Section 5 of Rengifo et al. (2010): four closed-loop runs and Figs. 10-13.

The paper's scenario: motion (16) with ``tm = 3 s``, simulated over 0-5 s, with
the force-sharing criteria (20), (21) (``alpha = 1/3``), (25) and (27).
:func:`reproduce` writes into ``out_dir``:

- ``c20.nc``, ``c21.nc``, ``c25.nc``, ``c27.nc``: the results (NetCDF);
- ``fig10_forces_c21.png``, ``fig11_forces_c27.png``: forces and envelopes;
- ``fig12_activations.png``: activations, (21) dashed vs (27) solid;
- ``fig13_elbow_error.png``: elbow tracking error, (21) dashed vs (27) solid;
- ``summary.json``: :func:`nmsim.analysis.summarize` of each run, plus ``settings``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

__all__ = ["reproduce", "CRITERIA", "TM", "DURATION", "ALPHA", "RESULT_FILES", "FIGURE_FILES"]

#: The paper's criteria, in the order they are run.
CRITERIA = (20, 21, 25, 27)
#: Half period of motion (16), s (Section 5: "tm has been fixed to 3.0 sec").
TM = 3.0
#: Simulated time, s (the time axis of Figs. 10-13).
DURATION = 5.0
#: Shift of criterion (21) (Section 5: alpha = 1/3).
ALPHA = 1.0 / 3.0
#: Result file of each criterion.
RESULT_FILES = {c: f"c{c}.nc" for c in CRITERIA}
#: Figure files.
FIGURE_FILES = ("fig10_forces_c21.png", "fig11_forces_c27.png", "fig12_activations.png",
                "fig13_elbow_error.png")
SUMMARY_FILE = "summary.json"

#: Options fixed by the scenario, which ``simulate_options`` may not override.
_FIXED = ("criterion", "alpha", "tm", "duration", "trajectory", "progress")


def _jsonable(value):
    """An option value as plain JSON types (arrays and tuples to lists, else str)."""
    import numpy as np

    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, (np.generic, np.ndarray, tuple, list)):
        return np.asarray(value).tolist()
    return str(value)


def _write_json(obj, path: Path, *, force: bool) -> Path:
    """Write JSON atomically (temporary file then rename), refusing to overwrite unless force."""
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass force=True (CLI: --force) to overwrite it")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
        with os.fdopen(fd, "w") as fh:
            json.dump(obj, fh, indent=2, sort_keys=False)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def reproduce(out_dir, *, force=False, progress=True, model="rengifo2010", **simulate_options) -> dict:
    """Run the paper's scenario (``tm = 3 s``, 0-5 s) with criteria (20), (21)
    (``alpha = 1/3``), (25), (27) and write results, figures and ``summary.json``
    into ``out_dir`` (created if missing).

    Every target file is checked before anything runs: if one exists and
    ``force`` is false, ``FileExistsError`` is raised at once. ``progress``
    shows a tqdm bar over the four runs and the figures. ``simulate_options``
    (e.g. ``kp``, ``kd``, ``inner_loop``, ``backend``, ``save_every``) go to
    :func:`nmsim.simulate`; the scenario's ``criterion``, ``alpha``, ``tm``,
    ``duration`` are fixed. Returns the summary dict (as written to JSON):
    ``{"settings": {...}, "20": {...}, "21": {...}, "25": {...}, "27": {...}}``.
    """
    if not isinstance(force, bool):
        raise TypeError(f"force must be True or False, got {force!r}")
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be True or False, got {progress!r}")
    fixed = sorted(set(simulate_options) & set(_FIXED))
    if fixed:
        raise TypeError(f"reproduce() fixes {', '.join(fixed)} (the paper's scenario); "
                        "use nmsim.simulate for other values")
    # validate every option before creating anything (a typo costs nothing)
    import inspect

    from nmsim.models.loader import load_model
    from nmsim.simulation.api import BACKENDS, simulate as _simulate
    from nmsim.simulation.settings import make_settings

    allowed = set(inspect.signature(_simulate).parameters) - {"model", "progress", *_FIXED}
    unknown = sorted(set(simulate_options) - allowed)
    if unknown:
        raise TypeError(f"reproduce() got unexpected keyword argument(s) {', '.join(map(repr, unknown))}")
    opts = dict(simulate_options)
    backend = opts.pop("backend", "compiled")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    model = load_model(model)
    make_settings(model.n_joints, criterion=27, tm=TM, duration=DURATION, **opts)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} exists and is not a directory")
    targets = [out / f for f in (*RESULT_FILES.values(), *FIGURE_FILES, SUMMARY_FILE)]
    if not force:
        existing = [p.name for p in targets if p.exists()]
        if existing:
            more = f" and {len(existing) - 3} more" if len(existing) > 3 else ""
            raise FileExistsError(f"{out}: {', '.join(existing[:3])}{more} exist{'s' if len(existing) == 1 else ''}; "
                                  "pass force=True (CLI: --force) to overwrite")
    out.mkdir(parents=True, exist_ok=True)

    from tqdm import tqdm

    from nmsim import __version__
    from nmsim.analysis.summary import summarize
    from nmsim.io.dataset import write_netcdf
    from nmsim.plots import closed_loop as plots
    from nmsim.simulation.api import simulate

    model_label = model if isinstance(model, (str, os.PathLike)) else getattr(model, "name", repr(model))
    summary: dict = {"settings": {
        "nmsim_version": __version__,
        "model": str(model_label),
        "tm_s": TM,
        "duration_s": DURATION,
        "alpha_21": ALPHA,
        "criteria": list(CRITERIA),
        "simulate_options": {k: _jsonable(v) for k, v in simulate_options.items()},
    }}
    results = {}
    bar = tqdm(total=len(CRITERIA) + 1, desc="reproduce", unit="step", disable=not progress)
    try:
        for c in CRITERIA:
            bar.set_postfix_str(f"criterion ({c})")
            ds = simulate(model, criterion=c, alpha=ALPHA if c == 21 else None, tm=TM,
                          duration=DURATION, progress=False, **simulate_options)
            write_netcdf(ds, out / RESULT_FILES[c], force=force)
            results[c] = ds
            summary[str(c)] = summarize(ds)
            summary[str(c)]["run_settings"] = json.loads(ds.attrs["settings"])
            bar.update(1)
        bar.set_postfix_str("figures")
        plots.force_figure(results[21], out / FIGURE_FILES[0],
                           "Fig. 10: forces, criterion (21), $\\alpha$ = 1/3")
        plots.force_figure(results[27], out / FIGURE_FILES[1], "Fig. 11: forces, criterion (27)")
        labels = ("criterion (21)", "criterion (27)")
        plots.activation_figure(results[21], results[27], out / FIGURE_FILES[2], labels=labels,
                                title="Fig. 12: muscular activations")
        plots.tracking_error_figure(results[21], results[27], out / FIGURE_FILES[3], labels=labels,
                                    title="Fig. 13: elbow position tracking error")
        _write_json(summary, out / SUMMARY_FILE, force=force)
        bar.update(1)
    finally:
        bar.close()
    return summary
