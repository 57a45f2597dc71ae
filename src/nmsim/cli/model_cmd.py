"""``nmsim model ...``: show the built-in model files and check model files.

``nmsim model show rengifo2010 > arm.toml && nmsim model check arm.toml``
round-trips: ``show`` prints the built-in file byte for byte.
"""

from __future__ import annotations

import math

import click
import numpy as np

from nmsim.cli.main import cli
from nmsim.models.loader import BUILTIN_MODELS, builtin_text, load_model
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
def show_cmd(name: str):
    """Print the TOML text of the built-in model NAME (e.g. rengifo2010)."""
    click.echo(builtin_text(name), nl=False)


@model_group.command("check")
@click.argument("file", metavar="FILE")
def check_cmd(file: str):
    """Validate the model file FILE (or a built-in name) and summarize it."""
    model = load_model(file)
    click.echo(summary(model))


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    fmt = lambda cells: "  " + "  ".join(  # noqa: E731
        c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    return [fmt(header)] + [fmt(r) for r in rows]


def _g(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}"


def tendon_state(lmt_rest: float, lo: float, ls: float) -> str:
    """The tendon at rest with the fiber at its optimal length (lbar = 1):
    lt = lmt_rest - lo against the slack length ls and the rupture length 1.1 ls."""
    strain = (lmt_rest - lo - ls) / ls
    if math.isclose(strain, 0.0, abs_tol=1e-9):
        return "at slack"
    if strain < 0:
        return f"slack by {(-strain * ls) * 1e3:.3g} mm"
    if strain <= _RUPTURE_STRAIN + 1e-12:
        return f"stretched {strain * 100:.3g}%"
    return f"beyond rupture ({strain * 100:.3g}% > 10%)"


def summary(model: Model) -> str:
    """The one-screen summary printed by ``nmsim model check``."""
    lines = [f"model {model.name!r}  ({model.path})  OK",
             f"  gravity {_g(model.gravity)} m/s^2, angle reference {model.angle_reference!r} "
             f"({_REFERENCE[model.angle_reference]})",
             "", "segments:"]
    lines += _table(["name", "mass kg", "length m", "com m", "inertia kg m^2"],
                    [[n, _g(model.mass[i]), _g(model.length[i]), _g(model.com[i]),
                      _g(model.inertia[i])] for i, n in enumerate(model.segment_names)])
    lines += ["", "joints:"]
    lines += _table(["name", "q_rest deg"],
                    [[n, f"{np.degrees(model.q_rest[i]):.2f}"]
                     for i, n in enumerate(model.joint_names)])
    lines += ["", "muscles:"]
    lines += _table(["name", "fo N", "lo m", "ls m", "Kt", "tau_a s", "tau_d s", "lmt_rest m"],
                    [[n] + [_g(getattr(model, k)[i]) for k in
                            ("fo", "lo", "ls", "Kt", "tau_a", "tau_d", "lmt_rest")]
                     for i, n in enumerate(model.muscle_names)])
    lines += ["", "moment arms R of (14), mm (rows: joints, columns: muscles in the order above):"]
    lines += _table(["joint"] + [f"m{i + 1}" for i in range(model.n_muscles)],
                    [[n] + [f"{1e3 * r:+.1f}" if r else "0" for r in model.moment_arms[j]]
                     for j, n in enumerate(model.joint_names)])
    lines += ["", "at rest (q = q_rest): lbar_rest = (lmt_rest - ls)/lo, "
                  "the fiber length with the tendon at slack; tendon with lbar = 1:"]
    lbar = (model.lmt_rest - model.ls) / model.lo
    lines += _table(["name", "lmt_rest m", "lbar_rest", "tendon at lbar = 1"],
                    [[n, _g(model.lmt_rest[i]), f"{lbar[i]:.3f}",
                      tendon_state(model.lmt_rest[i], model.lo[i], model.ls[i])]
                     for i, n in enumerate(model.muscle_names)])
    return "\n".join(lines)
