"""The immutable, validated in-memory model (the pinocchio-style "Model").

A :class:`Model` is built only by :func:`nmsim.models.load_model` (from a TOML
model file of format 1 or 2, or the text or dict of one), after validation.
Arrays are read-only and in SI units: kg, m, kg m^2, N, s, rad.

Layout (format 2, see ``docs/models.md``): a tree of joints of any type
(:data:`JOINT_TYPES`, 0 to 6 coordinates each, coupled and locked coordinates
eliminated); joint ``i`` moves segment ``i`` (``segments[i]`` is
``joints[i].child``), and joints are listed from the root outwards (a joint's
parent segment is the child of an earlier joint, or the ground). Each muscle
has a ``family`` (its musculotendon laws, :mod:`nmsim.muscle.families`), the
family's parameters and a path (:mod:`nmsim.geometry.paths`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

GROUND = "ground"


def _frozen(a, dtype=float) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Segment:
    """A rigid body: ``mass`` (kg), ``com`` (3,) m in the segment frame,
    ``inertia`` (6,) = [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] kg m^2 about the centre
    of mass, in the segment frame (OpenSim's order)."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "com", _frozen(self.com))
        object.__setattr__(self, "inertia", _frozen(self.inertia))


@dataclass(frozen=True, eq=False)
class Frame:
    """A named frame fixed on a segment: ``origin`` (3,) m and ``orientation``
    (3,) rad (body-fixed X-Y-Z rotations) place it in ``segment``'s frame. An
    imported model records each OpenSim body whose frame is not a segment's
    frame as one (a body welded to another, or a body frame offset from its
    joint's child frame), under the body's name, so that loads and actuators
    given on OpenSim bodies find their place."""

    name: str
    segment: str
    origin: np.ndarray
    orientation: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "origin", _frozen(self.origin))
        object.__setattr__(self, "orientation", _frozen(self.orientation))


#: Joint types of a model file (``type`` of a ``[[joints]]`` table), each one
#: joint model of :mod:`nmsim.skeleton.joints`, and their coordinates' kinds.
JOINT_TYPES = ("revolute", "prismatic", "universal", "planar", "weld", "free", "custom")
#: The unit of a coordinate, by kind.
#: (OpenSim's "Coupled" motion type: a custom joint's coordinate that drives rotations and
#: translations, such as a knee angle; its value is an angle.)
COORDINATE_UNITS = {"rotational": "rad", "translational": "m", "coupled": "rad"}


@dataclass(frozen=True, eq=False)
class Coordinate:
    """One generalized coordinate: ``name``, ``q_rest`` and ``range`` (2,), in
    rad for a ``"rotational"`` coordinate and m for a ``"translational"`` one
    (``kind``, set by its joint model)."""

    name: str
    q_rest: float
    range: np.ndarray
    kind: str = "rotational"

    def __post_init__(self):
        object.__setattr__(self, "range", _frozen(self.range))
        object.__setattr__(self, "q_rest", float(self.q_rest))

    @property
    def unit(self) -> str:
        """``"rad"`` or ``"m"``."""
        return COORDINATE_UNITS[self.kind]


