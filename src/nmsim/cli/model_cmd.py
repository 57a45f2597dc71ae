"""``nmsim model ...``: show the built-in model files, check model files, and
import OpenSim models.

``nmsim model show rengifo2010 > arm.toml && nmsim model check arm.toml``
round-trips: ``show`` prints the built-in file byte for byte.
``nmsim model import-osim arm26.osim -o arm26.toml --box r_shoulder_elev=-0.95:0.5``
writes a format-2 file (:mod:`nmsim.io.osim_import`; needs ``nmsim[opensim]``).
"""

from __future__ import annotations

import math

import click
import numpy as np

from nmsim.cli.main import cli
from nmsim.errors import ModelFileError, OutputPathError
from nmsim.models.loader import BUILTIN_MODELS, builtin_text, load_model, model_from_text, model_to_toml
from nmsim.models.model import Model

_REFERENCE = {"hanging": "joint angles from the downward vertical",
              "horizontal": "joint angles from the horizontal"}

#: Tendon rupture strain: (2) is valid for ls <= lt <= 1.1 ls.
_RUPTURE_STRAIN = 0.1


@cli.group("model")
def model_group():
    """Show built-in model files; check a model file."""


@model_group.command("list")
def list_cmd():
    """List the built-in models."""
    for name in BUILTIN_MODELS:
        click.echo(name)


@model_group.command("show")
@click.argument("name", metavar="NAME")
@click.option("--format", "fmt", type=click.Choice(["as-is", "2"]), default="as-is", show_default=True,
              help="as-is: the built-in file byte for byte; 2: converted to model file format 2.")
def show_cmd(name: str, fmt: str):
    """Print the TOML text of the built-in model NAME (e.g. rengifo2010)."""
    if fmt == "2":
        click.echo(model_to_toml(load_model(name if name in BUILTIN_MODELS else builtin_text(name))), nl=False)
    else:
        click.echo(builtin_text(name), nl=False)


@model_group.command("import-osim")
@click.argument("osim_file", metavar="MODEL.osim", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", required=True, metavar="MODEL.toml",
              type=click.Path(dir_okay=False), help="The format-2 model file to write.")
@click.option("--box", "box", multiple=True, metavar="COORD=LO:HI",
              help="Fit the paths over LO..HI (rad or m) for coordinate COORD (repeatable; default: "
                   "sobol 60 % of each range, grid the range 0.025 rad wider on both sides). The box "
                   "is written to the file's [path_box].")
@click.option("--degree", type=click.IntRange(1, 10), default=None,
              help="Total degree of every path polynomial (default: per muscle, by held-out error).")
@click.option("--name", default=None, help="The model's name (default: the .osim model's name).")
@click.option("--sampler", type=click.Choice(["sobol", "grid"]), default="sobol", show_default=True,
              help="How OpenSim's paths are sampled: a space-filling design with held-out errors "
                   "(any number of crossed coordinates), or a regular 0.025-rad grid (the built-in arm26's).")
@click.option("--motion", "motion", default=None, type=click.Path(dir_okay=False, exists=True), metavar="FILE",
              help="Fit the paths over FILE's span (.mot/.sto/CSV) plus 10 degrees or 1 cm, within the ranges, "
                   "for every crossed coordinate --box does not give (as OpenSim 4.5's PolynomialPathFitter).")
@click.option("--drop-force", "drop_force", multiple=True, metavar="NAME",
              help="Leave out the ForceSet entry NAME (repeatable), e.g. a contact force, which is refused "
                   "otherwise; recorded in the file's [[provenance.dropped]] and warned about by every load.")
