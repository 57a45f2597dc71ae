"""Reproduce Section 5 of Rengifo et al. (2010): four closed-loop runs and Figs. 10-13.

The paper's scenario: motion (16) with ``tm = 3 s``, simulated over 0-5 s, with
the force-sharing criteria (20), (21) (``alpha = 1/3``), (25) and (27).
:func:`reproduce` writes into ``out_dir``:

- ``c20.nc``, ``c21.nc``, ``c25.nc``, ``c27.nc``: the results (NetCDF);
- ``fig10_forces_c21.png``, ``fig11_forces_c27.png``: forces and envelopes;
- ``fig12_activations.png``: activations, (21) dashed vs (27) solid;
- ``fig13_elbow_error.png``: elbow tracking error, (21) dashed vs (27) solid;
- ``summary.json``: :func:`nmsim.analysis.summarize` of each run, plus ``settings``.

Every file goes through :func:`nmsim.io.safety.atomic_write` (temporary file,
then rename; never a target that is not a regular file), and every target is
checked before the first run starts.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["check_targets", "model_warnings", "reproduce", "CRITERIA", "TM", "DURATION", "ALPHA", "RESULT_FILES", "FIGURE_FILES"]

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
    from nmsim.io.safety import atomic_write

    def write(tmp):
        with open(tmp, "w") as fh:
            json.dump(obj, fh, indent=2, sort_keys=False)
            fh.write("\n")

    return atomic_write(path, write, force=force)


def model_warnings(model) -> tuple[str, ...]:
    """The plausibility warnings of a loaded model (one line each; none for a
    model without the ``warnings`` attribute)."""
    return tuple(str(w) for w in getattr(model, "warnings", ()) or ())


def check_targets(out_dir, *, force=False) -> Path:
    """Check every file :func:`reproduce` writes into ``out_dir`` before anything
    runs (:func:`nmsim.io.safety.check_output_target`); existing files are
    listed in one ``FileExistsError`` unless ``force``. Returns the folder."""
    from nmsim.errors import OutputExistsError
    from nmsim.io.safety import check_output_folder, check_output_target

    out = check_output_folder(out_dir)
    existing = []
    for name in (*RESULT_FILES.values(), *FIGURE_FILES, SUMMARY_FILE):
        try:
            check_output_target(out / name, force=force)
        except OutputExistsError:
            existing.append(name)
    if existing:
        more = f" and {len(existing) - 3} more" if len(existing) > 3 else ""
        what = f"{out}: {', '.join(existing[:3])}{more} exist{'s' if len(existing) == 1 else ''}"
        raise OutputExistsError(f"{what}; pass force=True to overwrite", errno=17,
                                cli_message=f"{what}; pass --force to overwrite")
    return out


def reproduce(out_dir, *, force=False, progress=True, model="rengifo2010", strict=False,
              **simulate_options) -> dict:
    """Run the paper's scenario (``tm = 3 s``, 0-5 s) with criteria (20), (21)
    (``alpha = 1/3``), (25), (27) and write results, figures and ``summary.json``
    into ``out_dir`` (created if missing).

    Every target file is checked before anything runs: if one exists and
    ``force`` is false, ``FileExistsError`` is raised at once. ``progress``
    shows a tqdm bar over the four runs and the figures. ``simulate_options``
    (e.g. ``kp``, ``kd``, ``inner_loop``, ``integrator``, ``save_every``) go to
    :func:`nmsim.simulate`; the scenario's ``criterion``, ``alpha``, ``tm``,
    ``duration`` are fixed. With ``strict=True`` a model with plausibility
    warnings (``model.warnings``) raises :class:`~nmsim.errors.ModelWarningError`
    before anything runs. Returns the summary dict (as written to JSON):
    ``{"settings": {...}, "20": {...}, "21": {...}, "25": {...}, "27": {...}}``.
    """
    if not isinstance(force, bool):
        raise TypeError(f"force must be True or False, got {force!r}")
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be True or False, got {progress!r}")
    if not isinstance(strict, bool):
        raise TypeError(f"strict must be True or False, got {strict!r}")
    fixed = sorted(set(simulate_options) & set(_FIXED))
    if fixed:
        raise TypeError(f"reproduce() fixes {', '.join(fixed)} (the paper's scenario); "
                        "use nmsim.simulate for other values")
    # validate every option before creating anything (a typo costs nothing)
    import inspect

    from nmsim.models.loader import load_model
    from nmsim.simulation.api import simulate as _simulate
    from nmsim.simulation.settings import make_settings

    params = inspect.signature(_simulate).parameters
    allowed = set(params) - {"model", "progress", *_FIXED}
    unknown = sorted(set(simulate_options) - allowed)
    if unknown:
        raise TypeError(f"reproduce() got unexpected keyword argument(s) {', '.join(map(repr, unknown))}")
    settings_params = inspect.signature(make_settings).parameters
    opts = {k: v for k, v in simulate_options.items() if k in settings_params}
    if "backend" in simulate_options:   # older simulate(): backend is checked by simulate itself
        from nmsim.simulation import api

        backends = getattr(api, "BACKENDS", ())
        if simulate_options["backend"] not in backends:
            raise ValueError(f"backend must be one of {backends}, got {simulate_options['backend']!r}")
    model_label = model if isinstance(model, (str, os.PathLike)) else getattr(model, "name", repr(model))
    model = load_model(model)
    run = make_settings(model.n_joints, criterion=27, tm=TM, duration=DURATION, **opts)
    from nmsim.io.limits import check_output_size

    check_output_size(run.n_steps, model.n_joints, model.n_muscles, save_every=run.save_every,
                      n_runs=len(CRITERIA))
    warnings = model_warnings(model)
    if strict and warnings:
        from nmsim.errors import ModelWarningError

        more = f" (and {len(warnings) - 1} more warning{'s' if len(warnings) > 2 else ''})" if len(warnings) > 1 else ""
        head = f"{model_label}: {warnings[0]}{more}"
        raise ModelWarningError(f"{head}; strict=True turns model warnings into errors",
                                cli_message=f"{head}; --strict turns model warnings into errors")
    out = check_targets(out_dir, force=force)
    out.mkdir(parents=True, exist_ok=True)

    from tqdm import tqdm

    from nmsim import __version__
    from nmsim.analysis.summary import summarize
    from nmsim.io.dataset import write_netcdf
    from nmsim.plots import closed_loop as plots
    from nmsim.simulation.api import simulate

    summary: dict = {"settings": {
        "nmsim_version": __version__,
        "model": str(model_label),
        "tm_s": TM,
        "duration_s": DURATION,
        "alpha_21": ALPHA,
        "criteria": list(CRITERIA),
        "simulate_options": {k: _jsonable(v) for k, v in simulate_options.items()},
        "model_warnings": list(warnings),
    }}
    results = {}
    bar = tqdm(total=len(CRITERIA) + 1, desc="reproduce", unit="step", disable=not progress)
    try:
        for c in CRITERIA:
            bar.set_postfix_str(f"criterion ({c})")
            extra = {"progress": False} if "progress" in params else {}
            ds = simulate(model, criterion=c, alpha=ALPHA if c == 21 else None, tm=TM,
                          duration=DURATION, **extra, **simulate_options)
            write_netcdf(ds, out / RESULT_FILES[c], force=force)
            results[c] = ds
            summary[str(c)] = summarize(ds)
            summary[str(c)]["run_settings"] = json.loads(ds.attrs["settings"])
            bar.update(1)
        bar.set_postfix_str("figures")
        plots.force_figure(results[21], out / FIGURE_FILES[0],
                           "Fig. 10: forces, criterion (21), $\\alpha$ = 1/3", force=force)
        plots.force_figure(results[27], out / FIGURE_FILES[1], "Fig. 11: forces, criterion (27)", force=force)
        labels = ("criterion (21)", "criterion (27)")
        plots.activation_figure([results[21], results[27]], out / FIGURE_FILES[2], labels=labels,
                                title="Fig. 12: muscular activations", force=force)
        plots.tracking_error_figure([results[21], results[27]], out / FIGURE_FILES[3], labels=labels,
                                    title="Fig. 13: elbow position tracking error", force=force)
        _write_json(summary, out / SUMMARY_FILE, force=force)
        bar.update(1)
    finally:
        bar.close()
    return summary