@dataclass(frozen=True, eq=False)
class TransformAxis:
    """One axis of a custom joint's SpatialTransform (OpenSim's TransformAxis):
    a unit ``axis`` (3,), the ``coordinate`` it follows (a name, or None for a
    constant) and its ``function`` (:class:`nmsim.skeleton.functions.FunctionData`)
    of that coordinate: rad of rotation (axes 0-2) or m of translation (3-5)."""

    axis: np.ndarray
    coordinate: object
    function: object

    def __post_init__(self):
        object.__setattr__(self, "axis", _frozen(self.axis))


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint: ``origin`` (3,) m and ``orientation`` (3,) rad (body-fixed X-Y-Z
    rotations) place the joint's parent-side frame in the parent segment's
    frame, ``child_origin`` and ``child_orientation`` its child-side frame in
    the child segment's frame (zero: the segment frame is the child-side frame).

    ``type`` (:data:`JOINT_TYPES`) names its joint model
    (:mod:`nmsim.skeleton.joints`): ``revolute`` (about ``axis``) and
    ``prismatic`` (along ``axis``) have one coordinate, named ``name`` unless
    ``coordinates`` names it, with ``q_rest`` and ``range`` (rad or m);
    ``universal`` (``axes``: two unit vectors) two, ``planar`` (rotation z,
    translations x, y) three, ``free`` six (X-Y-Z rotations, then translations),
    ``weld`` none, and ``custom`` (``axes``: six :class:`TransformAxis`, three
    rotations then three translations) one per coordinate its axes follow.
    ``coordinates`` is a tuple of :class:`Coordinate` (each one's ``kind`` is
    set from the joint model)."""

    name: str
    parent: str
    child: str
    origin: np.ndarray
    orientation: np.ndarray
    axis: np.ndarray = None
    q_rest: float = float("nan")
    range: np.ndarray = None
    type: str = "revolute"
    coordinates: tuple = ()
    axes: tuple = ()
    child_origin: np.ndarray = None
    child_orientation: np.ndarray = None

    def __post_init__(self):
        for k in ("origin", "orientation", "axis", "range", "child_origin", "child_orientation"):
            v = getattr(self, k)
            if v is None and k.startswith("child"):
                v = np.zeros(3)
            object.__setattr__(self, k, None if v is None else _frozen(v))
        if self.type not in JOINT_TYPES:
            raise ValueError(f"joint {self.name!r}: type must be one of {', '.join(JOINT_TYPES)}, got {self.type!r}")
        coords = tuple(self.coordinates)
        if self.type in ("revolute", "prismatic") and not coords:
            coords = (Coordinate(self.name, self.q_rest, self.range),)
        kinds = self.joint_model().coordinate_kind
        if len(kinds) != len(coords):
            raise ValueError(f"joint {self.name!r}: a {self.type} joint has {len(kinds)} coordinates, "
                             f"got {len(coords)}")
        from nmsim.skeleton.joints import COORD_KIND_NAMES

        coords = tuple(Coordinate(c.name, c.q_rest, c.range, COORD_KIND_NAMES[k]) for c, k in zip(coords, kinds))
        object.__setattr__(self, "coordinates", coords)
        object.__setattr__(self, "axes", tuple(self.axes))
        if len(coords) == 1:
            object.__setattr__(self, "q_rest", coords[0].q_rest)
            object.__setattr__(self, "range", coords[0].range)

    def joint_model(self):
        """The :class:`nmsim.skeleton.joints.Joint` of this joint (its X_J(q), S(q), c_J)."""
        from nmsim.skeleton import joints as jt

        def unit(v):
            v = np.asarray(v, dtype=float)
            return v / np.linalg.norm(v)

        if self.type == "revolute":
            return jt.revolute(unit(self.axis))
        if self.type == "prismatic":
            return jt.prismatic(unit(self.axis))
        if self.type == "universal":
            return jt.universal(unit(self.axes[0]), unit(self.axes[1]))
        if self.type == "planar":
            return jt.planar()
        if self.type == "weld":
            return jt.weld()
        if self.type == "free":
            return jt.free()
        names = [c.name for c in self.coordinates]
        order = list(dict.fromkeys(a.coordinate for a in self.axes if a.coordinate is not None))
        if names and set(order) != set(names):
            raise ValueError(f"joint {self.name!r}: its axes follow {order}, its coordinates are {names}")
        index = {n: k for k, n in enumerate(names or order)}
        return jt.custom(np.array([a.axis for a in self.axes]),
                         [-1 if a.coordinate is None else index[a.coordinate] for a in self.axes],
                         [a.function for a in self.axes])


@dataclass(frozen=True, eq=False)
class ConstantPath:
    """The paper's path (14)-(15): ``lmt = lmt_rest - sum_j r_j (q_j - q_rest_j)``
    with ``moment_arms = {joint name: r_j}`` (m) and ``lmt_rest`` (m)."""

    moment_arms: dict
    lmt_rest: float
    type: str = "constant"

    def __post_init__(self):
        object.__setattr__(self, "moment_arms", MappingProxyType(dict(self.moment_arms)))


@dataclass(frozen=True, eq=False)
class PolynomialPath:
    """``lmt = sum_k coefficients[k] prod_j q_{coordinates[j]}^exponents[k][j]`` (m)."""

    coordinates: tuple
    exponents: np.ndarray
    coefficients: np.ndarray
    type: str = "polynomial"

    def __post_init__(self):
        object.__setattr__(self, "coordinates", tuple(self.coordinates))
        object.__setattr__(self, "exponents", _frozen(self.exponents, dtype=np.int64))
        object.__setattr__(self, "coefficients", _frozen(self.coefficients))


@dataclass(frozen=True, eq=False)
class Muscle:
    """A musculotendon unit: ``family`` names its laws
    (:data:`nmsim.muscle.families.FAMILIES`), ``params`` the family's
    parameters (SI units), ``path`` a :class:`ConstantPath` or
    :class:`PolynomialPath`."""

    name: str
    family: str
    params: dict
    path: object

    def __post_init__(self):
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))


def _freeze(x):
    """A read-only copy of plain data: dicts -> mappings, lists -> tuples."""
    if isinstance(x, (dict, MappingProxyType)):
        return MappingProxyType({k: _freeze(v) for k, v in x.items()})
    if isinstance(x, (list, tuple)):
        return tuple(_freeze(v) for v in x)
    return x


def thaw(x):
    """The plain-data (dicts, lists) copy of :func:`_freeze`'s result."""
    if isinstance(x, (dict, MappingProxyType)):
        return {k: thaw(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [thaw(v) for v in x]
    return x


@dataclass(frozen=True, eq=False)
class Model:
    """A musculoskeletal model: a tree of joints with muscles.

    - ``name``; ``gravity`` (3,) m/s^2 in the ground frame;
    - ``segments``, ``joints``, ``muscles``: tuples of :class:`Segment`,
      :class:`Joint`, :class:`Muscle`;
    - ``source``: the TOML text it was loaded from; ``path``: its file or
      ``"builtin:NAME"``; ``file_format``: 1 or 2 (format 1 is converted on load);
      ``angle_reference``: a format-1 file's ``"hanging"``/``"horizontal"`` (else "");
    - ``warnings``: one-line plausibility warnings found at load time
      (:func:`nmsim.models.plausibility.plausibility_warnings`), ``()`` if none.
    - ``path_box`` (n_joints, 2) rad: per joint, the ``[lo, hi]`` where the paths
      are valid (a file's ``[path_box]``, e.g. the box an imported model's
      polynomials were fitted over); ``-inf, +inf`` for a joint not listed;
    - ``couplers``, ``locked``: coupled coordinates (:class:`nmsim.skeleton.reduction.Coupler`)
      and ``{name: value}`` of locked ones; ``forces``: the passive generalized-force
      elements on one coordinate (:class:`nmsim.skeleton.forces.GeneralizedForce`, the file's
      ``[[forces]]`` with a ``coordinate``); ``path_forces``: those with a path of their own
      (:class:`nmsim.skeleton.forces.PathForce`, ``[[forces]]`` with a ``path``: OpenSim's PathSpring);
      ``actuators``: ideal actuators (:class:`nmsim.skeleton.forces.Actuator`, ``[[actuators]]``),
      which the force-sharing QP uses next to the muscles; ``frames``: named
      :class:`Frame` s fixed on segments (OpenSim's bodies welded to a segment);
    - ``provenance``: a read-only mapping, the file's ``[provenance]`` table
      (an imported model's source, its sha256, the fit settings and residuals),
      or None.

    >>> from nmsim import load_model
    >>> m = load_model("rengifo2010")
    >>> m.n_joints, m.n_muscles, m.joint_names
    (2, 6, ('shoulder', 'elbow'))
    """

    name: str
    gravity: np.ndarray
    segments: tuple
    joints: tuple
    muscles: tuple
    source: str = field(default="", repr=False)
    path: str = ""
    file_format: int = 2
    angle_reference: str = ""
    warnings: tuple = ()
    path_box: np.ndarray = None
    provenance: object = None
    couplers: tuple = ()
    locked: object = None
    forces: tuple = ()
    actuators: tuple = ()
    frames: tuple = ()
    path_forces: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "gravity", _frozen(self.gravity))
        object.__setattr__(self, "frames", tuple(self.frames))
        object.__setattr__(self, "couplers", tuple(self.couplers))
        object.__setattr__(self, "forces", tuple(self.forces))
        object.__setattr__(self, "path_forces", tuple(self.path_forces))
        object.__setattr__(self, "actuators", tuple(self.actuators))
        object.__setattr__(self, "locked", MappingProxyType({str(k): float(v)
                                                             for k, v in dict(self.locked or {}).items()}))
        object.__setattr__(self, "_cache", {})
        object.__setattr__(self, "joints", tuple(self.joints))
        n = len(self.coordinates)
        box = (np.tile([-np.inf, np.inf], (n, 1)) if self.path_box is None
               else np.array(self.path_box, dtype=float).reshape(n, 2))
        object.__setattr__(self, "path_box", _frozen(box))
        if self.provenance is not None:
            object.__setattr__(self, "provenance", _freeze(self.provenance))
        object.__setattr__(self, "warnings", tuple(self.warnings))
        for k in ("segments", "muscles"):
            object.__setattr__(self, k, tuple(getattr(self, k)))

    # ------------------------------------------------------------ names, sizes
    @property
    def all_coordinates(self) -> tuple:
        """Every :class:`Coordinate` of the joints, in the tree's order (dependent and locked ones included)."""
        return self._cached("all_coordinates", lambda: tuple(c for j in self.joints for c in j.coordinates))

    @property
    def coordinates(self) -> tuple:
        """The independent, unlocked :class:`Coordinate` s: the q of the controller, the QP,
        the kernel and the outputs, in order."""
        def build():
            by_name = {c.name: c for c in self.all_coordinates}
            return tuple(by_name[n] for n in self.reduction.coordinate_names)
        return self._cached("coordinates", build)

    @property
    def coordinate_names(self) -> tuple:
        """Names of :attr:`coordinates`."""
        return tuple(c.name for c in self.coordinates)

    @property
    def coordinate_units(self) -> tuple:
        """``"rad"`` or ``"m"`` for each of :attr:`coordinates`."""
        return tuple(c.unit for c in self.coordinates)

    @property
    def n_coordinates(self) -> int:
        return len(self.coordinates)

    def generalized_forces(self, q, qdot) -> np.ndarray:
        """The passive elements' generalized forces (:attr:`forces` and :attr:`path_forces`,
        :mod:`nmsim.skeleton.forces`) at the independent ``q`` (rad or m) and ``qdot`` (rad/s or
        m/s): (n_coordinates,), N m or N."""
        from nmsim.skeleton.forces import generalized_forces

        n = self.n_coordinates
        q, qd = np.asarray(q, dtype=float).reshape(n), np.asarray(qdot, dtype=float).reshape(n)
        return generalized_forces(self.forces, self.coordinate_names, q, qd, self.path_forces,
                                  self.path_force_table, self.n_path_rows - len(self.path_forces))

    def full_coordinates(self, q) -> dict:
        """``{name: value}`` (rad or m) of every coordinate of the model at the
        independent ``q``: dependent ones by their coupler, locked ones constant."""
        return self.reduction.full_coordinates(np.asarray(q, dtype=float))

    # "joints" name the coordinates where every joint is a one-coordinate revolute
    # (the paper's arms); for any model they are the independent coordinates
    @property
    def n_joints(self) -> int:
        """Number of independent coordinates (:attr:`n_coordinates`)."""
        return len(self.coordinates)

    def check_drivers(self, tool: str) -> None:
        """Raise :class:`~nmsim.errors.OptionValueError` when the model has neither
        muscles nor actuators (a passive model, e.g. OpenSim's walker without its
        contact): ``tool`` (a controller, static optimization) has nothing to share a
        torque over. Forward runs need no drivers."""
        if self.n_muscles == 0 and self.n_actuators == 0:
            from nmsim.errors import OptionValueError

            raise OptionValueError(f"{tool}: model {self.name!r} has neither muscles nor actuators, so nothing "
                                   f"can produce its torques (a passive model runs forward only: nmsim forward)")

    @property
    def actuator_names(self) -> tuple:
        """Names of :attr:`actuators`, in order (the result's ``actuator`` dimension)."""
        return tuple(a.name for a in self.actuators)

    @property
    def n_actuators(self) -> int:
        return len(self.actuators)

    @property
    def n_muscles(self) -> int:
        return len(self.muscles)

    @property
    def joint_names(self) -> tuple:
        """The independent coordinates' names (:attr:`coordinate_names`)."""
        return self.coordinate_names

    @property
    def muscle_names(self) -> tuple:
        return tuple(m.name for m in self.muscles)

    @property
    def segment_names(self) -> tuple:
        return tuple(s.name for s in self.segments)

    @property
    def families(self) -> tuple:
        return tuple(m.family for m in self.muscles)

    @property
    def q_rest(self) -> np.ndarray:
        """Rest posture (rad or m), (n_coordinates,)."""
        return self._cached("q_rest", lambda: _frozen([c.q_rest for c in self.coordinates]))

    @property
    def q_range(self) -> np.ndarray:
        """Coordinate ranges (rad or m), (n_coordinates, 2)."""
        return self._cached("q_range", lambda: _frozen([c.range for c in self.coordinates]).reshape(-1, 2))

    def muscle_param(self, key: str) -> np.ndarray:
        """Parameter ``key`` of every muscle, (n_muscles,) (SI units); a
        ``KeyError`` names the muscles whose family lacks it."""
        def build():
            missing = [m.name for m in self.muscles if key not in m.params]
            if missing:
                raise KeyError(f"muscle parameter {key!r} is not defined for {', '.join(missing)}")
            return _frozen([m.params[key] for m in self.muscles])
        return self._cached(("param", key), build)

    def shared_param(self, column: int) -> np.ndarray:
        """Column ``column`` (0 fo, 1 lo, 2 ls) of every muscle's parameter row,
        whatever its family: every family's row starts with these three
        (:mod:`nmsim.muscle.families.dispatch`)."""
        from nmsim.muscle.families import FAMILIES

        return self._cached(("shared", column), lambda: _frozen(
            [m.params[FAMILIES[m.family].parameter_names()[column]] for m in self.muscles]))

    fo = property(lambda self: self.shared_param(0), doc="Maximal isometric force (N), any family.")
    lo = property(lambda self: self.shared_param(1), doc="Optimal fiber length (m), any family.")
    ls = property(lambda self: self.shared_param(2), doc="Tendon slack length (m), any family.")
    # parameters of the rengifo2010 family only: a model with other muscles raises a KeyError
    # naming them (use muscle_param with the family's own names, e.g. "activation_time_constant")
    Kt = property(lambda self: self.muscle_param("Kt"),
                  doc="Tendon stiffness of (2) (-), rengifo2010 muscles only (KeyError naming the others).")
    tau_a = property(lambda self: self.muscle_param("tau_a"),
                     doc="Activation time constant of (1) (s), rengifo2010 muscles only (KeyError otherwise).")
    tau_d = property(lambda self: self.muscle_param("tau_d"),
                     doc="Deactivation time constant of (1) (s), rengifo2010 muscles only (KeyError otherwise).")

    # ------------------------------------------------------------ packed forms
    def _cached(self, key, build):
        c = self._cache
        if key not in c:
            c[key] = build()
        return c[key]

    @property
    def tree(self):
        """The packed skeleton (:class:`nmsim.skeleton.tree.Tree`): each
        joint's joint model (:meth:`Joint.joint_model`), over every coordinate."""
        def build():
            from nmsim.skeleton import joints as jt
            from nmsim.skeleton.tree import build_tree

            index = {s.name: i for i, s in enumerate(self.segments)}
            return build_tree(
                [j.joint_model() for j in self.joints],
                parent=np.array([-1 if j.parent == GROUND else index[j.parent] for j in self.joints]),
                origin=np.array([j.origin for j in self.joints]),
                orientation=np.array([j.orientation for j in self.joints]),
                mass=np.array([s.mass for s in self.segments]),
                com=np.array([s.com for s in self.segments]),
                inertia=np.array([s.inertia for s in self.segments]),
                gravity=np.array(self.gravity),
                child_origin=np.array([j.child_origin for j in self.joints]),
                child_orientation=np.array([j.child_orientation for j in self.joints]))
        return self._cached("tree", build)

    @property
    def reduction(self):
        """The map from the independent coordinates to the tree's: the
        couplers and locked coordinates eliminated
        (:class:`nmsim.skeleton.reduction.ReducedCoordinates`)."""
        def build():
            from nmsim.skeleton.reduction import build_reduction

            return build_reduction([c.name for c in self.all_coordinates], self.couplers, dict(self.locked))
        return self._cached("reduction", build)

    def _path_table(self, paths):
        """The sparse polynomial (:class:`nmsim.geometry.paths.PathTable`) of ``paths``, row i path i."""
        from nmsim.geometry.paths import build_path_table

        jidx = {n: i for i, n in enumerate(self.coordinate_names)}
        terms = []
        for i, p in enumerate(paths):
            if p.type == "constant":
                c0 = p.lmt_rest + sum(r * self.q_rest[jidx[jn]] for jn, r in p.moment_arms.items())
                terms.append((i, c0, {}))
                terms += [(i, -r, {jidx[jn]: 1}) for jn, r in p.moment_arms.items() if r != 0.0]
            else:
                cols = [jidx[c] for c in p.coordinates]
                for coef, row in zip(p.coefficients, p.exponents):
                    terms.append((i, float(coef), {cols[k]: int(e) for k, e in enumerate(row) if e}))
        return build_path_table(self.n_joints, terms)

    @property
    def path_table(self):
        """All muscles' paths as one sparse polynomial (:class:`nmsim.geometry.paths.PathTable`)."""
        return self._cached("path_table", lambda: self._path_table([m.path for m in self.muscles]))

    @property
    def path_force_table(self):
        """The paths of :attr:`path_forces`, then of the path actuators (:attr:`actuators` of
        type ``path``), as one sparse polynomial (:meth:`path_row` gives an element's row)."""
        return self._cached("path_force_table", lambda: self._path_table(
            [f.path for f in self.path_forces] + [a.path for a in self.actuators if a.type == "path"]))

    @property
    def n_path_rows(self) -> int:
        """The rows of :attr:`path_force_table`: path forces and path actuators."""
        return len(self.path_forces) + sum(a.type == "path" for a in self.actuators)

    def path_row(self, name: str) -> int:
        """The row of the path force or path actuator ``name`` in :attr:`path_force_table`."""
        names = [f.name for f in self.path_forces] + [a.name for a in self.actuators if a.type == "path"]
        if name not in names:
            raise KeyError(f"{name!r} is not a path force or path actuator of {self.name!r}")
        return names.index(name)

    @property
    def lmt_rest(self) -> np.ndarray:
        """``lmt_rest`` (m) of each constant path of (15); NaN for a polynomial path."""
        return self._cached("lmt_rest", lambda: _frozen([m.path.lmt_rest if m.path.type == "constant"
                                                         else np.nan for m in self.muscles]))

    @property
    def constant_paths(self) -> bool:
        """True when every path is constant, so R does not depend on q."""
        return all(m.path.type == "constant" for m in self.muscles)

    # ------------------------------------------------------------ physics
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space mass matrix M(q) of (13) (CRBA), kg m^2, (n, n)."""
        from nmsim.skeleton.reduction import mass_matrix

        return mass_matrix(self.tree, self.reduction, np.asarray(q, dtype=float))

    def bias_forces(self, q, qdot) -> np.ndarray:
        """``C(q, qdot) qdot + G(q)`` of (13) (RNEA with qdd = 0), N m, (n,)."""
        return self.inverse_dynamics(q, qdot, np.zeros(self.n_joints))

    def gravity_torque(self, q) -> np.ndarray:
        """``G(q)`` of (13), N m, (n,)."""
        return self.bias_forces(q, np.zeros(self.n_joints))

    def inverse_dynamics(self, q, qdot, qddot) -> np.ndarray:
        """Joint torques ``M qdd + C qd + G`` of (13) (RNEA), N m, (n,)."""
        from nmsim.skeleton.reduction import inverse_dynamics

        return inverse_dynamics(self.tree, self.reduction, *(np.asarray(v, dtype=float) for v in (q, qdot, qddot)))

    def forward_dynamics(self, q, qdot, tau) -> np.ndarray:
        """Joint accelerations solving (13) for ``tau`` (N m), rad/s^2, (n,)."""
        from nmsim.skeleton.reduction import forward_dynamics_py

        return forward_dynamics_py(self.tree, self.reduction, *(np.asarray(v, dtype=float) for v in (q, qdot, tau)))

    def musculotendon_lengths(self, q) -> np.ndarray:
        """``lmt(q)`` (m), (n_muscles,) or (..., n_muscles): (15) or polynomial."""
        from nmsim.geometry.paths import musculotendon_lengths

        return musculotendon_lengths(self, q)

    def moment_arms(self, q=None) -> np.ndarray:
        """``R(q) = -d lmt/dq`` (m), (n_joints, n_muscles); ``q`` defaults to
        ``q_rest`` (any posture for constant paths)."""
        from nmsim.geometry.paths import moment_arms

        return moment_arms(self, self.q_rest if q is None else q)

    # ------------------------------------------------------------ points and wrenches
    @property
    def frame_names(self) -> tuple:
        """The names :meth:`frame_pose` and the point methods take: ``"ground"``, the
        segments and the :attr:`frames` (a frame named like a segment is that frame)."""
        return (GROUND, *dict.fromkeys([s.name for s in self.segments] + [f.name for f in self.frames]))

    def _frame_in_tree(self, frame: str):
        """``(body, R, p)``: the tree body that carries ``frame`` and the frame's
        placement in that body's child-side frame M (R maps the frame's coordinates
        to M's, p m); body -1 for the ground."""
        def build():
            from nmsim.skeleton.tree import rotation_xyz

            seg = {}
            for i, j in enumerate(self.joints):     # segment frame in M: x_M = Rc^T (x_seg - rc)
                Rc = rotation_xyz(j.child_orientation)
                seg[j.child] = (i, Rc.T, -Rc.T @ np.asarray(j.child_origin, dtype=float))
            out = {GROUND: (-1, np.eye(3), np.zeros(3)), **seg}
            for f in self.frames:
                b, R, p = seg[f.segment]
                out[f.name] = (b, R @ rotation_xyz(f.orientation), R @ np.asarray(f.origin, dtype=float) + p)
            return out
        table = self._cached("frames_in_tree", build)
        if not isinstance(frame, str) or frame not in table:
            from nmsim.models.schema import _did_you_mean

            raise ValueError(f"no frame named {frame!r} in model {self.name!r}"
                             f"{_did_you_mean(str(frame), list(table), 'frames')}")
        return table[frame]

    def _tree_q(self, q):
        from nmsim.skeleton.reduction import full_state_py

        n = self.n_coordinates
        qi = np.asarray(q, dtype=float).reshape(n)
        return full_state_py(self.reduction, qi, np.zeros(n))[0]

    def frame_pose(self, q, frame: str):
        """``(R (3, 3), p (3,))``: ``frame`` (:attr:`frame_names`) in the ground frame at
        the independent ``q`` (rad or m); R maps the frame's coordinates to the ground's, p m."""
        from nmsim.skeleton.tree import body_poses

        b, Rf, pf = self._frame_in_tree(frame)
        if b < 0:
            return np.eye(3), np.zeros(3)
        R, p = body_poses(self.tree, self._tree_q(q))
        return R[b] @ Rf, p[b] + R[b] @ pf

    def point_position(self, q, frame: str, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Position (3,) m in the ground frame of ``point`` (3,) m, fixed in ``frame``,
        at the independent ``q`` (forward kinematics)."""
        R, p = self.frame_pose(q, frame)
        return p + R @ np.asarray(point, dtype=float).reshape(3)

    def wrench_forces(self, q, frame: str, point, force, torque=None, *, point_in_ground=False) -> np.ndarray:
        """Generalized forces (n_coordinates,) N m or N of a force ``force`` (3,) N at
        ``point`` (3,) m and a torque ``torque`` (3,) N m on the segment that carries
        ``frame``; force and torque in the ground frame, the point fixed in ``frame``
        (or, ``point_in_ground``, in the ground frame: where the body is at q).
        Virtual work in the independent coordinates: ``J_r^T (J_p^T F + J_w^T T)``
        (:func:`nmsim.skeleton.tree.wrench_forces`, J_r the coupler map's Jacobian)."""
        from nmsim.skeleton.reduction import jacobian
        from nmsim.skeleton.tree import wrench_generalized_forces

        b, Rf, pf = self._frame_in_tree(frame)
        if b < 0:
            return np.zeros(self.n_coordinates)
        pt = np.asarray(point, dtype=float).reshape(3)
        if not point_in_ground:
            pt = Rf @ pt + pf
        qt = self._tree_q(q)
        tau = wrench_generalized_forces(self.tree, qt, b, pt, force, torque, in_ground=point_in_ground)
        if self.reduction.reduction.identity:
            return tau
        return jacobian(self.reduction, np.asarray(q, dtype=float).reshape(self.n_coordinates))[0].T @ tau

    def point_jacobian(self, q, frame: str, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """``d x / d q`` (3, n_coordinates): the linear-velocity Jacobian of ``point``
        (3,) m fixed in ``frame``, in the ground frame, over the independent
        coordinates (m/rad or dimensionless); row k is :meth:`wrench_forces` of a unit force along ground axis k."""
        return np.stack([self.wrench_forces(q, frame, point, e) for e in np.eye(3)])

    # ------------------------------------------------------------ editing
    def replace(self, **changes) -> "Model":
        """A copy with some fields changed, re-validated through the loader.

        Muscle parameters (``fo``, ``lo``, ``Kt``...) and ``lmt_rest``
        (constant paths) accept a scalar (all muscles) or one value per muscle;
        ``q_rest`` one value or one per independent coordinate (rad or m, in
        :attr:`coordinate_names`' order), or ``{coordinate: value}`` for some of them (a
        multi-coordinate joint's too); ``mass`` one value or one per
        segment; ``inertia`` 6 values (or one isotropic moment), for all or per
        segment; ``name`` and ``gravity``
        (3 numbers) replace the top-level keys; ``path_box`` (``{joint: (lo,
        hi)}`` in rad, merged into the model's box; ``None`` removes it); ``forces`` (a list of
        :class:`nmsim.skeleton.forces.GeneralizedForce` or their tables; ``None`` removes them), ``actuators``
        likewise (:class:`nmsim.skeleton.forces.Actuator`). ``source`` is regenerated, so
        the copy still round-trips to TOML (format 2).

        >>> from nmsim import load_model
        >>> m = load_model("rengifo2010").replace(Kt=30.0)
        >>> float(m.Kt[0])
        30.0
        """
        from nmsim.models.loader import actuator_dict, model_from_dict, model_to_dict

        d = model_to_dict(self)
        params = {k for mus in self.muscles for k in mus.params}
        for key, value in changes.items():
            if key == "name":
                d["name"] = value
            elif key == "gravity":
                d["gravity"] = [float(x) for x in np.asarray(value, dtype=float)]
            elif key in params:
                vals = np.broadcast_to(np.asarray(value, dtype=float), (self.n_muscles,))
                for mus, v in zip(d["muscles"], vals):
                    mus[key] = float(v)
            elif key == "mass":
                vals = np.broadcast_to(np.asarray(value, dtype=float), (len(self.segments),))
                for seg, v in zip(d["segments"], vals):
                    seg["mass"] = float(v)
            elif key == "inertia":
                vals = np.asarray(value, dtype=float)
                if vals.shape[-1:] != (6,):   # moments of an isotropic body, one or one per segment
                    vals = np.stack([[v, v, v, 0.0, 0.0, 0.0] for v in np.broadcast_to(vals, (len(self.segments),))])
                for seg, v in zip(d["segments"], np.broadcast_to(vals, (len(self.segments), 6))):
                    seg["inertia"] = [float(x) for x in v]
            elif key == "lmt_rest":
                vals = np.broadcast_to(np.asarray(value, dtype=float), (self.n_muscles,))
                for mus, v in zip(d["muscles"], vals):
                    if mus["path"]["type"] != "constant":
                        raise TypeError(f"Model.replace(lmt_rest=...): muscle {mus['name']!r} has a "
                                        f"{mus['path']['type']} path, which has no lmt_rest")
                    mus["path"]["lmt_rest"] = float(v)
            elif key == "q_rest":
                names = list(self.coordinate_names)
                if isinstance(value, dict):
                    unknown = [str(k) for k in value if k not in names]
                    if unknown:
                        raise TypeError(f"Model.replace(q_rest=...): no independent coordinate named "
                                        f"{', '.join(map(repr, unknown))} (coordinates: {', '.join(names)})")
                    new = {str(k): float(v) for k, v in value.items()}
                else:
                    new = dict(zip(names, map(float, np.broadcast_to(np.asarray(value, dtype=float),
                                                                       (len(names),)))))
                for jnt in d["joints"]:
                    if "coordinates" in jnt:              # a joint of several coordinates
                        for c in jnt["coordinates"]:
                            if c["name"] in new:
                                c["q_rest"] = new[c["name"]]
                    elif jnt["name"] in new and "q_rest" in jnt:   # one coordinate, named as its joint
                        jnt["q_rest"] = new[jnt["name"]]
            elif key == "forces":     # GeneralizedForce and PathForce elements (or their tables); None removes them
                from nmsim.models.loader import force_dict

                items = [] if value is None else list(value)
                d["forces"] = [force_dict(f) if hasattr(f, "params") else dict(f) for f in items]
                if not d["forces"]:
                    d.pop("forces")
            elif key == "actuators":  # Actuator elements (or their tables); None removes them
                d["actuators"] = [actuator_dict(a) if hasattr(a, "optimal_force") else dict(a)
                                  for a in ([] if value is None else list(value))]
                if not d["actuators"]:
                    d.pop("actuators")
            elif key == "path_box":   # {joint: (lo, hi)} (rad); None removes the box
                if value is None:
                    d.pop("path_box", None)
                elif not isinstance(value, dict):
                    raise TypeError(f"Model.replace(path_box=...): expected a dict {{joint: (lo, hi)}} in rad "
                                    f"or None, got {type(value).__name__}")
                else:
                    box = dict(d.get("path_box") or {})
                    box.update({str(j): [float(x) for x in lim] for j, lim in value.items()})
                    d["path_box"] = box
            else:
                raise TypeError(f"Model.replace() got an unexpected field {key!r} (allowed: name, gravity, "
                                f"mass, inertia, q_rest, lmt_rest, path_box, forces, actuators, {', '.join(sorted(params))})")
        if d.get("provenance"):   # the fits and glitches of paths (a removed path force's) no longer in the model
            have = {x["name"] for kind in ("muscles", "forces", "actuators") for x in d.get(kind, ()) if "path" in x}
            for kind in ("fits", "glitches"):
                if kind in d["provenance"]:
                    d["provenance"][kind] = [x for x in d["provenance"][kind] if x["muscle"] in have]
        return model_from_dict(d, origin=f"{self.path} (modified)")
