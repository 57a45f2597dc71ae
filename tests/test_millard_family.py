"""The millard2012 family in the compiled kernel's contract, against OpenSim 4.6 run live.

(a) every law of :mod:`nmsim.muscle.families.dispatch`, called with the
millard2012 code, against OpenSim's Millard2012EquilibriumMuscle at random
states of gait10dof18musc and Tug_of_War_Millard (damped as in the file, and
undamped): fiber velocity and its slope in the fiber length, tendon length and
force, the inverse laws (activation for a velocity, tendon length for a force,
fiber length for a tendon length, the wanted velocity from OpenSim's tendon
stiffness and velocity), the static equilibrium against
computeInitialFiberEquilibrium, the rigid-tendon state against OpenSim's
ignore_tendon_compliance muscle, the activation laws against calcDerivative;
1e-8 relative with the floors stated per quantity. (b) The model-file
parameters the importer reads give the row that row_from_xml packs from the
same file, bit for bit. (c) arm26 with its six Thelen2003Muscle replaced by
Millard2012EquilibriumMuscle (same fo, lo, ls, pennation, vmax), imported by
nmsim: an open-loop forward run against OpenSim's Manager, and a closed-loop
tracking run. Skips without opensim or the shared models."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.muscle.families import FAMILIES
from nmsim.muscle.families import dispatch as fam
from nmsim.muscle.families import millard2012 as mm
# the standalone laws' test makes the model variants (damped, undamped, rigid) the same way
from test_millard2012 import muscles, random_state, variant

SHARED = Path("/work/shared/opensim")
MODELS = SHARED / "models"
FILES = (MODELS / "Gait10dof18musc" / "gait10dof18musc.osim", MODELS / "Tug_of_War" / "Tug_of_War_Millard.osim")
ARM26 = SHARED / "arm26" / "arm26.osim"
needs_files = pytest.mark.skipif(not all(f.is_file() for f in FILES + (ARM26,)),
                                 reason=f"{SHARED} is not on this machine")
M = fam.MILLARD2012
RTOL = 1e-8
#: largest relative error seen per quantity (printed by the last test, run with -s)
MAX_ERR: dict = {}


def check(name, mine, ref, atol, rtol=RTOL):
    err = abs(mine - ref) / max(abs(ref), atol / rtol)
    MAX_ERR[name] = max(MAX_ERR.get(name, 0.0), err)   # the relative error itself
    assert err <= rtol, f"{name}: nmsim {mine!r} OpenSim {ref!r}"


@pytest.fixture(scope="module")
def osim():
    osim = pytest.importorskip("opensim")
    osim.Logger.setLevelString("error")
    return osim


@pytest.fixture(scope="module", params=[(f, k) for f in FILES for k in ("damped", "undamped")],
                ids=lambda fk: f"{fk[0].stem}-{fk[1]}")
def elastic(request, osim, tmp_path_factory):
    if not all(f.is_file() for f in FILES):
        pytest.skip(f"{MODELS} is not on this machine")
    path, kind = request.param
    return (kind,) + variant(osim, path, tmp_path_factory.mktemp("osim"), kind)


def _fiber_velocity_fd(model, s, mu, lm, d):
    """OpenSim's fiber velocity (m/s) at lm - d and lm + d: its slope by central difference."""
    out = []
    for x in (lm - d, lm + d):
        mu.setFiberLength(s, x)
        model.realizeVelocity(s)
        out.append(mu.getFiberVelocity(s))
    mu.setFiberLength(s, lm)
    return (out[1] - out[0]) / (2.0 * d)


