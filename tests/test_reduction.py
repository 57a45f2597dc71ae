"""Coupled and locked coordinates eliminated (nmsim.skeleton.reduction) against oracles nmsim
did not write: OpenSim 4.6 run live on the model-library files with couplers and locked
coordinates (its constraint errors at our full state, its constrained forward dynamics, its
M and inverse dynamics through the Jacobian), and finite differences of our own map."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from nmsim.skeleton import functions as fn
from nmsim.skeleton import joints as jt
from nmsim.skeleton import reduction as rd
from nmsim.skeleton import tree as tr

try:
    import opensim as osim
except ImportError:                 # pragma: no cover - the oracle is optional
    osim = None

needs_opensim = pytest.mark.skipif(osim is None, reason="opensim is not installed")
MODELS = Path(os.environ.get("NMSIM_OPENSIM_MODELS", "/work/shared/opensim/models"))
#: library files with CoordinateCouplerConstraints (all with one independent coordinate and
#: scale_factor 1) or locked coordinates that tree_from_opensim can read
COUPLED_FILES = ["Leg6Dof9Musc/leg6dof9musc.osim", "Leg39/leg39.osim", "Rajagopal/Rajagopal2016.osim",
                 "WristModel/wrist.osim", "Jumper/DynamicJumperModel.osim"]
QERR_TOL = 1e-12      # m or rad
RTOL = 1e-6


def rel_err(got, ref):
    return float(np.linalg.norm(np.asarray(got) - ref) / max(np.linalg.norm(ref), 1e-300))


# --------------------------------------------------------------------------- a synthetic tree

def _synthetic():
    """A 5-body chain: a planar root, a pin, a custom knee, a slider and a pin, with one
    coordinate coupled by a scaled spline, one by a polynomial (a rotation driving a
    translation), one locked."""
    axes = np.vstack([np.eye(3)[[2, 0, 1]], np.eye(3)])
    tx = fn.simm_spline([-2.0, -1.0, 0.0, 1.0, 2.0], [-0.01, 0.005, 0.0, -0.004, 0.01])
    knee = jt.custom(axes, coordinates=[0, -1, -1, 0, -1, -1], functions=[None, None, None, tx, None, None])
    joints = [jt.planar(), jt.revolute([0, 0, 1]), knee, jt.prismatic([0, 1, 0]), jt.revolute([1, 0, 0])]
    rng = np.random.default_rng(3)
    kw = dict(joints=joints, parent=[-1, 0, 1, 2, 3], origin=rng.uniform(-0.3, 0.3, (5, 3)),
              orientation=rng.uniform(-0.5, 0.5, (5, 3)), mass=rng.uniform(1, 5, 5),
              com=rng.uniform(-0.2, 0.2, (5, 3)), inertia=[[0.1, 0.12, 0.08, 0.01, 0.0, 0.02]] * 5,
              gravity=[0.0, -9.80665, 0.0])
    tree = tr.build_tree(**kw)
    names = ["rz", "tx", "ty", "hip", "knee", "slide", "ankle"]
    couplers = [rd.Coupler("ankle", "knee", fn.simm_spline([-2.0, -0.5, 0.5, 2.0], [0.3, -0.2, 0.4, 0.1]), 0.7),
                rd.Coupler("slide", "hip", fn.polynomial([0.02, -0.05, 0.01]), 1.3)]
    return tree, rd.build_reduction(names, couplers, {"ty": 0.05})


def _q_of(red, qi):
    return rd.full_state_py(red, qi, np.zeros(red.reduction.ni))[0]


def _fd_jacobian(red, qi, h=1e-4):
    """dq/dq_i and d^2/dt^2 q(q_i + t qd_i) by 4th-order central differences."""
    cols = []
    for a in range(qi.size):
        e = np.zeros(qi.size)
        e[a] = h
        cols.append((-_q_of(red, qi + 2 * e) + 8 * _q_of(red, qi + e) - 8 * _q_of(red, qi - e)
                     + _q_of(red, qi - 2 * e)) / (12 * h))
    return np.array(cols).T


def _fd_jdot(red, qi, qdi, h=1e-3):
    f = [_q_of(red, qi + k * h * qdi) for k in (-2, -1, 0, 1, 2)]
    return (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h * h)


def test_reduction_roles_and_names():
    _, red = _synthetic()
    assert red.coordinate_names == ("rz", "tx", "hip", "knee")
    q = red.full_coordinates([0.1, 0.2, 0.3, 0.4])
    assert list(q) == ["rz", "tx", "ty", "hip", "knee", "slide", "ankle"]
    assert q["ty"] == 0.05 and q["knee"] == 0.4
    assert q["ankle"] == pytest.approx(0.7 * fn.evaluate(fn.simm_spline([-2.0, -0.5, 0.5, 2.0], [0.3, -0.2, 0.4, 0.1]),
                                                          np.array([0.4]))[0], abs=1e-15)
    assert q["slide"] == pytest.approx(1.3 * (0.02 * 0.09 - 0.05 * 0.3 + 0.01), abs=1e-15)


def test_jacobian_and_jdot_by_finite_differences():
    _, red = _synthetic()
    rng = np.random.default_rng(1)
    for _ in range(20):
        qi, qdi = rng.uniform(-1.5, 1.5, 4), rng.uniform(-2, 2, 4)
        J, jd = rd.jacobian(red, qi, qdi)
        assert rel_err(J, _fd_jacobian(red, qi)) < 1e-9
        assert rel_err(jd, _fd_jdot(red, qi, qdi)) < 1e-6
        assert np.all(J[2] == 0.0)                             # the locked row
        assert np.allclose(rd.full_state_py(red, qi, qdi)[1], J @ qdi, rtol=0, atol=1e-15)


def test_finite_difference_check_can_fail():
    _, red = _synthetic()
    bad = red.reduction._replace(value=np.where(red.reduction.role == rd.RED_COUPLED, 0.7001, red.reduction.value))
    qi, qdi = np.array([0.1, 0.2, 0.3, 0.4]), np.array([1.0, -1.0, 2.0, 1.5])
    J, jd = rd.jacobian(red, qi, qdi)
    Jb, jdb = rd.jacobian(bad, qi, qdi)
    q_bad = rd.ReducedCoordinates(red.names, red.coordinate_names, bad)
    assert rel_err(Jb, _fd_jacobian(red, qi)) > 1e-5           # a scale off by 1e-4 is seen
    assert rel_err(jdb, _fd_jdot(red, qi, qdi)) > 1e-5
    assert rel_err(J, _fd_jacobian(q_bad, qi)) > 1e-5


def test_reduced_dynamics_are_the_projected_full_dynamics():
    """J^T M J, J^T tau(J qdd_i + Jdot qd_i), and forward dynamics as its inverse, against the
    tree's own full M and RNEA with J written out in numpy."""
    tree, red = _synthetic()
    rng = np.random.default_rng(2)
    for _ in range(10):
        qi, qdi, qddi = rng.uniform(-1.5, 1.5, 4), rng.uniform(-2, 2, 4), rng.uniform(-5, 5, 4)
        q, qd = rd.full_state_py(red, qi, qdi)
        J, jd = rd.jacobian(red, qi, qdi)
        M = tr.mass_matrix(tree, q)
        Mr = rd.mass_matrix(tree, red, qi)
        assert rel_err(Mr, J.T @ M @ J) < 1e-14
        tau_i = rd.inverse_dynamics(tree, red, qi, qdi, qddi)
        ref = J.T @ (M @ (J @ qddi + jd) + tr.bias_forces(tree, q, qd))
        assert rel_err(tau_i, ref) < 1e-13
        assert rel_err(rd.forward_dynamics_py(tree, red, qi, qdi, tau_i), qddi) < 1e-11


