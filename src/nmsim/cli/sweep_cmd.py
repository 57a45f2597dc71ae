"""``nmsim sweep SPEC.toml --out RESULTS.zarr`` (a sweep on Dask, results in
Zarr) and ``nmsim sensitivity --out DIR`` (Sobol indices of the paper's claims
to the values it lost).

Exit statuses: 0 when every chunk is stored (runs that stopped early or failed
numerically are stored with their ``run_status`` and counted in the last
line); 1 when some chunks failed (the others are stored; the same command
retries them); 2 for a bad spec or option, before anything runs; 130 after
Ctrl-C (the same command resumes).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from nmsim.cli.main import EXIT_BUG, EXIT_INTERRUPTED, OneLineCommand, cli, error_line

#: Exit status when some chunks failed (the others are stored).
EXIT_CHUNKS_FAILED = EXIT_BUG


def _resumable(out, spec):
    """``(chunk_size, chunks stored, chunks)`` of the store ``out`` if it holds
    this sweep (a run resumes it), else None."""
    from nmsim.sweep import store

    if out is None:
        return None
    try:
        attrs = store.read_attrs(out)
        if attrs is None or attrs.get("spec_sha256") != spec.sha256():
            return None
        flags = store._done_flags(out)
        return int(attrs["chunk_size"]), int(flags.sum()), int(flags.size)
    except Exception:  # noqa: BLE001 - only for the plan line; the run itself checks the store
        return None


def _plan(spec, chunk_size, out=None, force=False) -> str:
    """The plan line; for a store ``out`` that the run resumes (this sweep, no
    ``force``), with the store's own chunk size and how many chunks it holds."""
    from nmsim.sweep.execute import DEFAULT_CHUNK_SIZE

    cs = chunk_size or DEFAULT_CHUNK_SIZE
    resumed = None if force else _resumable(out, spec)
    if resumed is not None and chunk_size is None:
        cs = resumed[0]
    sizes = " x ".join(str(len(p.values)) for p in spec.parameters) if spec.method == "grid" else \
        f"{spec.method}, n = {spec.n}, seed {spec.seed}"
    cross = f" x {spec.n_cross} ({', '.join(c.name for c in spec.cross)})" if spec.cross else ""
    keep = spec.output.keep
    control = float(spec.common.get("control_rate", 1000.0))
    rates = f"summaries at {control / spec.output.summary_every:g} Hz"
    if keep == "traces":
        rates += f", traces at {control / spec.output.trace_every:g} Hz"
    n_chunks = math.ceil(spec.n_runs / cs)
    stored = f" ({resumed[1]} of {resumed[2]} stored: resuming)" if resumed is not None and resumed[0] == cs else ""
    return (f"sweep: {spec.n_runs} runs ({spec.n_points} points: {sizes}{cross}) of {spec.duration:g} s, "
            f"model {spec.model.name!r}; {n_chunks} chunk{'s' if n_chunks != 1 else ''} of up to {cs} runs{stored}; "
            f"{rates}")


def _stored_chunks(out) -> tuple[int, int]:
    from nmsim.sweep import store

    try:
        attrs = store.read_attrs(out)
        if attrs is None:
            return 0, 0
        flags = store._done_flags(out)
        return int(flags.sum()), int(flags.size)
    except Exception:  # noqa: BLE001 - only for the interrupt message
        return 0, 0


def _status_counts(ds) -> str:
    status = [str(s) for s in ds["run_status"].values]
    done = sum(s == "completed" for s in status)
    stopped = sum(s.startswith("stopped") for s in status)
    failed = sum(s.startswith("failed") for s in status)
    return f"{done} completed, {stopped} stopped early, {failed} failed"


def _run(spec, out, scheduler, workers, chunk_size, force, progress):
    """Run the sweep with the CLI's handling of failures and Ctrl-C; returns the store."""
    from nmsim.sweep.execute import ChunksFailedError, run_sweep

    try:
        return run_sweep(spec, out, scheduler=scheduler, workers=workers, chunk_size=chunk_size, force=force,
                         progress=progress)
    except ChunksFailedError as exc:
        error_line(exc.cli_message)
        raise click.exceptions.Exit(EXIT_CHUNKS_FAILED) from None
    except KeyboardInterrupt:
        done, total = _stored_chunks(out)
        click.echo(f"nmsim: interrupted; {done} of {total} chunks are stored in {out}; run the same command "
                   f"again to resume", err=True)
        raise click.exceptions.Exit(EXIT_INTERRUPTED) from None


_cluster_options = [
    click.option("--scheduler", metavar="ADDRESS", default=None,
                 help="Address of a running Dask scheduler (tcp://HOST:PORT, from `dask scheduler`); "
                      "default: a local cluster."),
    click.option("--workers", type=int, default=None, metavar="N",
                 help="Worker processes of the local cluster (default: one per core)."),
    click.option("--chunk-size", type=int, default=None, metavar="K",
                 help="Runs per chunk, one compiled batch each (default 50; a resumed store keeps its own)."),
    click.option("--no-progress", is_flag=True, help="Do not show the progress bar."),
]


def _with_cluster_options(f):
    for opt in reversed(_cluster_options):
        f = opt(f)
    return f


@cli.command("sweep", cls=OneLineCommand, short_help="Run a sweep spec on Dask; results in a Zarr store.")
@click.argument("spec_path", metavar="SPEC.toml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), metavar="RESULTS.zarr",
              help="The Zarr store; the same command on the same store resumes it.")
