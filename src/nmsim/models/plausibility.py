"""Plausibility warnings for a loaded model: valid, but probably not meant.

A model file that passes validation can still hold a number in the wrong unit
(``tau_a = 40``: milliseconds given as seconds) or a structure that cannot do
what a musculoskeletal model is for (a joint no muscle can turn one way). Such
findings are warnings, not errors: :func:`plausibility_warnings` returns them as
one-line strings ``"<file>: <field> = <value> <unit> is outside the plausible
range <range> (did you give <unit>?)"``, and the loader stores them in
``Model.warnings``.

Ranges (sources in ``docs/models.md``):

- activation and deactivation time constants ``tau_a``, ``tau_d``: 5-200 ms
  (Zajac 1989; Winters & Stark 1988: activation 10-60 ms, deactivation up to
  about 200 ms);
- optimal fiber length ``lo`` and tendon slack length ``ls``: 5 mm - 0.5 m
  (the same ranges apply to family ``thelen2003``'s OpenSim names:
  ``activation_time_constant``, ``deactivation_time_constant``,
  ``optimal_fiber_length``, ``tendon_slack_length``, ``max_isometric_force``)
  (limb muscles have fibers and tendons of a few centimetres to a few tens of
  centimetres, e.g. Holzbaur et al. 2005, Delp et al. 1990; the sartorius fiber,
  about 0.58 m in Delp et al. 1990, is the known exception);
- maximal isometric force ``fo``: at most 1e4 N per muscle (the strongest
  single human muscles, e.g. soleus or the vasti, are a few thousand newtons);
- moment arms: ``|r| <= 0.15 m`` (limb moment arms are a few centimetres; the
  largest, e.g. the hip abductors or brachioradialis, stay below 0.1 m);
  constant paths are checked as written, polynomial paths at ``q_rest`` and at
  the corners of the joint ranges they cross (of the ``path_box`` where the file
  gives one: the paths are valid only there);
- joint angles: ``|q_rest|`` and both ends of ``range`` at most 2 pi rad (a larger
  angle is usually degrees).

Structural warnings: a joint whose ``q_rest`` is outside its ``path_box``, a
joint that no muscle can turn in one direction at
``q_rest`` (no positive, or no negative, moment arm), and a muscle that crosses
no joint (all its moment arms zero at ``q_rest`` and at the range corners).

>>> from nmsim.models.loader import load_model
>>> plausibility_warnings(load_model("arm3"))
()
"""

from __future__ import annotations

import itertools
import math

import numpy as np

__all__ = ["LENGTH_RANGE", "MAX_ANGLE", "MAX_FO", "MAX_MOMENT_ARM", "TAU_RANGE",
           "plausibility_warnings"]

#: s, activation/deactivation time constants of (1): Zajac (1989); Winters & Stark (1988).
TAU_RANGE = (0.005, 0.200)
#: m, optimal fiber length lo and tendon slack length ls.
LENGTH_RANGE = (0.005, 0.5)
#: N, largest plausible maximal isometric force of one muscle.
MAX_FO = 1e4
#: m, largest plausible |moment arm|.
MAX_MOMENT_ARM = 0.15
#: rad, largest plausible |joint angle| (q_rest and range bounds).
MAX_ANGLE = 2.0 * math.pi
#: m: the largest plausible translational coordinate (OpenSim's pelvis translations span +-5 m).
MAX_TRANSLATION = 100.0

#: Sample at most this many coordinates' range corners per polynomial path
#: (2^k postures); beyond it, each coordinate's ends are sampled separately.
_MAX_CORNER_COORDINATES = 10


def _num(x: float) -> str:
    return f"{x:.4g}"


def _item(kind: str, i: int, name: str) -> str:
    """``muscles[2](m3_elbow_flexor)``, as the error messages write it."""
    if isinstance(name, str) and name.strip() and len(name) <= 40 and name.isprintable():
        return f"{kind}[{i}]({name})"
    return f"{kind}[{i}]"


def _hint(x: float, ok, units) -> str:
    """``" (did you give ms?)"`` when ``x`` read in one of ``units`` (name, factor
    to SI) would be plausible."""
    fits = [u for u, f in units if math.isfinite(x) and ok(x * f)]
    return f" (did you give {' or '.join(fits)}?)" if fits else ""


def _in(lo, hi):
    return lambda v: lo <= v <= hi


def _abs_le(hi):
    return lambda v: abs(v) <= hi


#: The parameters each range applies to, by their names in the families
#: (rengifo2010's short names, thelen2003's OpenSim property names).
_TAU_KEYS = ("tau_a", "tau_d", "activation_time_constant", "deactivation_time_constant")
_LENGTH_KEYS = ("lo", "ls", "optimal_fiber_length", "tendon_slack_length")
_FO_KEYS = ("fo", "max_isometric_force")