def test_identity_shortcut_equals_the_mapped_path():
    """A reduction with no coupler and no lock is flagged ``identity`` and calls the tree's
    own kernels; the same map with the flag cleared goes through the map and J^T, and both
    give the same M, tau and qdd (to roundoff) on the synthetic tree's 7 coordinates."""
    tree, _ = _synthetic()
    red = rd.build_reduction(["rz", "tx", "ty", "hip", "knee", "slide", "ankle"]).reduction
    assert red.identity
    assert not _synthetic()[1].reduction.identity
    mapped = red._replace(identity=False)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, qd, qdd = rng.uniform(-1.5, 1.5, 7), rng.uniform(-2, 2, 7), rng.uniform(-5, 5, 7)
        for f, args in ((rd.mass_matrix, (q,)), (rd.inverse_dynamics, (q, qd, qdd)),
                        (rd.forward_dynamics_py, (q, qd, qdd))):
            fast, ref = f(tree, red, *args), f(tree, mapped, *args)
            assert rel_err(fast, ref) < 1e-13, f.__name__
        assert rel_err(rd.mass_matrix(tree, red, q), tr.mass_matrix(tree, q)) == 0.0


def test_status_and_errors():
    tree, red = _synthetic()
    r = red.reduction
    work = rd.make_reduction_workspace(tree)
    out = np.empty(r.ni)
    assert rd.reduced_inverse_dynamics(tree, r, np.zeros(2), np.zeros(4), np.zeros(4), out, work) == tr.TREE_BAD_SIZE
    assert np.all(np.isnan(out))
    assert rd.reduced_forward_dynamics(tree, r, np.zeros(4), np.zeros(4), np.zeros(4), out, work[:10]) == tr.TREE_BAD_SIZE
    with pytest.raises(ValueError, match="itself coupled"):
        rd.build_reduction(["a", "b", "c"], [rd.Coupler("b", "a", fn.linear(1, 0)), rd.Coupler("c", "b", fn.linear(1, 0))])
    with pytest.raises(ValueError, match="coupled twice"):
        rd.build_reduction(["a", "b"], [rd.Coupler("b", "a", fn.linear(1, 0))], {"b": 0.0})
    with pytest.raises(ValueError, match="not a coordinate"):
        rd.build_reduction(["a"], (), {"z": 0.0})
    # a coupler of a locked coordinate is locked too
    red2 = rd.build_reduction(["a", "b"], [rd.Coupler("b", "a", fn.linear(2.0, 0.1), 3.0)], {"a": 0.5})
    assert red2.coordinate_names == () and red2.full_coordinates([]) == {"a": 0.5, "b": 3.0 * 1.1}