@needs_files
def test_dispatch_laws_against_opensim(osim, elastic):
    """At random coordinates, speeds, activations and fiber lengths (near the
    tendon's working range) every forward and inverse law of the contract, with
    the family code, against OpenSim's getters."""
    kind, model, s, rows = elastic
    rng = np.random.default_rng(2012)
    n = n_slope = n_inv = n_wanted = n_bounded = 0
    for _ in range(max(8, 150 // len(rows))):      # >= 144 states per model
        random_state(osim, model, s, rng)
        for mu in muscles(osim, model):
            p = rows[mu.getName()]
            fo, lo, ls, vmax = p[mm.FO], p[mm.LO], p[mm.LS], p[mm.VMAX]
            lmt = mu.getLength(s)
            at = lmt - ls * (1.0 + rng.uniform(-0.005, 0.05))
            lm = max(math.sqrt(max(at, 0.0) ** 2 + p[mm.HEIGHT] ** 2), 1e-4)
            a = float(rng.uniform(0.02, 1.0))
            mu.setActivation(s, a)
            mu.setFiberLength(s, lm)
            model.realizeDynamics(s)
            L = lm / lo
            v, dv = fam.fiber_velocity(M, L, a, lmt, mu.getLengtheningSpeed(s), p)
            check("fiber velocity (1/s)", v * lo, mu.getFiberVelocity(s), 1e-12)
            lt = fam.tendon_length(M, lmt, L, p)
            check("tendon length", lt, mu.getTendonLength(s), 1e-14)
            ft = fam.output_force(M, L, a, lmt, mu.getLengtheningSpeed(s), p)
            check("tendon force", ft, mu.getTendonForce(s), 1e-10 * fo)
            Lc = mu.getNormalizedFiberLength(s)
            clamped = v == 0.0 and Lc * lo <= p[mm.LMIN]
            n += 1
            if not clamped:
                # the slope of the implicit (damped) or explicit (undamped) velocity law, by OpenSim's
                # own velocities 1e-7 lo apart (central difference: error ~1e-14 lo^2 v''')
                fd = _fiber_velocity_fd(model, s, mu, lm, 1e-7 * lo)
                check("d(fiber velocity)/dL", dv * lo, fd * lo, 1e-3 * vmax * lo, rtol=2e-5)
                n_slope += 1
                check("fiber length for the tendon length", fam.fiber_length_for_tendon(M, lmt, lt, p), Lc, 1e-14)
            ftn = mu.getTendonForce(s) / fo
            if ftn > 1e-6:
                check("tendon length for the force", fam.tendon_length_for_force(M, ftn, p), lt, 1e-14)
            # the activation that gives OpenSim's velocity at OpenSim's tendon force: OpenSim's a back
            fal, fv = mu.getActiveForceLengthMultiplier(s), mu.getForceVelocityMultiplier(s)
            if not clamped and fal * fv > 0.05:
                ainv = fam.activation_for_velocity(M, L, mu.getFiberVelocity(s) / lo, ftn, p)
                check("activation for the velocity", ainv, mu.getActivation(s), 1e-12, rtol=1e-8 / (fal * fv))
                n_inv += 1
            # the tendon force rate OpenSim's state has, k_t (lmt_dot - lt_dot): the wanted
            # velocity for it is OpenSim's fiber velocity (a taut tendon: k_t above the floor)
            kt = mu.getTendonStiffness(s)
            if not clamped and kt * ls / fo > mm.tendon_slack_stiffness(p):
                rate = kt * mu.getTendonVelocity(s)
                w = fam.wanted_velocity(M, L, lmt, mu.getLengtheningSpeed(s), rate, p)
                check("wanted velocity", w * lo, mu.getFiberVelocity(s), 1e-12 * vmax * lo)
                n_wanted += 1
            # the envelope at OpenSim's fiber state, at OpenSim's activation: OpenSim's fiber force
            fmin, fmax, fpas, fact = fam.envelope(M, Lc, mu.getFiberVelocity(s) / lo, p)
            if not clamped:
                check("envelope at a", (fpas + mu.getActivation(s) * fact) * fo, mu.getFiberForceAlongTendon(s),
                      1e-10 * fo)
                check("envelope at a_min", fmin, fpas + p[mm.A_MIN] * fact, 1e-14)
            # the control tick's fused law (one evaluation of the curves): OpenSim's velocity and fiber
            # force, and the separate laws' velocity and envelope to roundoff, instantaneous and reaching
            ldot = mu.getLengtheningSpeed(s)
            vf, *fused = fam.velocity_envelope(M, L, a, lmt, ldot, p)
            assert vf == v
            a_lo, a_hi = sorted(rng.uniform(0.0, 1.0, 2))
            vr, *reaching = fam.velocity_envelope_reaching(M, L, a, lmt, ldot, a_lo, a_hi, p)
            assert vr == v
            for got, want in ((fused, fam.envelope(M, L, v, p)), (reaching, fam.envelope_reaching(M, L, v, a_lo, a_hi, p))):
                assert np.allclose(got, want, rtol=1e-13, atol=1e-15), (got, want)
            if not clamped:
                check("velocity_envelope at a", (fused[2] + mu.getActivation(s) * fused[3]) * fo,
                      mu.getFiberForceAlongTendon(s), 1e-10 * fo)
            check("minimum fiber length", fam.valid_ranges(M, p)[0] * lo, mu.getMinimumFiberLength(), 1e-15)
            assert fam.a_min(M, p) == mu.getMinimumActivation()
            # velocity_bounds' guarantee: the states whose fiber force lies in its range move inside
            v_lo, v_hi = fam.velocity_bounds(M, a, p)
            F = ftn / math.cos(mu.getPennationAngle(s)) - mu.getPassiveForceMultiplier(s)
            x = F / (a * fal) if kind == "undamped" else F
            if -mm.X_BELOW <= x <= mm.X_ABOVE:
                assert v_lo < v < v_hi
                n_bounded += 1
    assert n_slope >= n // 2 and n_inv >= 10 and n_wanted >= n // 3 and n_bounded >= n // 2, \
        (n, n_slope, n_inv, n_wanted, n_bounded)


@needs_files
def test_equilibrium_against_opensim(osim, elastic):
    """equilibrium_fiber_length against OpenSim's computeInitialFiberEquilibrium
    (a static solution: v = 0, OpenSim's tolerance 1e-8 fo on the force balance):
    the fiber lengths to 1e-8 relative, or to twice OpenSim's own residual over
    the residual's slope where that is larger, and the fiber is then at rest."""
    kind, model, s, rows = elastic
    rng = np.random.default_rng(7)
    n = n_failed = 0
    for _ in range(max(5, 90 // len(rows))):      # >= 90 states per model
        random_state(osim, model, s, rng)      # the static solution ignores the speeds
        for mu in muscles(osim, model):
            p = rows[mu.getName()]
            a = float(rng.uniform(0.02, 1.0))
            mu.setActivation(s, a)
            model.realizeVelocity(s)
            try:
                mu.computeInitialFiberEquilibrium(s)
            except RuntimeError:     # OpenSim's Newton failed (it says so): no reference here
                n_failed += 1
                continue
            model.realizeVelocity(s)
            lmt = mu.getLength(s)
            L, ok = fam.equilibrium_fiber_length(M, a, lmt, p)
            if not ok:        # a slack musculotendon: OpenSim's fiber at its clamp or the slack end
                continue
            # OpenSim stops its Newton at a force error of 1e-8 fo: its fiber length is off the root by
            # up to that residual over the residual's slope; nmsim's bisection goes to the last bit
            Los = mu.getFiberLength(s) / p[mm.LO]
            ac = mm.clamp_activation(a, p)
            r_os = mm._equilibrium_residual(ac, lmt, Los, p)
            assert abs(r_os) <= 1.01e-8             # OpenSim's own tolerance, seen by nmsim's residual
            slope = (mm._equilibrium_residual(ac, lmt, L + 1e-7, p) - mm._equilibrium_residual(ac, lmt, L - 1e-7, p)) / 2e-7
            check("equilibrium fiber length", L, Los, 1e-14, rtol=max(RTOL, 2.0 * abs(r_os / slope) / Los))
            assert abs(fam.fiber_velocity(M, L, a, lmt, 0.0, p)[0]) <= 1e-9 * p[mm.VMAX]
            n += 1
    assert n >= 40, (n, n_failed)
    print(f"\n{kind}: {n} equilibria compared, {n_failed} states where OpenSim's Newton failed")


@needs_files
def test_rigid_tendon_state_against_opensim(osim, tmp_path):
    """rigid_tendon_state (static optimization's fiber) against OpenSim's
    ignore_tendon_compliance muscle at the same path length and speed: fiber
    length, velocity, passive (elastic + damping) and active fiber force along
    the tendon."""
    model, s, rows = variant(osim, FILES[0], tmp_path, "rigid")
    rng = np.random.default_rng(11)
    n = 0
    for _ in range(8):
        random_state(osim, model, s, rng)
        for mu in muscles(osim, model):
            p = rows[mu.getName()].copy()
            p[mm.RIGID] = 0.0           # the family's row: the kernel's muscles have an elastic tendon
            a = float(rng.uniform(0.05, 1.0))
            mu.setActivation(s, a)
            model.realizeDynamics(s)
            L, v, fpas, fact = fam.rigid_tendon_state(M, mu.getLength(s), mu.getLengtheningSpeed(s), p)
            fo, lo = p[mm.FO], p[mm.LO]
            check("rigid: fiber length", L, mu.getNormalizedFiberLength(s), 1e-14)
            check("rigid: fiber velocity", v * lo, mu.getFiberVelocity(s), 1e-12)
            f_os = mu.getFiberForceAlongTendon(s)
            if f_os > 0.0:                   # OpenSim floors the rigid tendon's fiber force at 0
                check("rigid: passive force", fpas * fo, mu.getPassiveFiberForceAlongTendon(s), 1e-10 * fo)
                check("rigid: active force at a", a * fact * fo, mu.getActiveFiberForceAlongTendon(s), 1e-10 * fo)
                n += 1
    assert n >= 20


@needs_files
def test_rigid_tendon_kernel_laws_against_opensim(osim, tmp_path):
    """The kernel's contract on a rigid-tendon row (ignore_tendon_compliance: the fiber has
    no state, its length is the path's): at random coordinates, speeds and activations,
    output_force (from a, lmt and lmt_dot; the fiber-length argument is ignored),
    fiber_velocity, tendon_length and the rigid fiber length against OpenSim's
    ignore_tendon_compliance muscle; wanted_activation inverts output_force: the activation
    it asks for gives the force rate over dt."""
    model, s, rows = variant(osim, FILES[0], tmp_path, "rigid")
    rng = np.random.default_rng(34)
    n = n_pos = n_inv = 0
    for _ in range(8):
        random_state(osim, model, s, rng)
        for mu in muscles(osim, model):
            p = rows[mu.getName()]
            assert fam.tendon_is_rigid(M, p)
            fo, lo, ls = p[mm.FO], p[mm.LO], p[mm.LS]
            a = float(rng.uniform(0.05, 1.0))
            mu.setActivation(s, a)
            model.realizeDynamics(s)
            lmt, lmt_dot = mu.getLength(s), mu.getLengtheningSpeed(s)
            L = fam.rigid_fiber_length(M, lmt, p)
            check("rigid kernel: fiber length", L, mu.getNormalizedFiberLength(s), 1e-14)
            for L_arg in (L, 0.5 * L, 2.0 * L):      # the state's L is not read
                check("rigid kernel: tendon force", fam.output_force(M, L_arg, a, lmt, lmt_dot, p),
                      mu.getTendonForce(s), 1e-10 * fo)
            v, dv = fam.fiber_velocity(M, L, a, lmt, lmt_dot, p)
            check("rigid kernel: fiber velocity", v * lo, mu.getFiberVelocity(s), 1e-12)
            assert dv == 0.0
            if mu.getTendonLength(s) >= ls:
                assert fam.tendon_length(M, lmt, L, p) == ls
            n += 1
            ft = mu.getTendonForce(s)
            n_pos += ft > 0.0
            fal, fv = mu.getActiveForceLengthMultiplier(s), mu.getForceVelocityMultiplier(s)
            if ft > 0.0 and fal * fv > 0.05:
                # the force after dt at the activation asked for is ft + rate dt, the state held
                rate, dt = float(rng.uniform(-0.5, 0.5)) * fo * 10.0, 1e-3
                aw = fam.wanted_activation(M, L, lmt, lmt_dot, ft, rate, dt, p)
                if p[mm.A_MIN] < aw < 1.0:
                    check("rigid kernel: wanted activation", fam.output_force(M, L, aw, lmt, lmt_dot, p),
                          ft + rate * dt, 1e-10 * fo)
                    n_inv += 1
    assert n >= 100 and n_pos >= 20 and n_inv >= 10, (n, n_pos, n_inv)


@needs_files
def test_compliant_rows_ignore_the_rigid_arguments(osim, elastic):
    """An elastic-tendon row's force depends on (L, lmt) alone: the activation and lmt_dot
    that the contract passes for rigid tendons change nothing, and its wanted_activation
    is the inner loop's two laws composed."""
    _, _, _, rows = elastic
    p = next(iter(rows.values()))
    assert not fam.tendon_is_rigid(M, p)
    lmt = p[mm.LS] * 1.02 + p[mm.LO]
    f = fam.output_force(M, 1.0, 0.3, lmt, 0.0, p)
    assert fam.output_force(M, 1.0, 0.9, lmt, 0.7, p) == f
    assert fam.fiber_velocity(M, 1.0, 0.3, lmt, 0.0, p) == fam.fiber_velocity(M, 1.0, 0.3, lmt, -0.4, p)
    v = fam.wanted_velocity(M, 1.0, lmt, 0.1, 50.0, p)
    assert fam.wanted_activation(M, 1.0, lmt, 0.1, f, 50.0, 1e-3, p) == \
        fam.activation_for_velocity(M, 1.0, v, f / p[mm.FO], p)


@needs_files
def test_activation_laws_against_opensim(osim, elastic):
    """activation_rate is calcDerivative for excitations within the control bounds;
    activation_step integrates it (against a fine RK4 of calcDerivative itself);
    excitation_for_activation inverts the step."""
    kind, model, s, rows = elastic
    mu = next(muscles(osim, model))
    act, p = mu.getActivationModel(), rows[mu.getName()]
    for u in (0.01, 0.2, 0.5, 1.0):
        for a in (0.01, 0.3, 0.99, 1.0):
            check("activation rate", fam.activation_rate(M, u, a, p), act.calcDerivative(a, u), 1e-12)
    h = 2e-3
    for u, a0 in ((0.9, 0.05), (0.05, 0.9)):
        a, n_sub = a0, 400
        for _ in range(n_sub):
            dt = h / n_sub
            k1 = act.calcDerivative(a, u)
            k2 = act.calcDerivative(a + 0.5 * dt * k1, u)
            k3 = act.calcDerivative(a + 0.5 * dt * k2, u)
            k4 = act.calcDerivative(a + dt * k3, u)
            a += dt * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
        step = fam.activation_step(M, u, a0, h, p)
        check("activation step", step, a, 1e-12)
        check("excitation for activation", fam.excitation_for_activation(M, step, a0, h, p), u, 1e-12)


@needs_files
def test_params_give_the_row_of_the_file(osim, tmp_path):
    """The importer's parameters (OpenSim's properties, read through its API)
    give, through row_from_params, the row that row_from_xml packs from the same
    file: bit for bit, on the library's Millard muscles, damped and undamped."""
    from nmsim.io.osim_import import MILLARD_CLASS, _muscle_params

    n = 0
    for path in FILES:
        for kind in ("damped", "undamped"):
            model, _, rows = variant(osim, path, tmp_path, kind)
            for mu in muscles(osim, model):
                params = _muscle_params(osim, mu, MILLARD_CLASS)
                assert set(params) <= set(mm.Millard2012.parameters)
                row = FAMILIES["millard2012"].packed_row(params, mu.getName())
                np.testing.assert_array_equal(row, rows[mu.getName()])
                n += 1
    assert n == 2 * (18 + 2)


def test_row_from_params_errors_are_one_line():
    base = dict(max_isometric_force=100.0, optimal_fiber_length=0.1, tendon_slack_length=0.2)
    cases = [
        (dict(fiber_damping=0.0, minimum_activation=0.005), "minimum_activation = 0.005 must be >= 0.01"),
        ({"TendonForceLengthCurve_curviness": 0.5}, "must be all set or all empty"),
        ({"ActiveForceLengthCurve_transition_norm_fiber_length": 1.2}, "ActiveForceLengthCurve: need"),
        ({"Flen": 1.4}, "unknown millard2012 parameter 'Flen'"),
    ]
    from nmsim.errors import ModelFileError
    for extra, words in cases:
        with pytest.raises(ModelFileError) as exc:
            mm.row_from_params({**base, **extra}, "m1")
        msg = str(exc.value)
        assert msg.startswith("muscle 'm1': ") and words in msg and "\n" not in msg, msg


def test_packed_table_width_is_the_models():
    """A rengifo2010 or thelen2003 model keeps its own row width; a Millard muscle
    widens only its own model's table."""
    from nmsim.simulation.data import pack_model

    assert pack_model(nmsim.load_model("rengifo2010")).mus.shape == (6, 6)
    assert pack_model(nmsim.load_model("arm26")).mus.shape == (6, 16)


# ---------------------------------------------------------------- arm26 with Millard muscles
#: arm26's own import box (src/nmsim/models/builtin/arm26.toml's header)
BOX = {"r_shoulder_elev": (-0.95, 0.5), "r_elbow_flex": (-0.02, 2.45)}
#: the Thelen2003Muscle properties carried over to the Millard2012EquilibriumMuscle
KEEP = ("appliesForce", "min_control", "max_control", "GeometryPath", "max_isometric_force",
        "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal", "max_contraction_velocity")
EXCITATION, Q0, DURATION = 0.3, (0.0, 1.0), 0.2
#: forward run vs OpenSim, first 0.1 s (as tests/test_forward.py for thelen2003): max |q|
#: error (rad) and max tendon force error (/ fo); over the whole DURATION, the angles only:
#: OpenSim's TRIlong path jumps by 8.5 mm for an instant near t = 0.145 s (a wrapping glitch,
#: between q = (-0.282, 1.346) and (-0.314, 1.377) rad), which nmsim's fitted path does not
#: have. Measured (docs/millard2012.md): 1.9e-3 rad, 0.53 % of fo; 1.2e-2 rad over 0.2 s.
Q_TOL, F_TOL, Q_TOL_WHOLE = 4e-3, 0.01, 0.025
#: the fiber lengths at t = 0 (both equilibrated at rest) agree to this (m): the path fit's
#: lmt error is <= 0.07 mm
LM0_TOL = 1e-4


def millard_arm26(out: Path) -> Path:
    """arm26.osim with each Thelen2003Muscle replaced, in place, by a
    Millard2012EquilibriumMuscle with its path and its fo, lo, ls, pennation and
    vmax (everything else at OpenSim's defaults: damped, fiber_damping 0.1)."""
    tree = ET.parse(ARM26)
    for parent in tree.getroot().iter():
        for k, el in enumerate(list(parent)):
            if el.tag != "Thelen2003Muscle":
                continue
            new = ET.Element("Millard2012EquilibriumMuscle", name=el.get("name"))
            for key in KEEP:
                if el.find(key) is not None:
                    new.append(el.find(key))
            parent.remove(el)
            parent.insert(k, new)
    tree.write(out)
    return out


@pytest.fixture(scope="module")
def arm26_millard(osim, tmp_path_factory):
    if not ARM26.is_file():
        pytest.skip(f"{ARM26} is not on this machine")
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    path = millard_arm26(tmp_path_factory.mktemp("arm26") / "arm26_millard.osim")
    model = model_from_dict(import_osim(path, box=BOX), origin="arm26_millard")
    assert model.families == ("millard2012",) * 6
    return path, model


def opensim_forward(osim, path, times):
    """OpenSim's Manager (RungeKuttaMerson, accuracy 1e-8) from Q0 at rest, the
    excitation held, the fibers equilibrated (as shared/opensim/reference-4.6/generate.py's
    forward item): q (rad) and tendon forces (N) at ``times``."""
    m = osim.Model(str(path))
    pc = osim.PrescribedController()
    mus = [m.getMuscles().get(i) for i in range(m.getMuscles().getSize())]
    for mu in mus:
        pc.addActuator(mu)
        pc.prescribeControlForActuator(mu.getName(), osim.Constant(EXCITATION))
    m.addController(pc)
    s = m.initSystem()
    cs = m.getCoordinateSet()
    for k, q in enumerate(Q0):
        cs.get(k).setValue(s, q, False)
    for mu in mus:
        mu.setActivation(s, EXCITATION)
    s.setTime(0.0)
    m.equilibrateMuscles(s)
    mgr = osim.Manager(m)
    mgr.setIntegratorAccuracy(1e-8)
    s.setTime(0.0)
    mgr.initialize(s)
    Q, F, LM = [], [], []
    for t in times:
        st = mgr.integrate(t) if t > 0.0 else s
        m.realizeDynamics(st)
        Q.append([cs.get(k).getValue(st) for k in range(len(Q0))])
        F.append([mu.getTendonForce(st) for mu in mus])
        LM.append([mu.getFiberLength(st) for mu in mus])
    return np.array(Q), np.array(F), np.array(LM)


@needs_files
def test_forward_arm26_millard_against_opensim(osim, arm26_millard):
    path, model = arm26_millard
    ds = nmsim.forward(model, excitation=EXCITATION, duration=DURATION, q0=list(Q0), save_rate=200.0)
    assert ds.attrs["run_status"] == "completed"
    Q, F, LM = opensim_forward(osim, path, ds.time.values)
    fo = np.array([m.params["max_isometric_force"] for m in model.muscles])
    lo = np.array([m.params["optimal_fiber_length"] for m in model.muscles])
    first = ds.time.values <= 0.1 + 1e-12
    q_err = np.max(np.abs(ds.q.values - Q)[first])
    f_err = np.max((np.abs(ds.force.values - F) / fo)[first])
    q_whole = np.max(np.abs(ds.q.values - Q))
    lm0_err = np.max(np.abs(ds.fiber_length_norm.values[0] * lo - LM[0]))
    print(f"\nforward arm26 millard2012 at u = {EXCITATION}: first 0.1 s max |q - q_OpenSim| = {q_err:.2e} rad, "
          f"max |F - F_OpenSim| = {100 * f_err:.3f} % of fo; over {DURATION} s max |q - q_OpenSim| = "
          f"{q_whole:.2e} rad; fiber lengths at t = 0 within {lm0_err:.1e} m")
    assert np.ptp(Q[:, 1]) > 0.3          # the arm swings: the comparison means something
    assert q_err <= Q_TOL and f_err <= F_TOL and q_whole <= Q_TOL_WHOLE, (q_err, f_err, q_whole)
    assert lm0_err <= LM0_TOL


@needs_files
def test_track_arm26_millard(arm26_millard):
    """The closed loop on the Millard arm: tracks arm26's IK motion (its first
    0.5 s) with the QP feasible on (nearly) every tick."""
    from nmsim.analysis.track import ARM26_IK

    if not Path(ARM26_IK).is_file():
        pytest.skip(f"{ARM26_IK} not available")
    _, model = arm26_millard
    ds = nmsim.track(model, ARM26_IK, t_end=0.5)
    err = float(np.max(np.abs(ds.q.values - ds.q_des.values)))
    print(f"\ntrack arm26 millard2012, 0.5 s: run_status {ds.attrs['run_status']}, max tracking error "
          f"{err:.2e} rad, QP fallback fraction {float(ds.attrs['qp_fallback_fraction']):.3f}")
    assert ds.attrs["run_status"] == "completed"
    assert float(ds.attrs["qp_fallback_fraction"]) <= 0.05
    assert err <= 0.02


def test_zz_report_max_errors():
    print("\nmax relative error vs OpenSim:", {k: f"{v:.1e}" for k, v in sorted(MAX_ERR.items())})