_MS = (("ms", 1e-3),)
_CM_MM = (("cm", 1e-2), ("mm", 1e-3))
_DEG = (("degrees", math.pi / 180.0),)


def _outside(file, field, x, unit, rng, ok, units=()) -> str | None:
    if ok(x):
        return None
    return (f"{file}: {field} = {_num(x)} {unit} is outside the plausible range {rng}"
            f"{_hint(x, ok, units)}")


def _parameter_warnings(model, file) -> list[str]:
    out = []
    tau_ok, len_ok = _in(*TAU_RANGE), _in(*LENGTH_RANGE)
    tau_rng = f"{TAU_RANGE[0] * 1e3:g}-{TAU_RANGE[1] * 1e3:g} ms"
    len_rng = f"{LENGTH_RANGE[0] * 1e3:g} mm-{LENGTH_RANGE[1]:g} m"
    for i, m in enumerate(model.muscles):
        where = _item("muscles", i, m.name)
        p = m.params
        checks = [(k, "s", tau_rng, tau_ok, _MS) for k in _TAU_KEYS]
        checks += [(k, "m", len_rng, len_ok, _CM_MM) for k in _LENGTH_KEYS]
        checks += [(k, "N", f"fo <= {MAX_FO:g} N", lambda v: v <= MAX_FO, ()) for k in _FO_KEYS]
        for key, unit, rng, ok, units in checks:
            if key in p:
                w = _outside(file, f"{where}.{key}", float(p[key]), unit, rng, ok, units)
                if w:
                    out.append(w)
    from nmsim.models.schema import INERTIA_RTOL, principal_moments

    for k, g in enumerate(model.segments):
        lam, scale = principal_moments(g.inertia)
        if lam[0] + lam[1] < lam[2] - INERTIA_RTOL * float(np.sum(lam)):
            out.append(f"{file}: {_item('segments', k, g.name)}.inertia: principal moments "
                       f"[{', '.join(_num(v) for v in lam * scale)}] kg m^2 break the triangle inequality "
                       f"I1 + I2 >= I3 (no rigid body has them; the dynamics use them as given)")
    limits = {"rad": (_abs_le(MAX_ANGLE), "|q| <= 2 pi rad", _DEG),
              "m": (_abs_le(MAX_TRANSLATION), f"|q| <= {MAX_TRANSLATION:g} m", _CM_MM)}
    for where, c in _coordinate_items(model):
        if c.name not in model.coordinate_names:   # coupled or locked: its file range is never used
            continue
        ok, rng, units = limits[c.unit]
        w = _outside(file, f"{where}.q_rest", float(c.q_rest), c.unit, rng, ok, units)
        if w:
            out.append(w)
        for k, bound in enumerate(c.range):
            w = _outside(file, f"{where}.range[{k}]", float(bound), c.unit, rng, ok, units)
            if w:
                out.append(w)
    return out


def _coordinate_items(model):
    """``(where, Coordinate)`` of every coordinate of the file: ``joints[k](name)``
    for a one-coordinate joint's, ``joints[k](joint).coordinates[m](name)`` otherwise."""
    for k, jt in enumerate(model.joints):
        if jt.type in ("revolute", "prismatic"):
            yield _item("joints", k, jt.name), jt.coordinates[0]
        else:
            for m, c in enumerate(jt.coordinates):
                yield f"{_item('joints', k, jt.name)}.{_item('coordinates', m, c.name)}", c


def _coordinate_where(model) -> list:
    """The file location of each independent coordinate (:attr:`Model.coordinates` order)."""
    where = {c.name: w for w, c in _coordinate_items(model)}
    return [where[n] for n in model.coordinate_names]


def _bounds(model, c) -> np.ndarray:
    """Joint ``c``'s ``path_box`` where the file gives one, else its range."""
    box = model.path_box[c]
    return box if np.all(np.isfinite(box)) else model.q_range[c]


def _sample_postures(model, cols) -> np.ndarray:
    """q_rest, and the corners of the path boxes (or ranges) of joints ``cols``
    (others at q_rest)."""
    q0 = np.array(model.q_rest, dtype=float)
    rows = [q0]
    if len(cols) <= _MAX_CORNER_COORDINATES:
        for corner in itertools.product(*(_bounds(model, c) for c in cols)):
            q = q0.copy()
            q[list(cols)] = corner
            rows.append(q)
    else:
        for c in cols:
            for bound in _bounds(model, c):
                q = q0.copy()
                q[c] = bound
                rows.append(q)
    return np.array(rows).reshape(-1, model.n_joints)


def _posture(model, q, cols) -> str:
    return "(" + ", ".join(f"{model.coordinate_names[c]} = {_num(q[c])}" for c in cols) + ")"