@_with_cluster_options
@click.option("--force", is_flag=True, help="Replace a store that holds another sweep.")
@click.option("--dry-run", is_flag=True, help="Check the spec and print the plan; run nothing.")
def sweep_cmd(spec_path, out, scheduler, workers, chunk_size, no_progress, force, dry_run):
    """Run the sweep of SPEC.toml (a model, base run settings, parameters and a
    sampling plan; see docs/sweeps.md) on Dask and stream each chunk's summaries
    (and optionally traces) into RESULTS.zarr. Re-running the same command after
    a crash or Ctrl-C skips the chunks already stored."""
    from nmsim.sweep.spec import load_spec

    spec = load_spec(spec_path)
    click.echo(_plan(spec, chunk_size, out, force))
    if dry_run:
        return
    ds = _run(spec, out, scheduler, workers, chunk_size, force, not no_progress)
    click.echo(f"stored {ds.sizes['run']} runs in {out}: {_status_counts(ds)}")


@cli.command("sensitivity", cls=OneLineCommand,
             short_help="Sobol indices of the paper's claims to the values it lost.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path), metavar="DIR",
              help="Folder for sensitivity.json and sensitivity.png (created if missing).")
@click.option("--store", "store_path", type=click.Path(path_type=Path), default=None, metavar="STORE.zarr",
              help="The sweep's Zarr store (default DIR/sensitivity.zarr); resumed if it holds this sweep.")
@click.option("--spec", "spec_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="SPEC.toml", help="A Saltelli spec with [cross] criterion = [21, 27] (default: the shipped one).")
@click.option("--n", "n", type=int, default=None, help="Base sample size N of the Saltelli design (default 256).")
@_with_cluster_options
@click.option("--force", is_flag=True, help="Overwrite sensitivity.json and sensitivity.png in DIR.")
@click.option("--print-spec", is_flag=True, help="Print the shipped spec and exit.")
def sensitivity_cmd(out_dir, store_path, spec_path, n, scheduler, workers, chunk_size, no_progress, force,
                    print_spec):
    """Run the Saltelli sweep of the values Rengifo et al. (2010) lost (ra, rb, rc,
    Kt, kp, kd, angle reference; each point with criteria (21) and (27)), then
    write the first-order and total Sobol indices of the paper's outcomes (m3's
    failure window in (21), peak elbow errors of (21) and (27), their ratio) to
    DIR/sensitivity.json and DIR/sensitivity.png."""
    import tomllib

    from nmsim.io.safety import atomic_write, check_output_folder, check_output_target
    from nmsim.sweep import sensitivity as sens
    from nmsim.sweep.spec import SpecError, load_spec, spec_from_text

    if print_spec:
        click.echo(sens.paper_spec_text(), nl=False)
        return
    check_output_folder(out_dir)
    targets = [out_dir / "sensitivity.json", out_dir / "sensitivity.png"]
    for t in targets:
        check_output_target(t, force=force)
    if spec_path is None:
        text, origin, base_dir = sens.paper_spec_text(), "paper_sensitivity.toml", None
    else:
        try:
            text = spec_path.read_text(encoding="utf-8")
        except OSError as exc:
            raise SpecError(f"{spec_path}: cannot read: {exc.strerror or exc}") from None
        origin, base_dir = str(spec_path), spec_path.parent
    if n is not None:
        if n < 2:
            raise SpecError(f"--n must be an integer >= 2, got {n}")
        raw = tomllib.loads(text)
        raw.setdefault("sample", {})["n"] = int(n)
        spec = load_spec(raw, base_dir=base_dir)
    else:
        spec = spec_from_text(text, origin=origin, base_dir=base_dir)
    if spec.method != "saltelli" or [c.name for c in spec.cross] != ["criterion"] \
            or sorted(spec.cross[0].values) != [21, 27]:
        raise SpecError(f"{origin}: the sensitivity needs [sample] method = \"saltelli\" and "
                        f"[cross] criterion = [21, 27]")
    store_path = store_path or out_dir / "sensitivity.zarr"
    click.echo(_plan(spec, chunk_size, store_path))
    ds = _run(spec, store_path, scheduler, workers, chunk_size, False, not no_progress)
    click.echo(f"stored {ds.sizes['run']} runs in {store_path}: {_status_counts(ds)}")
    outcomes = sens.paper_outcomes(ds)
    indices = sens.sobol_indices(ds, outcomes)
    result = {"spec_sha256": ds.attrs["spec_sha256"], "nmsim_version": ds.attrs["nmsim_version"],
              "n_points": int(spec.n_points), "n_runs": int(spec.n_runs), "paper_window_s": list(sens.PAPER_WINDOW),
              "outcomes": {k: {"label": v[0], "unit": v[1]} for k, v in sens.OUTCOMES.items()},
              "claims_hold_fraction": sens.claims(outcomes), "indices": indices,
              "by_parameter": sens.binned(ds, outcomes)}
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(targets[0], lambda tmp: Path(tmp).write_text(json.dumps(result, indent=1) + "\n"), force=force)
    atomic_write(targets[1], lambda tmp: sens.plot_indices(indices, tmp, title=spec.name), force=force)
    names = [p.name for p in spec.parameters]
    click.echo(f"{'outcome':<48} {'mean':>8}  " + "  ".join(f"{n[:9]:>9}" for n in names) + "   (ST)")
    for key, (label, unit) in sens.OUTCOMES.items():
        e = indices[key]
        mean = f"{e['mean']:8.3g}" if "mean" in e else f"{'n/a':>8}"
        cells = ("  ".join(f"{e['ST'][p]:9.2f}" for p in names) if "ST" in e
                 else "constant" if e.get("constant") else "too few points")
        click.echo(f"{label + (f' ({unit})' if unit != '1' else ''):<48} {mean}  {cells}")
    for claim, frac in result["claims_hold_fraction"].items():
        click.echo(f"claim holds at {100 * frac:5.1f} % of points: {claim}")
    click.echo(f"wrote {targets[0]} and {targets[1]}")