def import_osim_cmd(osim_file: str, output: str, box: tuple, degree: int | None, name: str | None,
                    sampler: str, drop_force: tuple, motion: str | None):
    """Import the OpenSim model MODEL.osim as a format-2 model file: its joints,
    couplers and locks, Thelen2003 and Millard2012 muscles with paths fitted to
    OpenSim's lengths and moment arms, passive forces and coordinate actuators
    (docs/opensim.md; a model of actuators alone, without muscles, too)."""
    from nmsim.io.osim_import import glitch_summary, import_osim, parse_box
    from nmsim.models.loader import model_from_dict

    d = import_osim(osim_file, box=parse_box(box), degree=degree, name=name, log=click.echo, sampler=sampler,
                    drop_forces=drop_force, motion=motion)
    for line in glitch_summary(d["provenance"]["glitches"]):
        click.echo(f"nmsim: warning: {line}", err=True)
    model = model_from_dict(d, origin=output)
    for w in model.warnings:
        click.echo(f"nmsim: warning: {w}", err=True)
    text = model_to_toml(model)
    try:
        with open(output, "w", encoding="utf-8") as f:
            f.write(text)
    except OSError as exc:
        raise OutputPathError(f"{output}: cannot write: {exc.strerror or exc}") from None
    click.echo(f"wrote {output}: {len(model.joints)} joints, {model.n_coordinates} coordinates, "
               f"{model.n_muscles} muscles")


@model_group.command("check")
@click.argument("file", metavar="FILE")
@click.option("--strict", is_flag=True, help="Treat plausibility warnings as errors (exit 2).")
def check_cmd(file: str, strict: bool):
    """Validate the model file FILE (or a built-in name) and summarize it."""
    model = load_model(file)
    for w in model.warnings:
        click.echo(f"nmsim: warning: {w}", err=True)
    if strict and model.warnings:
        raise ModelFileError(f"{file}: {len(model.warnings)} plausibility warning"
                             f"{'s' if len(model.warnings) > 1 else ''} (--strict)")
    click.echo(summary(model))


#: Widest line of a summary table (characters): wider tables are split into blocks of columns.
TABLE_WIDTH = 100


def _table(header: list[str], rows: list[list[str]], width: int = TABLE_WIDTH) -> list[str]:
    """A table, first column left-aligned and the others right-aligned; when
    it would be wider than ``width``, its columns after the first are split
    into blocks that fit, each block a table of its own under the first column."""
    widths = [max([len(h), *(len(r[i]) for r in rows)]) for i, h in enumerate(header)]
    blocks, line = [[]], 2 + widths[0]
    for i in range(1, len(header)):
        if blocks[-1] and line + 2 + widths[i] > width:
            blocks.append([])
            line = 2 + widths[0]
        blocks[-1].append(i)
        line += 2 + widths[i]
    out = []
    for k, cols in enumerate(blocks):
        keep = [0] + cols
        fmt = lambda cells: "  " + "  ".join(  # noqa: E731
            cells[i].ljust(widths[i]) if i == 0 else cells[i].rjust(widths[i]) for i in keep)
        out += ([""] if k else []) + [fmt(header)] + [fmt(r) for r in rows]
    return out


def _g(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}"


def tendon_state(lmt: float, lo: float, ls: float, lt: float | None = None) -> str:
    """The tendon at ``lmt`` with the fiber at its optimal length (lbar = 1):
    its length ``lt`` (default ``lmt - lo``, zero pennation; the family's
    ``tendon_length`` otherwise) against the slack length ls and the rupture
    length 1.1 ls (the kernel's stop rule for every family)."""
    strain = ((lmt - lo if lt is None else lt) - ls) / ls
    if math.isclose(strain, 0.0, abs_tol=1e-9):
        return "at slack"
    if strain < 0:
        return f"slack by {(-strain * ls) * 1e3:.3g} mm"
    if strain <= _RUPTURE_STRAIN + 1e-12:
        return f"stretched {strain * 100:.3g}%"
    return f"beyond rupture ({strain * 100:.3g}% > 10%)"


def _vec(v, scale=1.0, digits=4) -> str:
    return "[" + ", ".join(_g(scale * float(x), digits) for x in v) + "]"