# --------------------------------------------------------------------------- OpenSim, live

def _vec(v):
    return np.array([v.get(i) for i in range(v.size())])


class Constrained:
    """An OpenSim model with its forces off and its constraints and locks as the file has
    them (or as changed by ``prepare``), and our tree and reduction of it."""

    def __init__(self, path, prepare=None):
        from nmsim.skeleton.opensim_tree import reduction_from_opensim, tree_from_opensim
        osim.Logger.setLevelString("error")
        model = osim.Model(str(path))
        for k in range(model.getForceSet().getSize()):
            model.getForceSet().get(k).set_appliesForce(False)
        cs = model.getCoordinateSet()
        for k in range(cs.getSize()):
            cs.get(k).set_clamped(False)
            cs.get(k).set_prescribed(False)
        if prepare is not None:
            prepare(model)
        self.state = model.initSystem()
        self.model = model
        self.kw, self.names = tree_from_opensim(model)
        self.tree = tr.build_tree(**self.kw)
        self.red = reduction_from_opensim(model, self.names)
        self.coord = [cs.get(n) for n in self.names]
        s = self.state
        self.uindex = []
        for c in self.coord:
            u0 = np.zeros(s.getNU())
            s.setU(osim.Vector(u0.size, 0.0))
            c.setSpeedValue(s, 1.0)
            self.uindex.append(int(np.flatnonzero(_vec(s.getU()))[0]))
        s.setU(osim.Vector(s.getNU(), 0.0))
        self.lo = np.array([c.getRangeMin() for c in self.coord])
        self.hi = np.array([c.getRangeMax() for c in self.coord])
        self.free = [self.names.index(n) for n in self.red.coordinate_names]

    def random_independent(self, rng):
        return rng.uniform(self.lo[self.free], self.hi[self.free]), rng.uniform(-2.0, 2.0, len(self.free))

    def set_state(self, q, qd):
        s = self.state
        for c, v in zip(self.coord, q):
            if not c.get_locked():
                c.setValue(s, float(v), False)
        for c, w in zip(self.coord, qd):
            if not c.get_locked():
                c.setSpeedValue(s, float(w))
        self.model.realizeAcceleration(s)

    def errors(self):
        return float(np.max(np.abs(_vec(self.state.getQErr())), initial=0.0)), \
            float(np.max(np.abs(_vec(self.state.getUErr())), initial=0.0))

    def udot(self):
        return _vec(self.state.getUDot())[self.uindex]

    def q(self):
        return np.array([c.getValue(self.state) for c in self.coord])


def _model_file(path):
    if osim is None:
        pytest.skip("opensim is not installed")
    if not (MODELS / path).is_file():
        pytest.skip(f"{MODELS / path} is not on this machine")
    return MODELS / path


#: Rajagopal's walker knees drive three rotations by one coordinate, outside Simbody's exact
#: velocity-product term (docs/joints.md): their speeds are zero in the OpenSim comparisons
#: (with them, OpenSim's constrained accelerations differ from ours by 8.6e-5 relative).
WALKER_KNEES = ("knee_angle_r", "knee_angle_l")


