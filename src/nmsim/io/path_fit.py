"""Polynomial musculotendon paths fitted to OpenSim's, over the independent coordinates a muscle crosses.

nmsim's :class:`~nmsim.models.model.PolynomialPath` is
``lmt(q) = sum_k c_k prod_j q_j^e_kj`` with moment arms ``R_j = -d lmt / d q_j``
(Sherman, Seth & Delp 2013, "What is a moment arm?", the definition OpenSim's
``MomentArmSolver`` implements). This module builds one from a loaded
``opensim.Model`` in four steps (:func:`fit_muscle_paths` runs them all):

1. :func:`crossed_coordinates`: the coordinates the path depends on, from the
   frames of its points and wrap objects through the joint tree (the joints
   between the path's bodies), plus the coordinates of its
   ``MovingPathPoint``\\ s and ``ConditionalPathPoint``\\ s, mapped onto the
   model's **independent, unlocked** coordinates
   (:func:`nmsim.skeleton.opensim_tree.reduction_from_opensim`): a coordinate
   that follows a ``CoordinateCouplerConstraint`` stands for its independent
   coordinate, a locked one for nothing.
2. A box per coordinate: :func:`default_box` (:data:`DEFAULT_FRACTION` of each
   coordinate's range, never past it) or :func:`box_from_motion` (a motion's
   span plus a margin, as OpenSim 4.5's ``PolynomialPathFitter`` samples around
   a trajectory).
3. :func:`sample_paths`: OpenSim's ``Muscle.getLength`` and moment arms
   (``Muscle.computeMomentArm``, or the same derivative from lengthening
   speeds for paths without wrap objects) at a space-filling design in the box (a
   scrambled Sobol sequence, ``scipy.stats.qmc``, plus the box's corners) and
   at independent uniform random points held out for testing. Each state is
   made from the independent coordinates: locked coordinates keep their value,
   every coupled coordinate is set to its coupler's ``scale * f(q_ind)``
   (:func:`nmsim.skeleton.reduction.full_state_py`), and OpenSim's own
   position-constraint errors (``State.getQErr``, every coupler's residual
   ``scale f(q_ind) - q_dep``) must then be below :data:`ASSEMBLY_TOL`, or the
   sampling stops with :class:`PathFitError`. Muscles crossing the same
   coordinates are sampled together (one ``realizePosition`` per point).
   OpenSim's wrapping paths jump (and now and then return a wrong length at an
   isolated pose, ``tests/test_osim_import.py``): every point has a partner a
   step ``PAIR_STEP x`` the box's width away along one coordinate (cycling
   through them), and where the partner's length misses the prediction of
   OpenSim's moment arm, ``L(q + dq e_j) - L(q) = -R_j(q) dq`` (error
   ``O(dq^2)``, microns at this step), by more than ``glitch_tol``, the point
   is a glitch: left out of the fit and of the test statistics, and listed.
4. :func:`fit_paths` (:func:`fit_path` for one): ``lmt`` as a polynomial of total degree ``<= N``, fitted by
   weighted least squares jointly to the lengths and the moment arms
   (moment-arm rows weighted by :data:`MOMENT_ARM_WEIGHT` for a rotational
   coordinate, :data:`MOMENT_ARM_WEIGHT_M` for a translational one), in a
   product Legendre basis over the box (well conditioned; the normal
   equations, column-scaled, are solved by Cholesky) and converted exactly to
   the monomials of the model file. ``N`` is fixed or, by default, the
   smallest degree whose error on a validation part of the design
   (:data:`VALIDATION_FRACTION`) is within :data:`DEGREE_SLACK` of the best
   degree's; the final fit uses the whole design. Its statistics are measured
   on the held-out random points, which no step of the fit has seen.
   :func:`conditional_jumps` measures OpenSim's own jumps, which no polynomial
   follows (``docs/models.md`` lists the muscles of OpenSim's leg models that
   miss the targets, and why).

Units: each coordinate in its own, rad (OpenSim's ``Coordinate::Rotational``)
or m (``Translational``: ``pelvis_tx``, a knee translation); ``lmt`` in m; the
moment arm about a rotational coordinate in m, about a translational one
dimensionless (m/m). Every error is one line (:class:`PathFitError`).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from nmsim.errors import NmsimError
from nmsim.models.schema import MAX_EXPONENT

__all__ = ["ASSEMBLY_TOL", "DEFAULT_FRACTION", "DEGREE_SLACK", "GLITCH_TOL", "MAX_DEGREE", "MAX_TERMS",
           "MOMENT_ARM_WEIGHT", "MOMENT_ARM_WEIGHT_M", "MOTION_MARGIN", "MOTION_MARGIN_M", "PAIR_STEP",
           "VALIDATION_FRACTION", "OpenSimMissingError", "PathFit", "PathFitError", "PathSamples",
           "box_from_motion", "conditional_jumps", "coordinate_kinds", "crossed_coordinates", "default_box",
           "default_samples", "fit_muscle_paths", "fit_path", "fit_paths", "sample_paths"]

#: m, a length that misses the prediction of OpenSim's own moment arm by more
#: (between grid neighbours in :mod:`nmsim.io.osim_import`, between a sample and
#: its partner here) is a wrapping glitch.
GLITCH_TOL = 1e-3
#: rad, weight of the moment-arm rows (about a rotational coordinate) against the
#: length rows: a moment-arm error of 1 mm counts as a length error of 0.2 mm.
MOMENT_ARM_WEIGHT = 0.2
#: m, the same about a translational coordinate (its moment arm is m/m): an error
#: of 0.01 in dlmt/dq counts as a length error of 0.2 mm.
MOMENT_ARM_WEIGHT_M = 0.02
#: The automatic degree is the smallest within this factor of the best validation error.
DEGREE_SLACK = 1.1
#: Largest total degree tried for a path polynomial: the model file's largest exponent.
MAX_DEGREE = MAX_EXPONENT
#: At most this many terms in a path polynomial (the automatic degree stops below it):
#: 495 at degree 8 in 4 coordinates, 924 at degree 6 in 6.
MAX_TERMS = 1000
#: A sample's partner lies this fraction of the box's width away along one coordinate.
PAIR_STEP = 0.0025
#: rad or m, the largest position-constraint error (``State.getQErr``) of a sampled state.
ASSEMBLY_TOL = 1e-10
#: Part of the design left out of the fit to choose the degree.
VALIDATION_FRACTION = 0.2
#: :func:`default_box` covers this fraction of each coordinate's range.
DEFAULT_FRACTION = 0.6
#: rad, m: how far :func:`box_from_motion` reaches past a motion, by default (OpenSim
#: 4.5's ``PolynomialPathFitter`` samples +-10 degrees around each frame).
MOTION_MARGIN, MOTION_MARGIN_M = math.radians(10.0), 0.01
#: rad, m: :func:`default_box`'s margin past the part of the range it covers.
BOX_MARGIN, BOX_MARGIN_M = 0.025, 0.001
#: Below this change of length (m) a perturbed coordinate does not move a path
#: (:func:`crossed_coordinates`' check), for a step of _CHECK_STEP (rad or m).
_CHECK_TOL, _CHECK_STEP = 1e-10, 1e-4

_INSTALL_HINT = 'pip install "nmsim[opensim]"'
_KINDS = {1: "rotational", 2: "translational", 3: "coupled"}      # OpenSim's Coordinate::MotionType
_POINTS = ("PathPoint", "ConditionalPathPoint", "MovingPathPoint")


class PathFitError(NmsimError, ValueError):
    """Bad input to the path fit, or an OpenSim model it cannot sample; one line."""


class OpenSimMissingError(NmsimError, ImportError):
    """The ``opensim`` package is not installed."""


def _opensim():
    try:
        import opensim
    except ImportError as exc:
        raise OpenSimMissingError(f"importing an .osim model needs the opensim package "
                                  f"({exc}): {_INSTALL_HINT}") from None
    return opensim


# --------------------------------------------------------------------------- the model's coordinates

def coordinate_kinds(osim_model) -> dict[str, str]:
    """``{name: "rotational" | "translational" | "coupled"}``: OpenSim's
    ``Coordinate.getMotionType`` of each coordinate (rad, m, and the unit of
    a coupled coordinate's function). A motion file in degrees has its
    rotational columns in degrees and only those (OpenSim's
    ``SimbodyEngine::scaleRotationalDofColumns``)."""
    cs = osim_model.getCoordinateSet()
    return {cs.get(k).getName(): _KINDS[int(cs.get(k).getMotionType())] for k in range(cs.getSize())}


def _reduction(osim_model):
    from nmsim.skeleton.opensim_tree import reduction_from_opensim

    try:
        return reduction_from_opensim(osim_model)
    except (ValueError, NotImplementedError) as exc:
        raise PathFitError(f"{osim_model.getName()}: {exc}") from None


def _independent(rc) -> dict[str, str | None]:
    """``{coordinate: the independent coordinate it follows, or None if locked}``."""
    from nmsim.skeleton.reduction import RED_LOCKED

    red = rc.reduction
    return {n: (None if red.role[k] == RED_LOCKED else rc.coordinate_names[red.index[k]])
            for k, n in enumerate(rc.names)}


#: Force classes besides muscles whose paths are sampled and fitted like a muscle's
#: (their ``getLength``, ``getLengtheningSpeed`` and ``getPath`` are a muscle's).
PATH_FORCE_CLASSES = ("PathSpring", "PathActuator")


def _muscle(osim_model, muscle):
    """The muscle, or the path force (:data:`PATH_FORCE_CLASSES`), named ``muscle``."""
    ms = osim_model.getMuscles()
    name = muscle if isinstance(muscle, str) else muscle.getName()
    if ms.contains(name):
        return ms.get(name)
    fs = osim_model.getForceSet()
    if fs.contains(name) and fs.get(name).getConcreteClassName() in PATH_FORCE_CLASSES:
        return getattr(_opensim(), fs.get(name).getConcreteClassName()).safeDownCast(fs.get(name))
    names = [ms.get(i).getName() for i in range(ms.getSize())]
    raise PathFitError(f"no muscle named {name!r} in {osim_model.getName()} (muscles: {', '.join(names)})")


def _path_elements(osim, mus):
    """(bodies, coordinates) the path's elements hang on: every point's and wrap
    object's base frame, every moving or conditional point's coordinates."""
    name = mus.getAbsolutePathString()
    path = mus.getPath()
    if path.getConcreteClassName() != "GeometryPath":
        raise PathFitError(f"{name}: path class {path.getConcreteClassName()} is not supported "
                           f"(only GeometryPath)")
    gp = osim.GeometryPath.safeDownCast(path)
    bodies, coords = [], []
    pps = gp.getPathPointSet()
    for k in range(pps.getSize()):
        pp = pps.get(k)
        cls = pp.getConcreteClassName()
        if cls not in _POINTS:
            raise PathFitError(f"{pp.getAbsolutePathString()}: a {cls} is not supported "
                               f"(only {', '.join(_POINTS)})")
        bodies.append(pp.getParentFrame().findBaseFrame().getName())
        if cls == "ConditionalPathPoint":
            coords.append(osim.ConditionalPathPoint.safeDownCast(pp).getCoordinate().getName())
        elif cls == "MovingPathPoint":
            mp = osim.MovingPathPoint.safeDownCast(pp)
            coords += [mp.getSocket(f"{x}_coordinate").getConnecteeAsObject().getName() for x in "xyz"
                       if mp.getSocket(f"{x}_coordinate").isConnected()]
    ws = gp.getWrapSet()
    for k in range(ws.getSize()):
        bodies.append(ws.get(k).getWrapObject().getFrame().findBaseFrame().getName())
    return bodies, coords


def _joint_chains(osim_model):
    """``{body: [coordinates of the joints from it up to the ground]}``."""
    parent = {}
    js = osim_model.getJointSet()
    for k in range(js.getSize()):
        j = js.get(k)
        parent[j.getChildFrame().findBaseFrame().getName()] = j
    ground = osim_model.getGround().getName()
    chains = {ground: []}

    def chain(body):
        if body not in chains:
            if body not in parent:
                raise PathFitError(f"/bodyset/{body}: no joint connects it to the ground")
            j = parent[body]
            chains[body] = ([j.get_coordinates(i).getName() for i in range(j.numCoordinates())]
                            + chain(j.getParentFrame().findBaseFrame().getName()))
        return chains[body]
    return chain


def _crossed(osim, osim_model, state, rc, muscles, check) -> dict[str, tuple[str, ...]]:
    """:func:`crossed_coordinates` of each of ``muscles`` (names)."""
    chain = _joint_chains(osim_model)
    follows = _independent(rc)
    out = {}
    for m in muscles:
        mus = _muscle(osim_model, m)
        bodies, extra = _path_elements(osim, mus)
        chains = [set(chain(b)) for b in bodies]
        moving = set().union(*chains) - set.intersection(*chains) | set(extra)
        crossed = {follows[c] for c in moving} - {None}
        out[m] = tuple(n for n in rc.coordinate_names if n in crossed)
        if check:
            _check_crossed(osim_model, state, rc, mus, out[m])
    return out


def crossed_coordinates(osim_model, state, muscle, *, check=True) -> tuple[str, ...]:
    """The independent, unlocked coordinates (the model's order) that the path of
    ``muscle`` (a name or an ``opensim.Muscle``) depends on.

    A path's length changes only with the joints between its bodies: the union
    of the joint chains from each path point's and wrap object's body to the
    ground, less the joints all of them share. To these come the coordinates
    of its ``ConditionalPathPoint``\\ s and ``MovingPathPoint``\\ s. Each is
    mapped onto the independent coordinate it follows (a coupler's dependent
    coordinate stands for its independent one; a locked coordinate, or one
    coupled to a locked one, for none).

    With ``check`` (default), every other independent coordinate is moved by
    a small step from its value in ``state`` (dependents following), and a
    length change is a :class:`PathFitError` (a path element this rule does
    not see); ``state`` is left as it was found.
    """
    name = muscle if isinstance(muscle, str) else muscle.getName()
    return _crossed(_opensim(), osim_model, state, _reduction(osim_model), [name], check)[name]


class _Poser:
    """Sets an OpenSim state from independent coordinates (dependents by their
    couplers, locked ones untouched) and checks OpenSim's constraint errors;
    :meth:`restore` puts back the coordinates and speeds it found."""

    def __init__(self, osim_model, state, rc):
        from nmsim.skeleton.reduction import RED_LOCKED

        self.model, self.state, self.rc = osim_model, state, rc
        cs = osim_model.getCoordinateSet()
        self.coords = [cs.get(n) for n in rc.names]
        red = rc.reduction
        self.free = [k for k in range(len(rc.names)) if red.role[k] != RED_LOCKED]
        self.by_independent = {i: [k for k in self.free if red.index[k] == i] for i in range(red.ni)}
        self.qi0 = np.array([self.coords[rc.names.index(n)].getValue(state) for n in rc.coordinate_names])
        self.u0 = [self.coords[k].getSpeedValue(state) for k in self.free]
        self.moving = None

    def pose(self, qi, moved=None):
        """Set the state at ``qi`` (only the coordinates following ``moved``, indices
        of independent coordinates, by default all) and realize its positions."""
        from nmsim.skeleton.reduction import full_state_py

        q, _ = full_state_py(self.rc.reduction, qi, np.zeros(len(qi)))
        ks = self.free if moved is None else [k for i in moved for k in self.by_independent[i]]
        for k in ks:
            self.coords[k].setValue(self.state, float(q[k]), False)
        self.model.realizePosition(self.state)
        self._check(self.state.getQErr(), "position", qi)

    def unit_speed(self, qi, i):
        """Speeds ``J(qi) e_i``: independent coordinate ``i`` at 1 rad/s or m/s, its
        dependents following their couplers, every other coordinate still; realize
        the velocities (a path's lengthening speed is then -R_i)."""
        from nmsim.skeleton.reduction import full_state_py

        still = self.free if self.moving is None else self.by_independent[self.moving]
        for k in still:
            self.coords[k].setSpeedValue(self.state, 0.0)
        e = np.zeros(len(qi))
        e[i] = 1.0
        _, qd = full_state_py(self.rc.reduction, qi, e)
        for k in self.by_independent[i]:
            self.coords[k].setSpeedValue(self.state, float(qd[k]))
        self.moving = i
        self.model.realizeVelocity(self.state)
        self._check(self.state.getUErr(), "velocity", qi)

    def _check(self, err, what, qi):
        err = err.to_numpy()
        if err.size and np.abs(err).max() > ASSEMBLY_TOL:
            k = int(np.argmax(np.abs(err)))
            at = ", ".join(f"{n} = {v:.6g}" for n, v in zip(self.rc.coordinate_names, qi))
            raise PathFitError(f"{self.model.getName()}: {what} constraint {k} is violated by {err[k]:.3g} "
                               f"at {at} with the coupled coordinates set by their couplers (a constraint "
                               f"other than a CoordinateCouplerConstraint?)")

    def restore(self):
        self.pose(self.qi0)
        for k, u in zip(self.free, self.u0):
            self.coords[k].setSpeedValue(self.state, u)
        self.moving = None


def _check_crossed(osim_model, state, rc, mus, crossed):
    poser = _Poser(osim_model, state, rc)
    qi0 = poser.qi0
    try:
        poser.pose(qi0)
        l0 = mus.getLength(state)
        for i, n in enumerate(rc.coordinate_names):
            if n in crossed:
                continue
            qi = qi0.copy()
            qi[i] += _CHECK_STEP
            poser.pose(qi, [i])
            dl = mus.getLength(state) - l0
            poser.pose(qi0, [i])
            if abs(dl) > _CHECK_TOL:
                raise PathFitError(f"{mus.getAbsolutePathString()}: its length changes by {dl:.3g} m when "
                                   f"{n} moves by {_CHECK_STEP:g}, but no frame of its path depends on {n}")
    finally:
        poser.restore()


# --------------------------------------------------------------------------- boxes

def _range(c, kind):
    lo, hi, q0 = c.getRangeMin(), c.getRangeMax(), c.getDefaultValue()
    if not lo < hi:
        raise PathFitError(f"{c.getAbsolutePathString()}: range [{lo!r}, {hi!r}] must have lo < hi")
    if kind == "rotational":                      # at most a turn, pi either side of the default
        lo, hi = max(lo, q0 - math.pi), min(hi, q0 + math.pi)
    return lo, hi, q0


def _part(lo, hi, q0, fraction):
    """``fraction`` of [lo, hi] (all of it if 1), centred half-way between the default
    value ``q0`` and the range's centre as far as the range allows, so that it holds
    the default pose with room on both sides where the range has it.

    >>> _part(-2.0, 2.0, 0.0, 0.6), _part(-2.0, 0.2, 0.0, 0.5)
    ((-1.2, 1.2), (-1.0, 0.10000000000000003))
    >>> [round(math.degrees(x), 1) for x in _part(math.radians(-120), math.radians(10), 0.0, 0.6)]
    [-68.0, 10.0]
    """
    half = 0.5 * fraction * (hi - lo)
    centre = min(max(0.5 * (0.5 * (lo + hi) + q0), lo + half), hi - half)
    return min(centre - half, q0), max(centre + half, q0)


def default_box(osim_model, coords, *, fraction=DEFAULT_FRACTION, margin=BOX_MARGIN,
                margin_m=BOX_MARGIN_M) -> dict[str, tuple[float, float]]:
    """``{coordinate: (lo, hi)}`` (rad or m) for the coordinates ``coords`` of
    ``osim_model``: ``fraction`` (0-1] of each coordinate's range (a rotational
    range cut to a turn, pi either side of the default value), centred half-way
    between the default value and the range's centre as far as the range allows
    (a knee, range -120 to 10 degrees, default 0: -68 to 10), and widened by
    ``margin`` (rad) or ``margin_m`` (m) on both sides but never past the range
    (so a knee's box holds gait10dof18musc's walking motion, -69.4 to 4.9
    degrees). OpenSim's paths need not be smooth past the ranges: the
    ConditionalPathPoints of the gastrocnemii and semimembranosus of gait2392,
    leg39 and gait10dof18musc switch off at the knee's range end (10 degrees),
    and a box reaching past it costs them 0.5-1 mm RMS (benchmarks/path_fit.py)."""
    if not (isinstance(fraction, (int, float)) and 0.0 < fraction <= 1.0):
        raise PathFitError(f"fraction must be in (0, 1], got {fraction!r}")
    kinds = coordinate_kinds(osim_model)
    cs = osim_model.getCoordinateSet()
    out = {}
    for n in coords:
        if n not in kinds:
            raise PathFitError(f"box: no coordinate named {n!r} in {osim_model.getName()}")
        r_lo, r_hi, q0 = _range(cs.get(n), kinds[n])
        lo, hi = _part(r_lo, r_hi, q0, fraction)
        m = margin_m if kinds[n] == "translational" else margin
        out[n] = (max(lo - m, r_lo), min(hi + m, r_hi))
    return out


def box_from_motion(motion_file, coords, margin=MOTION_MARGIN, *, margin_m=MOTION_MARGIN_M, within=None) -> dict:
    """``{coordinate: (lo, hi)}``: the span of each coordinate over the motion
    (an OpenSim ``.mot``/``.sto``, or a CSV; rad or m) widened by ``margin``
    (rad) or ``margin_m`` (m) on both sides, as OpenSim 4.5's
    ``PolynomialPathFitter`` samples within +-10 degrees of every frame
    (``default_coordinate_sampling_bounds``).

    ``coords`` is ``{name: kind}`` (:func:`coordinate_kinds`): in a file with
    ``inDegrees=yes`` the rotational columns are converted from degrees and the
    others are not, as OpenSim converts them. A column is the coordinate's name
    or ``/jointset/<joint>/<name>/value``; a missing one is a
    :class:`PathFitError`. ``within`` (a box, e.g. the ranges:
    ``default_box(model, names, fraction=1, margin=0, margin_m=0)``) clips the
    result, as ``PolynomialPathFitter`` keeps the samples of a clamped
    coordinate within its range: a model's path need not be smooth past its
    ranges (gait10dof18musc's gastrocnemius loses a ConditionalPathPoint at a
    knee angle of 10 degrees, its range's end).
    """
    from nmsim.io.opensim_files import classify_label, read_table

    table = read_table(motion_file)
    columns = {}
    for k, label in enumerate(table.labels):
        kind, name = classify_label(label)
        if kind in ("value", "plain"):
            columns[name] = k
    out = {}
    for n, kind in dict(coords).items():
        if kind not in ("rotational", "translational", "coupled"):
            raise PathFitError(f"{n}: kind must be rotational, translational or coupled, got {kind!r}")
        if n not in columns:
            raise PathFitError(f"{table.path}: no column for coordinate {n!r} (columns: {', '.join(table.labels)})")
        x = table.data[:, columns[n]]
        if not np.isfinite(x).all():
            raise PathFitError(f"{table.path}: column {n!r} is not finite in every row")
        if table.in_degrees and kind == "rotational":
            x = np.radians(x)
        m = margin_m if kind == "translational" else margin
        lo, hi = float(x.min()) - m, float(x.max()) + m
        if within is not None:
            if n not in within:
                raise PathFitError(f"within: no range for coordinate {n!r}")
            lo, hi = max(lo, float(within[n][0])), min(hi, float(within[n][1]))
            if not lo < hi:
                raise PathFitError(f"{table.path}: coordinate {n!r} stays outside within's ({within[n][0]!r}, "
                                   f"{within[n][1]!r})")
        out[n] = (lo, hi)
    return out


def _check_box(box, coords):
    for c in coords:
        if c not in box:
            raise PathFitError(f"box: no range for coordinate {c!r}")
        lo, hi = box[c]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise PathFitError(f"box: {c} = ({lo!r}, {hi!r}) needs finite lo < hi")


# --------------------------------------------------------------------------- sampling

def default_samples(d: int) -> int:
    """Design points (Sobol, before the 2^d corners) for ``d`` coordinates: a power
    of 2 at least twice the terms of the largest automatic degree (MAX_DEGREE,
    MAX_TERMS), at least 64.

    >>> [default_samples(d) for d in range(1, 7)]
    [64, 256, 1024, 2048, 2048, 2048]
    """
    terms = _n_terms(d, _max_degree(d, MAX_DEGREE))
    return max(64, 1 << int(math.ceil(math.log2(2 * terms))))


@dataclass(frozen=True, eq=False)
class PathSamples:
    """OpenSim's path of one muscle at sampled points (:func:`sample_paths`).

    ``coordinates`` (d,), ``kinds`` (their :func:`coordinate_kinds`),
    ``box`` ``{coordinate: (lo, hi)}``; the design ``q`` (P, d) rad or m,
    ``lmt`` (P,) m and ``r`` (P, d) (``R = -d lmt/dq``, m or m/m) with ``keep``
    (P,) false at a glitch; the held-out points ``q_test``, ``lmt_test``,
    ``r_test``, ``keep_test``; ``glitches``: one dict per glitch (``muscle``,
    ``coordinate``, ``between`` [q, q + dq], ``at`` the other coordinates,
    ``mismatch`` m, ``held_out``); ``seconds``: OpenSim's time for the group.
    """

    muscle: str
    coordinates: tuple
    kinds: tuple
    box: dict
    q: np.ndarray
    lmt: np.ndarray
    r: np.ndarray
    keep: np.ndarray
    q_test: np.ndarray
    lmt_test: np.ndarray
    r_test: np.ndarray
    keep_test: np.ndarray
    glitches: tuple = ()
    seconds: float = 0.0


def _design_points(box, coords, n, n_test, seed):
    """(design (n + 2^d, d), held-out (n_test, d)) in the box."""
    from nmsim.sweep.sampling import grid_indices, unit_sample

    d = len(coords)
    lo = np.array([box[c][0] for c in coords])
    hi = np.array([box[c][1] for c in coords])
    u = np.vstack([unit_sample("sobol", n, d, seed=seed), grid_indices([2] * d).astype(float)])
    t = np.random.default_rng([seed, 1]).random((n_test, d))
    return lo + u * (hi - lo), lo + t * (hi - lo)


def _partners(q, lo, hi, offset):
    """Each point's partner: PAIR_STEP of the box along coordinate (i + offset) mod d,
    inwards. Returns (partners, axis, signed step)."""
    n, d = q.shape
    axis = (np.arange(n) + offset) % d
    step = PAIR_STEP * (hi - lo)[axis]
    up = q[np.arange(n), axis] + step <= hi[axis]
    dq = np.where(up, step, -step)
    p = q.copy()
    p[np.arange(n), axis] += dq
    return p, axis, dq


def sample_paths(osim_model, muscles, coords=None, box=None, n=None, seed=0, *, n_test=None, state=None,
                 glitch_tol=GLITCH_TOL, moment_arms="auto", progress=None) -> list[PathSamples]:
    """OpenSim's lengths and moment arms of ``muscles`` (names) at sample points.

    ``coords``: ``{muscle: coordinates}``, one sequence for every muscle, or
    None for each muscle's :func:`crossed_coordinates`; all must be independent,
    unlocked coordinates. ``box``: ``{coordinate: (lo, hi)}`` (rad or m; None:
    :func:`default_box`). ``n``: design points of each group of muscles that
    cross the same coordinates (default :func:`default_samples`, a power of 2,
    to which the box's 2^d corners are added); ``n_test`` held-out uniform
    random points (default ``n // 4``, at least 64); ``seed`` makes both
    reproducible. Every point is evaluated with its partner (module docstring),
    a glitch where they disagree by more than ``glitch_tol`` (m).
    ``state``: the state to pose (default ``initSystem()``'s); the coordinates
    that are not sampled stay at its values, and it is left as it was found.
    ``moment_arms``: ``"solver"`` calls ``Muscle.computeMomentArm`` (OpenSim's
    ``MomentArmSolver``) for each muscle and coordinate; ``"auto"`` (default)
    does so for paths with wrap objects only, and reads the others' ``R_j`` as
    minus the lengthening speed (``Muscle.getLengtheningSpeed``) with
    coordinate ``j`` at unit speed and its dependents following (speeds
    ``J e_j``): one ``realizeVelocity`` per coordinate serves every muscle of a
    group (5-20 times faster). For a path of straight segments through fixed,
    conditional and moving points the two are the same derivative (the
    principle of virtual work; they agree to 1e-16 m,
    ``tests/test_path_fit.py``); over a wrap surface OpenSim's two differ (by
    up to 1 cm on arm26's TRIlong, neither matching the length's finite
    difference), so the solver's is used.
    ``progress(done, total, message)``
    is called after each group with the points done out of all.
    Returns one :class:`PathSamples` per muscle, in the order given.
    """
    osim = _opensim()
    if moment_arms not in ("auto", "solver"):
        raise PathFitError(f"moment_arms must be 'auto' or 'solver', got {moment_arms!r}")
    rc = _reduction(osim_model)
    if isinstance(muscles, str):
        muscles = [muscles]
    muscles = [m if isinstance(m, str) else m.getName() for m in muscles]
    if not muscles:
        raise PathFitError("muscles: none given")
    state = osim_model.initSystem() if state is None else state
    objs = {m: _muscle(osim_model, m) for m in muscles}
    if coords is None:
        coords = _crossed(osim, osim_model, state, rc, muscles, True)
    elif not isinstance(coords, dict):
        coords = {m: tuple(coords) for m in muscles}
    groups: dict[tuple, list[str]] = {}
    for m in muscles:
        if m not in coords:
            raise PathFitError(f"coords: none given for muscle {m!r}")
        cs = tuple(coords[m])
        for c in cs:
            if c not in rc.coordinate_names:
                raise PathFitError(f"{m}: {c!r} is not an independent, unlocked coordinate of "
                                   f"{osim_model.getName()} ({', '.join(rc.coordinate_names)})")
        if not cs:
            raise PathFitError(f"{m}: its path crosses no independent, unlocked coordinate")
        groups.setdefault(cs, []).append(m)
    box = dict(box) if box is not None else default_box(osim_model, sorted({c for cs in groups for c in cs}))
    for cs in groups:
        _check_box(box, cs)
    if n is not None and not (isinstance(n, int) and n >= 1):
        raise PathFitError(f"n must be a positive integer, got {n!r}")
    if n_test is not None and not (isinstance(n_test, int) and n_test >= 1):
        raise PathFitError(f"n_test must be a positive integer, got {n_test!r}")
    kinds = coordinate_kinds(osim_model)
    plan = {}
    for cs in groups:
        nd = n or default_samples(len(cs))
        plan[cs] = (nd, n_test or max(64, nd // 4))
    total = sum(2 * (nd + 2 ** len(cs) + nt) for cs, (nd, nt) in plan.items())
    done, out = 0, {}
    poser = _Poser(osim_model, state, rc)
    qi0 = poser.qi0
    try:
        for cs, names in groups.items():
            t0 = time.perf_counter()
            nd, nt = plan[cs]
            idx = [rc.coordinate_names.index(c) for c in cs]
            q, qt = _design_points(box, cs, nd, nt, seed)
            lo, hi = np.array([box[c][0] for c in cs]), np.array([box[c][1] for c in cs])
            mobj = [objs[m] for m in names]
            cobj = [poser.coords[rc.names.index(c)] for c in cs]
            solver = [moment_arms == "solver" or _wraps(osim, mu) for mu in mobj]
            res = []
            for pts, offset in ((q, 0), (qt, 1)):
                L, R = _evaluate(poser, qi0, idx, pts, mobj, cobj, solver)
                p, axis, dq = _partners(pts, lo, hi, offset)
                Lp, _ = _evaluate(poser, qi0, idx, p, mobj)
                miss = Lp - L + R[np.arange(len(pts)), axis, :] * dq[:, None]
                res.append((L, R, np.abs(miss), axis, dq))
            done += 2 * (len(q) + len(qt))
            seconds = time.perf_counter() - t0
            for k, m in enumerate(names):
                glitches, keeps = [], []
                for (L, R, miss, axis, dq), pts, held in zip(res, (q, qt), (False, True)):
                    bad = miss[:, k] > glitch_tol
                    keeps.append(~bad)
                    for i in np.flatnonzero(bad):
                        j = int(axis[i])
                        a, b = sorted((float(pts[i, j]), float(pts[i, j] + dq[i])))
                        glitches.append({"muscle": m, "coordinate": cs[j], "between": [a, b],
                                         "at": {c: float(pts[i, jj]) for jj, c in enumerate(cs) if jj != j},
                                         "mismatch": float(miss[i, k]), "held_out": held})
                (L, R, *_), (Lt, Rt, *_) = res
                out[m] = PathSamples(m, cs, tuple(kinds[c] for c in cs), {c: tuple(box[c]) for c in cs},
                                     q, L[:, k].copy(), R[:, :, k].copy(), keeps[0],
                                     qt, Lt[:, k].copy(), Rt[:, :, k].copy(), keeps[1],
                                     tuple(glitches), seconds)
            if progress is not None:
                progress(done, total, f"sampled {', '.join(names)} over {', '.join(cs)} "
                                      f"({len(q) + len(qt)} points) in {seconds:.1f} s")
    finally:
        poser.restore()
    return [out[m] for m in muscles]


def conditional_jumps(osim_model, muscle, box, *, n=64, seed=0, state=None) -> list[dict]:
    """Where OpenSim's path of ``muscle`` jumps inside ``box``: each
    ``ConditionalPathPoint`` whose coordinate's switching value (an end of its
    range) lies inside the box turns on or off across that surface, and the
    length changes by the point's distance from the straight line there. At
    ``n`` random points of the surface (the other crossed coordinates uniform in
    the box, ``seed``) the length and moment arm are taken either side
    (+-1e-3, rad or m, past OpenSim's tolerance on the range) and the jump is
    the length change less the trapezoid prediction of the moment arms, ``dL +
    (R_- + R_+) dq / 2`` (as :data:`GLITCH_TOL`'s check; ``O(dq^3)`` for a
    smooth path). One dict per switching surface: ``point`` (its path), ``coordinate``, ``at``
    (rad or m), ``jump_max``, ``jump_rms`` (m). A polynomial cannot follow a
    jump: near it the fit errs by about half of it."""
    osim = _opensim()
    rc = _reduction(osim_model)
    state = osim_model.initSystem() if state is None else state
    mus = _muscle(osim_model, muscle)
    name = mus.getName()
    coords = _crossed(osim, osim_model, state, rc, [name], False)[name]
    _check_box(box, coords)
    follows = _independent(rc)
    pps = osim.GeometryPath.safeDownCast(mus.getPath()).getPathPointSet()
    poser = _Poser(osim_model, state, rc)
    idx = [rc.coordinate_names.index(c) for c in coords]
    rng = np.random.default_rng(seed)
    out = []
    try:
        for k in range(pps.getSize()):
            pp = pps.get(k)
            if pp.getConcreteClassName() != "ConditionalPathPoint":
                continue
            cp = osim.ConditionalPathPoint.safeDownCast(pp)
            c = cp.getCoordinate().getName()
            if follows.get(c) != c or c not in coords:      # a coupled or locked switch: not a box surface
                continue
            j = coords.index(c)
            for at in (cp.get_range(0), cp.get_range(1)):
                if not box[c][0] < at < box[c][1]:
                    continue
                jumps = []
                for _ in range(n):
                    qi = poser.qi0.copy()
                    for jj, cc in enumerate(coords):
                        qi[idx[jj]] = rng.uniform(*box[cc])
                    side = []
                    for dq in (-1e-3, 1e-3):
                        qi[idx[j]] = at + dq
                        poser.pose(qi, idx)
                        side.append((mus.getLength(state), mus.computeMomentArm(state, poser.coords[
                            rc.names.index(c)])))
                    (l0, r0), (l1, r1) = side
                    jumps.append(abs(l1 - l0 + 0.5 * (r0 + r1) * 2e-3))
                jumps = np.array(jumps)
                out.append({"point": pp.getAbsolutePathString(), "coordinate": c, "at": float(at),
                            "jump_max": float(jumps.max()), "jump_rms": float(np.sqrt(np.mean(jumps ** 2)))})
    finally:
        poser.restore()
    return out


def _wraps(osim, mus) -> bool:
    return osim.GeometryPath.safeDownCast(mus.getPath()).getWrapSet().getSize() > 0


def _evaluate(poser, qi0, idx, pts, mobj, cobj=None, solver=None):
    """Lengths (P, m) and, given the coordinates ``cobj``, moment arms (P, d, m) at
    the points: from ``computeMomentArm`` for the muscles flagged in ``solver``,
    from lengthening speeds at unit coordinate speeds for the others."""
    P, d = pts.shape
    L = np.empty((P, len(mobj)))
    R = np.empty((P, d, len(mobj))) if cobj is not None else None
    by_speed = [k for k in range(len(mobj)) if cobj is not None and not solver[k]]
    qi = qi0.copy()
    st = poser.state
    for i in range(P):
        qi[idx] = pts[i]
        poser.pose(qi, idx)
        for k, mu in enumerate(mobj):
            L[i, k] = mu.getLength(st)
        if cobj is None:
            continue
        for k, mu in enumerate(mobj):
            if solver[k]:
                for j, c in enumerate(cobj):
                    R[i, j, k] = mu.computeMomentArm(st, c)
        if by_speed:
            for j, c in enumerate(idx):
                poser.unit_speed(qi, c)
                for k in by_speed:
                    R[i, j, k] = -mobj[k].getLengtheningSpeed(st)
    return L, R


# --------------------------------------------------------------------------- fitting

def _n_terms(d: int, degree: int) -> int:
    return math.comb(d + degree, d)


def _max_degree(d: int, max_degree: int) -> int:
    """The largest degree <= max_degree with at most MAX_TERMS terms in d coordinates."""
    deg = max_degree
    while deg > 1 and _n_terms(d, deg) > MAX_TERMS:
        deg -= 1
    return deg


def _exponents(n: int, degree: int) -> np.ndarray:
    """Exponents (T, n) of the monomials of total degree <= degree, by degree
    (so a lower degree's are a leading block)."""
    rows = [e for e in itertools.product(range(degree + 1), repeat=n) if sum(e) <= degree]
    rows.sort(key=lambda e: (sum(e), [-x for x in e]))
    return np.array(rows, dtype=np.int64).reshape(len(rows), n)


def _design(q, E):
    """A (P, T): the monomials at q (P, n); D[j] (P, T): -d/dq_j of them."""
    q = np.asarray(q, dtype=float)
    top = int(E.max()) if E.size else 0
    pw = [q[:, j, None] ** np.arange(top + 1) for j in range(E.shape[1])]     # (P, top + 1) each
    G = [p[:, E[:, j]] for j, p in enumerate(pw)]
    A = np.prod(G, axis=0) if G else np.ones((q.shape[0], len(E)))
    D = []
    for i in range(E.shape[1]):
        d = -E[:, i] * pw[i][:, np.maximum(E[:, i] - 1, 0)]
        for j in range(E.shape[1]):
            if j != i:
                d = d * G[j]
        D.append(d)
    return A, D


def _errors(q, lmt, r, E, c):
    """Residuals of the monomial polynomial (E, c): lmt (P,) m and moment arms (P, n)."""
    A, D = _design(q, E)
    el = A @ c - lmt
    er = np.stack([D[j] @ c - r[:, j] for j in range(r.shape[1])], axis=1)
    return el, er


def _legendre(u, degree):
    """Legendre polynomials P_0..P_degree at u (P,) and their derivatives, (P, degree + 1)
    each (Bonnet's recursion; P'_{k+1} = P'_{k-1} + (2k + 1) P_k)."""
    V = np.empty((u.size, degree + 1))
    W = np.zeros((u.size, degree + 1))
    V[:, 0] = 1.0
    if degree >= 1:
        V[:, 1], W[:, 1] = u, 1.0
    for k in range(1, degree):
        V[:, k + 1] = ((2 * k + 1) * u * V[:, k] - k * V[:, k - 1]) / (k + 1)
        W[:, k + 1] = W[:, k - 1] + (2 * k + 1) * V[:, k]
    return V, W


def _basis(q, E, lo, hi):
    """The product Legendre basis over the box at q (P, n): A (P, T) and D[j] = -d/dq_j."""
    degree = int(E.max()) if E.size else 0
    a = 2.0 / (hi - lo)
    VW = [_legendre(a[j] * (q[:, j] - lo[j]) - 1.0, degree) for j in range(q.shape[1])]
    G = [V[:, E[:, j]] for j, (V, _) in enumerate(VW)]
    A = np.prod(G, axis=0) if G else np.ones((q.shape[0], len(E)))
    D = []
    for i in range(q.shape[1]):
        d = -a[i] * VW[i][1][:, E[:, i]]
        for j in range(q.shape[1]):
            if j != i:
                d = d * G[j]
        D.append(d)
    return A, D


def _to_monomials(E, c, lo, hi):
    """The monomial coefficients (E's order) of sum_t c_t prod_j P_{E_tj}(a_j q_j + b_j),
    u = a q + b mapping [lo, hi] onto [-1, 1]."""
    top = int(E.max()) if E.size else 0
    out = np.ones((len(E), len(E)))
    for j in range(E.shape[1]):
        a, b = 2.0 / (hi[j] - lo[j]), -1.0 - 2.0 * lo[j] / (hi[j] - lo[j])
        T = np.zeros((top + 1, top + 1))          # P_k(a q + b) = sum_m T[k, m] q^m (Bonnet's recursion)
        T[0, 0] = 1.0
        if top >= 1:
            T[1, :2] = b, a
        for k in range(1, top):
            xk = b * T[k].copy()
            xk[1:] += a * T[k, :-1]
            T[k + 1] = ((2 * k + 1) * xk - k * T[k - 1]) / (k + 1)
        out *= T[E[None, :, j], E[:, None, j]]    # (monomial m, Legendre term t)
    return out @ c


def _normal(A, D, w, lmt, r):
    """Normal equations G (T, T), b (T, m) of the rows [A; w_j D_j] against
    [lmt; w_j r_j], for m paths at once (lmt (P, m), r (P, n, m))."""
    from scipy.linalg.blas import dsyrk

    M = np.vstack([A] + [w[j] * d for j, d in enumerate(D)])
    y = np.concatenate([lmt] + [w[j] * r[:, j] for j in range(len(D))])
    G = dsyrk(1.0, M, trans=1)                    # upper triangle of M^T M
    G = np.triu(G) + np.triu(G, 1).T
    return G, M.T @ y


def _solve(G, b, T):
    """c (T, m) solving the leading T x T block, column-scaled, by Cholesky; None if singular."""
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    s = np.sqrt(np.diag(G)[:T])
    if not (s > 0).all():
        return None
    try:
        f = cho_factor(G[:T, :T] / np.outer(s, s))
    except LinAlgError:
        return None
    return cho_solve(f, b[:T] / s[:, None]) / s[:, None]


def _fit(q, lmt, r, holdout, degree, w, max_degree, lo=None, hi=None):
    """[(exponents, monomial coefficients, chosen degree, {degree: validation score})],
    one per path: weighted least squares on the rows of ``~holdout`` (the degree
    chosen by the error on ``holdout``, unless ``degree`` is fixed), then on all
    rows. ``lmt`` (P, m) and ``r`` (P, n, m) hold m paths sampled at the same
    points q (P, n) (they share the basis and its normal matrix; a single path
    may be given as (P,) and (P, n)); ``w``: the moment-arm weight, one or per
    coordinate; ``lo``, ``hi``: the box of the Legendre basis (default: the
    samples' span)."""
    lmt = np.asarray(lmt, dtype=float)
    r = np.asarray(r, dtype=float)
    if lmt.ndim == 1:
        lmt, r = lmt[:, None], r[:, :, None]
    n, m = q.shape[1], lmt.shape[1]
    w = np.broadcast_to(np.asarray(w, dtype=float), (n,))
    lo = q.min(axis=0) if lo is None else np.asarray(lo, dtype=float)
    hi = q.max(axis=0) if hi is None else np.asarray(hi, dtype=float)
    if not (hi > lo).all():
        raise PathFitError("the samples do not span every coordinate")
    fit = ~holdout
    top = degree if degree is not None else max_degree
    E = _exponents(n, top)
    A, D = _basis(q, E, lo, hi)
    Gf, bf = _normal(A[fit], [d[fit] for d in D], w, lmt[fit], r[fit])
    Gh, bh = _normal(A[holdout], [d[holdout] for d in D], w, lmt[holdout], r[holdout])
    scores = [{} for _ in range(m)]
    if degree is None:
        Ah, Dh = A[holdout], [d[holdout] for d in D]
        for deg in range(1, top + 1):
            T = _n_terms(n, deg)
            if T > 0.5 * fit.sum():
                break
            c = _solve(Gf, bf, T)
            if c is None:
                continue
            el = Ah[:, :T] @ c - lmt[holdout]                                     # (H, m)
            er = np.stack([Dh[j][:, :T] @ c - r[holdout, j] for j in range(n)], axis=1)   # (H, n, m)
            score = np.sqrt(np.mean(el ** 2, axis=0) + np.mean(w[None, :, None] ** 2 * er ** 2, axis=(0, 1)))
            for k in range(m):
                scores[k][deg] = float(score[k])
        if not scores[0]:
            raise PathFitError(f"too few samples ({int(fit.sum())}) for a polynomial in {n} coordinates")
        degrees = []
        for sc in scores:
            best = min(sc.values())
            degrees.append(min(d for d, v in sc.items() if v <= DEGREE_SLACK * best))
    else:
        degrees = [degree] * m
    out = [None] * m
    for deg in sorted(set(degrees)):
        ks = [k for k in range(m) if degrees[k] == deg]
        T = _n_terms(n, deg)
        c = _solve(Gf + Gh, (bf + bh)[:, ks], T)
        if c is None:
            raise PathFitError(f"degree {deg} in {n} coordinates: the {len(q)} samples do not determine "
                               f"its {T} coefficients")
        for col, k in enumerate(ks):
            out[k] = (E[:T], _to_monomials(E[:T], c[:, col], lo, hi), int(deg), scores[k])
    return out


@dataclass(frozen=True, eq=False)
class PathFit:
    """A fitted path: ``exponents`` (T, d) and ``coefficients`` (T,) over
    ``coordinates`` (a :class:`~nmsim.models.model.PolynomialPath`'s), its
    ``degree`` and ``stats``: on the held-out points (kept ones) ``lmt_rms``,
    ``lmt_max`` (m) and per coordinate ``r_rms``, ``r_max`` (m, or m/m for a
    translational coordinate); the same on the design as ``fit_lmt_rms`` ...;
    ``samples``, ``dropped``, ``test_samples``, ``test_dropped``; ``scores``
    ``{degree: validation score}``; ``seconds`` (fit only)."""

    muscle: str
    coordinates: tuple
    exponents: np.ndarray
    coefficients: np.ndarray
    degree: int
    box: dict
    stats: dict = field(default_factory=dict)

    def path(self):
        """The :class:`~nmsim.models.model.PolynomialPath`."""
        from nmsim.models.model import PolynomialPath

        return PolynomialPath(self.coordinates, self.exponents, self.coefficients)

    def as_dict(self) -> dict:
        """The model file's ``path`` table."""
        return {"type": "polynomial", "coordinates": list(self.coordinates),
                "exponents": self.exponents.tolist(), "coefficients": [float(x) for x in self.coefficients]}

    def lmt(self, q) -> np.ndarray:
        """lmt (P,) m at q (P, d) rad or m."""
        A, _ = _design(np.atleast_2d(np.asarray(q, dtype=float)), self.exponents)
        return A @ self.coefficients

    def moment_arms(self, q) -> np.ndarray:
        """R = -d lmt/dq (P, d) at q (P, d)."""
        _, D = _design(np.atleast_2d(np.asarray(q, dtype=float)), self.exponents)
        return np.stack([d @ self.coefficients for d in D], axis=1)


def _stats(el, er, coords, prefix=""):
    if el.size == 0:
        raise PathFitError("no samples left to measure the fit on (every one a glitch?)")
    return {f"{prefix}lmt_rms": float(np.sqrt(np.mean(el ** 2))), f"{prefix}lmt_max": float(np.abs(el).max()),
            f"{prefix}r_rms": {c: float(np.sqrt(np.mean(er[:, j] ** 2))) for j, c in enumerate(coords)},
            f"{prefix}r_max": {c: float(np.abs(er[:, j]).max()) for j, c in enumerate(coords)}}


def fit_path(samples: PathSamples, degree=None, *, max_degree=MAX_DEGREE, seed=0) -> PathFit:
    """The polynomial path of ``samples`` (:func:`sample_paths`), with its errors
    on the held-out points: :func:`fit_paths` of one."""
    return fit_paths([samples], degree, max_degree=max_degree, seed=seed)[0]


def fit_paths(samples, degree=None, *, max_degree=MAX_DEGREE, seed=0) -> list[PathFit]:
    """:class:`PathFit` of each :class:`PathSamples` (module docstring, step 4).

    ``degree``: the total degree (1-10), or None (default) for the smallest whose
    validation error is within :data:`DEGREE_SLACK` of the best up to
    ``max_degree`` (and :data:`MAX_TERMS` terms); the validation points, a
    :data:`VALIDATION_FRACTION` of the design, are drawn with ``seed``.
    Moment-arm rows are weighted by :data:`MOMENT_ARM_WEIGHT` (rotational
    coordinates) or :data:`MOMENT_ARM_WEIGHT_M` (translational). Paths sampled
    together (one group of :func:`sample_paths`) with the same glitch-free
    points share one basis and normal matrix.
    """
    if degree is not None and not (isinstance(degree, int) and 1 <= degree <= MAX_EXPONENT):
        raise PathFitError(f"degree must be an integer 1-{MAX_EXPONENT}, got {degree!r}")
    if not (isinstance(max_degree, int) and 1 <= max_degree <= MAX_EXPONENT):
        raise PathFitError(f"max_degree must be an integer 1-{MAX_EXPONENT}, got {max_degree!r}")
    samples = list(samples)
    shared: dict[tuple, list[int]] = {}
    for i, s in enumerate(samples):
        if not isinstance(s, PathSamples):
            raise PathFitError(f"samples[{i}]: expected PathSamples (from sample_paths), got {type(s).__name__}")
        shared.setdefault((id(s.q), s.coordinates, s.kinds, tuple(sorted(s.box.items())), s.keep.tobytes()),
                          []).append(i)
    out = [None] * len(samples)
    for idx in shared.values():
        t0 = time.perf_counter()
        s0 = samples[idx[0]]
        d = len(s0.coordinates)
        w = np.array([MOMENT_ARM_WEIGHT_M if k == "translational" else MOMENT_ARM_WEIGHT for k in s0.kinds])
        q = s0.q[s0.keep]
        holdout = np.zeros(len(q), dtype=bool)
        holdout[np.random.default_rng([seed, 2]).permutation(len(q))[:int(round(VALIDATION_FRACTION * len(q)))]] = True
        lo = np.array([s0.box[c][0] for c in s0.coordinates])
        hi = np.array([s0.box[c][1] for c in s0.coordinates])
        lmt = np.stack([samples[i].lmt[s0.keep] for i in idx], axis=1)
        r = np.stack([samples[i].r[s0.keep] for i in idx], axis=2)
        fits = _fit(q, lmt, r, holdout, degree, w, _max_degree(d, max_degree), lo, hi)
        seconds = (time.perf_counter() - t0) / len(idx)
        for i, (E, c, deg, scores) in zip(idx, fits):
            s = samples[i]
            el, er = _errors(s.q_test[s.keep_test], s.lmt_test[s.keep_test], s.r_test[s.keep_test], E, c)
            fl, fr = _errors(q, s.lmt[s.keep], s.r[s.keep], E, c)
            stats = {**_stats(el, er, s.coordinates), **_stats(fl, fr, s.coordinates, "fit_"),
                     "degree": deg, "terms": len(E), "samples": int(s.keep.sum()),
                     "dropped": int((~s.keep).sum()), "test_samples": int(s.keep_test.sum()),
                     "test_dropped": int((~s.keep_test).sum()), "scores": scores, "seconds": seconds}
            out[i] = PathFit(s.muscle, s.coordinates, E, c, deg, dict(s.box), stats)
    return out


def fit_muscle_paths(osim_model, muscles=None, box=None, *, n=None, seed=0, degree=None, max_degree=MAX_DEGREE,
                     state=None, glitch_tol=GLITCH_TOL, progress=None) -> tuple[list[PathFit], list[PathSamples]]:
    """Every step for ``muscles`` (names; default all of the model's):
    :func:`crossed_coordinates`, :func:`default_box` for the coordinates ``box``
    leaves out, :func:`sample_paths` and :func:`fit_paths`. ``progress(done,
    total, message)`` is :func:`sample_paths`' (OpenSim's sample points, most of
    the time), then ``(1, 1, ...)`` once the fits are done. Returns (fits,
    samples), in the muscles' order."""
    state = osim_model.initSystem() if state is None else state
    if muscles is None:
        ms = osim_model.getMuscles()
        muscles = [ms.get(i).getName() for i in range(ms.getSize())]
    coords = _crossed(_opensim(), osim_model, state, _reduction(osim_model), muscles, True)
    needed = sorted({c for cs in coords.values() for c in cs})
    for c in box or {}:
        if c not in needed:
            raise PathFitError(f"box: no muscle given crosses coordinate {c!r} (they cross {', '.join(needed)})")
    full = default_box(osim_model, needed)
    full.update(box or {})
    samples = sample_paths(osim_model, muscles, coords, full, n, seed, state=state, glitch_tol=glitch_tol,
                           progress=progress)
    fits = fit_paths(samples, degree, max_degree=max_degree, seed=seed)
    if progress is not None:
        progress(1, 1, f"fitted {len(fits)} paths")
    return fits, samples