def _path_warnings(model, file) -> tuple[list[str], set[int]]:
    """Moment-arm magnitudes and non-positive lengths; also the muscles that
    cross no joint (returned as a set of indices)."""
    out: list[str] = []
    idle: set[int] = set()
    jidx = {n: k for k, n in enumerate(model.coordinate_names)}
    r_ok, r_rng = _abs_le(MAX_MOMENT_ARM), f"|r| <= {MAX_MOMENT_ARM:g} m"
    for i, m in enumerate(model.muscles):
        where = _item("muscles", i, m.name)
        p = m.path
        if p.type == "constant":
            for jn, r in p.moment_arms.items():
                field = (f"moment_arms[{jidx[jn]}][{i}]" if model.file_format == 1
                         else f"{where}.path.moment_arms.{jn}")
                w = _outside(file, field, float(r), "m", r_rng, r_ok, _CM_MM)
                if w:
                    out.append(w)
            if all(r == 0.0 for r in p.moment_arms.values()):
                idle.add(i)
            continue
        cols = [jidx[c] for c in p.coordinates]
        corners = ("path_box corners" if any(np.all(np.isfinite(model.path_box[c])) for c in cols)
                   else "range corners")
        Q = _sample_postures(model, cols)
        with np.errstate(all="ignore"):
            R = np.asarray(model.moment_arms(Q))[:, :, i]        # (P, n_joints)
            L = np.asarray(model.musculotendon_lengths(Q))[:, i]  # (P,)
        if np.all(R == 0.0):
            idle.add(i)
        for c in cols:
            r = R[:, c]
            bad = ~np.isfinite(r)
            k = int(np.argmax(bad)) if bad.any() else int(np.argmax(np.abs(r)))
            if bad.any() or not r_ok(r[k]):
                hint = "" if bad.any() else _hint(float(r[k]), r_ok, _CM_MM)
                out.append(f"{file}: {where}.path: the moment arm about {model.coordinate_names[c]!r} "
                           f"reaches {_num(r[k])} m at q = {_posture(model, Q[k], cols)} "
                           f"(checked at q_rest and the {corners}), outside the plausible "
                           f"range {r_rng}{hint}")
        bad = ~(L > 0.0)
        if bad.any():
            k = int(np.argmax(bad))
            out.append(f"{file}: {where}.path: the musculotendon length is {_num(L[k])} m at "
                       f"q = {_posture(model, Q[k], cols)}, not a positive length (check the "
                       f"coefficients and the joint {'path boxes' if corners[0] == 'p' else 'ranges'})")
    return out, idle


def _structure_warnings(model, file, idle) -> list[str]:
    out = []
    where = _coordinate_where(model)
    for j, c in enumerate(model.coordinates):
        lo, hi = model.path_box[j]
        if not lo <= c.q_rest <= hi:
            out.append(f"{file}: {where[j]}.q_rest = {_num(c.q_rest)} {c.unit} is "
                       f"outside path_box [{_num(lo)}, {_num(hi)}] {c.unit}, where the paths are valid")
    with np.errstate(all="ignore"):
        R0 = np.asarray(model.moment_arms(np.array(model.q_rest, dtype=float)))
    crossed = set()
    for m in model.muscles:
        crossed |= set(m.path.moment_arms if m.path.type == "constant" else m.path.coordinates)
    for j, c in enumerate(model.coordinates):
        if c.name not in crossed:
            continue
        missing = [d for d, has in (("positive", np.any(R0[j] > 0.0)),
                                    ("negative", np.any(R0[j] < 0.0))) if not has]
        if missing:
            which = " or ".join(missing)
            out.append(f"{file}: {where[j]}: no muscle can turn it in the "
                       f"{which} direction at q_rest (no {which} moment arm)")
    driven = {a.coordinate for a in model.actuators if a.type == "coordinate"}
    free = [n for n in model.coordinate_names if n not in crossed and n not in driven]
    if free:
        out.append(f"{file}: no muscle crosses {', '.join(free)}: their generalized forces must come "
                   f"from actuators or external loads")
    for i in sorted(idle):
        out.append(f"{file}: {_item('muscles', i, model.muscles[i].name)}: crosses no joint "
                   f"(all its moment arms are zero), so it produces no torque")
    return out


def plausibility_warnings(model) -> tuple[str, ...]:
    """One-line warnings about values outside the plausible ranges of the module
    docstring, and about the model's structure; ``()`` when none. Each names
    the file (``model.path``), the field and the value."""
    file = model.path or "<model>"
    out = _parameter_warnings(model, file)
    paths, idle = _path_warnings(model, file)
    out += paths
    out += _structure_warnings(model, file, idle)
    for d in (model.provenance or {}).get("dropped", ()):
        out.append(f"{file}: the import dropped {d['name']} ({d['osim_class']}): it {d['reason']}")
    return tuple(" ".join(w.split()) for w in out)