def check_constrained(sim, rng, n_states, frozen=(), dynamics=True):
    """At random independent states: OpenSim's position and velocity constraint errors at our
    full (q, qd) below QERR_TOL, its constrained forward dynamics (forces off) equal to ours
    (J qdd_i + Jdot qd_i, every coordinate) to RTOL unless not ``dynamics``. Returns the
    worst errors."""
    worst = np.zeros(3)
    for _ in range(n_states):
        qi, qdi = sim.random_independent(rng)
        qdi[[sim.red.coordinate_names.index(n) for n in frozen]] = 0.0
        q, qd = rd.full_state_py(sim.red, qi, qdi)
        sim.set_state(q, qd)
        e_q, e_u = sim.errors()
        assert np.array_equal(sim.q(), q)                     # locked coordinates are where we hold them
        e_a = 0.0
        if dynamics:
            qddi = rd.forward_dynamics_py(sim.tree, sim.red, qi, qdi, np.zeros(qi.size))
            J, jd = rd.jacobian(sim.red, qi, qdi)
            e_a = rel_err(J @ qddi + jd, sim.udot())
        worst = np.maximum(worst, [e_q, e_u, e_a])
    assert worst[0] < QERR_TOL and worst[1] < QERR_TOL and worst[2] < RTOL, worst
    return worst


@needs_opensim
@pytest.mark.parametrize("path", COUPLED_FILES)
def test_library_files_against_opensim(path):
    """Every coupler (SimmSpline and LinearFunction; tibia and patella translations, patella
    angles, the walker knee's beta, wrist.osim's auxiliary rotations) and every locked
    coordinate of the file; wrist.osim's bodies are all massless, so its forward dynamics is
    singular in OpenSim too and only its constraint errors are compared."""
    sim = Constrained(_model_file(path))
    assert len(sim.red.coordinate_names) < len(sim.names)
    frozen = WALKER_KNEES if path.startswith("Rajagopal") else ()
    massless = not np.any(np.asarray(sim.kw["mass"]) > 0)      # wrist.osim: every body massless
    assert massless == path.startswith("Wrist")
    worst = check_constrained(sim, np.random.default_rng(7), 5, frozen, dynamics=not massless)
    print(path, worst)


@needs_opensim
def test_dependent_values_are_opensims_own_function():
    """Each coupler's dependent value against the constraint's function evaluated by OpenSim."""
    sim = Constrained(_model_file("Leg39/leg39.osim"))
    rng = np.random.default_rng(4)
    cs = sim.model.getConstraintSet()
    for _ in range(10):
        qi, _ = sim.random_independent(rng)
        full = sim.red.full_coordinates(qi)
        for k in range(cs.getSize()):
            cc = osim.CoordinateCouplerConstraint.safeDownCast(cs.get(k))
            x = osim.Vector(1, full[cc.getIndependentCoordinateNames().get(0)])
            assert abs(cc.getFunction().calcValue(x) - full[cc.getDependentCoordinateName()]) <= 1e-12


@needs_opensim
def test_scale_factor_and_a_locked_coordinate_against_opensim():
    """Leg6Dof9Musc with its patella coupler's scale_factor set to 0.7 (OpenSim:
    q_dep = scale * f(q_ind)) and hip_flexion_r locked at 0.3 rad."""
    def prepare(model):
        cc = model.getConstraintSet().get(0)
        osim.PropertyHelper.setValueDouble(0.7, cc.getPropertyByName("scale_factor"))
        c = model.getCoordinateSet().get("hip_flexion_r")
        c.set_locked(True)
        c.set_default_value(0.3)
    sim = Constrained(_model_file("Leg6Dof9Musc/leg6dof9musc.osim"), prepare)
    assert "hip_flexion_r" not in sim.red.coordinate_names
    assert sim.red.full_coordinates(np.zeros(sim.red.reduction.ni))["hip_flexion_r"] == 0.3
    assert sim.red.reduction.value[sim.names.index("knee_angle_pat_r")] == 0.7
    check_constrained(sim, np.random.default_rng(5), 5)