def summary(model: Model) -> str:
    """The one-screen summary printed by ``nmsim model check``."""
    fmt = f"format {model.file_format}"
    if model.angle_reference:
        fmt += f", angle reference {model.angle_reference!r} ({_REFERENCE[model.angle_reference]})"
    lines = [f"model {model.name!r}  ({model.path})  OK",
             f"  {fmt};", f"  gravity {_vec(model.gravity)} m/s^2",
             "", "segments:"]
    lines += _table(["name", "mass kg", "com m", "inertia kg m^2 (Ixx Iyy Izz Ixy Ixz Iyz)"],
                    [[sg.name, _g(sg.mass), _vec(sg.com), _vec(sg.inertia, digits=3)] for sg in model.segments])
    lines += ["", "joints (a tree, from the root outwards):"]
    lines += _table(["name", "parent", "origin m", "axis", "q_rest deg", "range deg"],
                    [[j.name, j.parent, _vec(j.origin), _vec(j.axis, digits=3), f"{np.degrees(j.q_rest):.2f}",
                      _vec(j.range, scale=180 / math.pi, digits=4)] for j in model.joints])
    families = list(dict.fromkeys(m.family for m in model.muscles))
    for fam in families:   # one table per family: each its own parameters
        group = [m for m in model.muscles if m.family == fam]
        keys = list(dict.fromkeys(k for m in group for k in m.params))
        cell = lambda m, k: _g(m.params[k]) if k in m.params else "-"   # noqa: E731
        same = [k for k in keys if len(group) > 1 and len({cell(m, k) for m in group}) == 1]
        lines += ["", f"muscles, family {fam}:"]
        lines += _table(["name", "path"] + [k for k in keys if k not in same],
                        [[m.name, m.path.type] + [cell(m, k) for k in keys if k not in same] for m in group])
        if same:
            import textwrap

            text = "same for every muscle: " + ", ".join(f"{k}\u00a0{cell(group[0], k)}" for k in same)
            lines += [w.replace("\u00a0", " ") for w in textwrap.wrap(text, width=TABLE_WIDTH, initial_indent="  ",
                                                                       subsequent_indent="    ")]
    R = model.moment_arms(model.q_rest)
    lines += ["", "moment arms R(q_rest) = -d lmt/dq, mm (rows: joints, columns: muscles):"]
    lines += _table(["joint"] + list(model.muscle_names),
                    [[n] + [f"{1e3 * r:+.1f}" if r else "0" for r in R[j]]
                     for j, n in enumerate(model.joint_names)])
    lmt = model.musculotendon_lengths(model.q_rest)
    # the family contract: fo, lo, ls are every family's first three parameters, and the
    # pennation geometry is the family's (nmsim.muscle.families.dispatch)
    from nmsim.muscle.families import dispatch
    from nmsim.simulation.data import pack_model

    pk = pack_model(model)
    lo, ls = model.lo, model.ls
    lbar = [dispatch.fiber_length_for_tendon(pk.family[i], lmt[i], ls[i], pk.mus[i]) for i in range(model.n_muscles)]
    lt1 = [dispatch.tendon_length(pk.family[i], lmt[i], 1.0, pk.mus[i]) for i in range(model.n_muscles)]
    if model.n_muscles:
        lines += ["", "at rest (q = q_rest): lbar_rest, the fiber length (/lo) with the tendon at slack;",
                  "the tendon with lbar = 1 (pennation included):"]
    lines += [] if not model.n_muscles else _table(["name", "lmt m", "lbar_rest", "tendon at lbar = 1"],
                    [[n, _g(lmt[i]), f"{lbar[i]:.3f}", tendon_state(lmt[i], lo[i], ls[i], lt1[i])]
                     for i, n in enumerate(model.muscle_names)])
    box = [(j.name, b) for j, b in zip(model.joints, model.path_box) if np.all(np.isfinite(b))]
    if box:
        lines += ["", "paths valid in path_box: " + ", ".join(f"{n} [{b[0]:.4g}, {b[1]:.4g}] rad"
                                                              for n, b in box)]
    prov = model.provenance
    if prov is not None:
        lines += [f"imported from {prov['source']} (sha256 {prov['source_sha256'][:12]}...) by {prov['importer']},",
                  f"  OpenSim {prov['opensim_version']}; {len(prov['glitches'])} glitch pair(s) left out",
                  "path fit residuals (max; mm):" if prov["fits"] else "no paths fitted (no muscles)"]
        lines += [] if not prov["fits"] else _table(["muscle", "degree", "lmt", "moment arms"],
                        [[f["muscle"], str(f["degree"]), f"{f['lmt_max'] * 1e3:.3f}",
                          ", ".join(f"{k} {v * 1e3:.3f}" for k, v in f["r_max"].items())]
                         for f in prov["fits"]])
    if model.warnings:
        lines += ["", f"{len(model.warnings)} plausibility warning(s): see above (stderr)"]
    return "\n".join(lines)