@needs_opensim
def test_opensim_comparison_can_fail():
    """A scale factor off by 1e-6 shows in OpenSim's position, velocity and acceleration
    constraint checks; a locked value off by 1e-6 rad in the state OpenSim holds."""
    sim = Constrained(_model_file("Leg39/leg39.osim"))
    good = sim.red
    r = good.reduction
    k = sim.names.index("tib_ty_r")
    bad = r._replace(value=np.where(np.arange(r.value.size) == k, r.value * (1 + 1e-6), r.value))
    sim.red = rd.ReducedCoordinates(sim.names, good.coordinate_names, bad)
    rng = np.random.default_rng(5)
    qi, qdi = sim.random_independent(rng)
    q, qd = rd.full_state_py(sim.red, qi, qdi)
    sim.set_state(q, qd)
    e_q, e_u = sim.errors()
    assert e_q > 1e-8 and e_u > 1e-9, (e_q, e_u)
    with pytest.raises(AssertionError):
        check_constrained(sim, rng, 2)
    k = sim.names.index("pelvis_tilt")                         # locked in the file
    bad = r._replace(value=np.where(np.arange(r.value.size) == k, r.value + 1e-6, r.value))
    sim.red = rd.ReducedCoordinates(sim.names, good.coordinate_names, bad)
    with pytest.raises(AssertionError):
        check_constrained(sim, rng, 1)


@needs_opensim
@pytest.mark.parametrize("path", ["Leg39/leg39.osim", "Rajagopal/Rajagopal2016.osim"])
def test_reduced_mass_matrix_and_inverse_dynamics_through_the_jacobian(path):
    """J^T M_opensim J (calcM) and J^T tau_opensim (InverseDynamicsSolver with the
    constraints and locks off: the full-coordinate forces) against ours."""
    sim = Constrained(_model_file(path), lambda m: [m.getConstraintSet().get(k).set_isEnforced(False)
                                                    for k in range(m.getConstraintSet().getSize())])
    from nmsim.skeleton.opensim_tree import reduction_from_opensim
    model, s = sim.model, sim.state
    # the reduction read from a fresh copy of the file, constraints and locks enforced
    fresh = osim.Model(str(_model_file(path)))
    red = reduction_from_opensim(fresh, sim.names)
    locked_names = [n for n, ro in zip(sim.names, red.reduction.role) if ro == rd.RED_LOCKED]
    for n in locked_names:
        model.getCoordinateSet().get(n).setLocked(s, False)
    rng = np.random.default_rng(8)
    free = [sim.names.index(n) for n in red.coordinate_names]
    worst = [0.0, 0.0]
    for _ in range(4):
        qi = rng.uniform(sim.lo[free], sim.hi[free])
        qdi, qddi = rng.uniform(-2, 2, qi.size), rng.uniform(-10, 10, qi.size)
        qdi[[red.coordinate_names.index(n) for n in WALKER_KNEES if n in red.coordinate_names]] = 0.0
        q, qd = rd.full_state_py(red, qi, qdi)
        J, jd = rd.jacobian(red, qi, qdi)
        for c, v, w in zip(sim.coord, q, qd):
            c.setValue(s, float(v), False)
            c.setSpeedValue(s, float(w))
        model.realizeVelocity(s)
        Mo = osim.Matrix()
        model.getMatterSubsystem().calcM(s, Mo)
        Mo = np.array([[Mo.get(i, j) for j in range(Mo.ncol())] for i in range(Mo.nrow())])[np.ix_(sim.uindex, sim.uindex)]
        udot = osim.Vector(s.getNU(), 0.0)
        for k, a in zip(sim.uindex, J @ qddi + jd):
            udot.set(k, float(a))
        tau_o = _vec(osim.InverseDynamicsSolver(model).solve(s, udot))[sim.uindex]
        e_M = rel_err(rd.mass_matrix(sim.tree, red, qi), J.T @ Mo @ J)
        e_t = rel_err(rd.inverse_dynamics(sim.tree, red, qi, qdi, qddi), J.T @ tau_o)
        worst = [max(worst[0], e_M), max(worst[1], e_t)]
    assert worst[0] < RTOL and worst[1] < RTOL, worst
    print(path, worst)


@needs_opensim
def test_coupler_of_two_independent_coordinates_is_refused():
    from nmsim.skeleton.opensim_tree import reduction_from_opensim
    osim.Logger.setLevelString("error")
    model = osim.Model(str(_model_file("Leg6Dof9Musc/leg6dof9musc.osim")))
    cc = osim.CoordinateCouplerConstraint.safeDownCast(model.getConstraintSet().get(0))
    names = osim.ArrayStr()
    names.append("knee_angle_r")
    names.append("hip_flexion_r")
    cc.setIndependentCoordinateNames(names)
    with pytest.raises(ValueError, match="2 independent coordinates, only one is supported"):
        reduction_from_opensim(model)
