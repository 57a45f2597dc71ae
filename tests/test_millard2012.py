"""The millard2012 family's laws against OpenSim 4.6's Millard2012EquilibriumMuscle, run live.

Each model variant (damped as in the file, undamped, rigid tendon) is made by
OpenSim itself (properties set, printed to XML): nmsim packs its rows from that
XML, and OpenSim evaluates the same file at random states (coordinates, speeds,
activation, fiber length). Quantities compared at 1e-8 relative (with a tiny
absolute floor, stated per quantity). Skips without opensim or the shared models."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from nmsim.muscle.families import millard2012 as mm

SHARED = Path("/work/shared/opensim")
MODELS = SHARED / "models"
FILES = (MODELS / "Gait10dof18musc" / "gait10dof18musc.osim", MODELS / "Tug_of_War" / "Tug_of_War_Millard.osim")
needs_files = pytest.mark.skipif(not all(f.is_file() for f in FILES), reason=f"{MODELS} is not on this machine")
RTOL = 1e-8
#: largest relative error seen per quantity (printed by the last test, run with -s)
MAX_ERR: dict = {}


def check(name, mine, ref, atol):
    err = abs(mine - ref) / max(abs(ref), atol / RTOL)
    MAX_ERR[name] = max(MAX_ERR.get(name, 0.0), err)
    assert err <= RTOL, f"{name}: nmsim {mine!r} OpenSim {ref!r}"


def variant(osim, path, tmp, kind):
    """(model, state, {muscle: row}) with every Millard muscle turned into ``kind``."""
    model = osim.Model(str(path))
    for i in range(model.getMuscles().getSize()):
        mu = osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(i))
        if mu is None:
            continue
        if kind == "undamped":
            mu.setFiberDamping(0.0)
        elif kind == "rigid":
            mu.set_ignore_tendon_compliance(True)
    out = tmp / f"{path.stem}_{kind}.osim"
    model.finalizeFromProperties()
    model.printToXML(str(out))
    model = osim.Model(str(out))
    state = model.initSystem()
    rows = {el.get("name"): mm.row_from_xml(el) for el in ET.parse(out).getroot().iter("Millard2012EquilibriumMuscle")}
    return model, state, rows


@pytest.fixture(scope="module")
def osim():
    return pytest.importorskip("opensim")


@pytest.fixture(scope="module", params=[(f, k) for f in FILES for k in ("damped", "undamped", "rigid")],
                ids=lambda fk: f"{fk[0].stem}-{fk[1]}")
def model_variant(request, osim, tmp_path_factory):
    if not all(f.is_file() for f in FILES):
        pytest.skip(f"{MODELS} is not on this machine")
    path, kind = request.param
    return (kind,) + variant(osim, path, tmp_path_factory.mktemp("osim"), kind)


def random_state(osim, model, s, rng):
    cs = model.getCoordinateSet()
    for i in range(cs.getSize()):
        c = cs.get(i)
        if c.get_locked():
            continue
        lo, hi = c.getRangeMin(), c.getRangeMax()
        lo, hi = max(lo, -2.0), min(hi, 2.0)
        c.setValue(s, float(rng.uniform(lo, hi)), False)
        c.setSpeedValue(s, float(rng.uniform(-2.0, 2.0)))
    model.assemble(s)
    model.realizeVelocity(s)


def muscles(osim, model):
    for i in range(model.getMuscles().getSize()):
        mu = osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(i))
        if mu is not None:
            yield mu


def compare_state(osim, model, s, mu, p, a, lm, kind):
    """Set (a, lm) in OpenSim, realize, compare every quantity. Returns nmsim's fiber_state."""
    mu.setActivation(s, a)
    if kind != "rigid":
        mu.setFiberLength(s, lm)
    lmt = mu.getLength(s)
    lmt_dot = mu.getLengtheningSpeed(s)
    L = lm / p[mm.LO]
    out = mm.fiber_state(L, a, lmt, lmt_dot, p)
    v, fv, fm_at, ft, clamped, ok = out
    try:
        model.realizeDynamics(s)
        ref_v = mu.getFiberVelocity(s)
    except RuntimeError as exc:          # OpenSim throws where nmsim flags
        assert not ok, f"OpenSim threw but nmsim converged: {exc}"
        return out
    assert ok
    fo, lo, vmax = p[mm.FO], p[mm.LO], p[mm.VMAX]
    Lc = mm.rigid_fiber_length(lmt, p) if kind == "rigid" else max(L * lo, p[mm.LMIN]) / lo
    check("normalized fiber length", Lc, mu.getNormalizedFiberLength(s), 1e-14)
    check("pennation angle", mm.pennation_angle_m(Lc * lo, p), mu.getPennationAngle(s), 1e-14)
    Lc2, _, _, _, lt = mm.geometry(Lc, lmt, p)
    check("tendon length", lt, mu.getTendonLength(s), 1e-14)
    fal, fpe = mm.fiber_force_length(Lc2, p)
    check("active force-length multiplier", fal, mu.getActiveForceLengthMultiplier(s), 1e-12)
    check("passive force multiplier", fpe, mu.getPassiveForceMultiplier(s), 1e-12)
    check("fiber velocity", v * lo * vmax, ref_v, 1e-12)
    check("force-velocity multiplier", fv, mu.getForceVelocityMultiplier(s), 1e-12)
    check("fiber force along tendon", fm_at * fo, mu.getFiberForceAlongTendon(s), 1e-10 * fo)
    check("tendon force", ft * fo, mu.getTendonForce(s), 1e-10 * fo)
    # the envelope at nmsim's fiber state, interpolated at a, is the fiber force OpenSim reports
    lo_f, hi_f, pas, act = mm.envelope(Lc2, v * vmax, p)      # the kernel's v = dL/dt (1/s)
    f_a = 0.0 if clamped else pas + act * mm.clamp_activation(a, p)
    if kind != "rigid" or (fm_at > 0.0 and pas > 0.0):     # the rigid tendon floors the force at 0
        check("envelope at a", f_a * fo, mu.getFiberForceAlongTendon(s), 1e-10 * fo)
    return out


@needs_files
def test_random_states_against_opensim(osim, model_variant):
    kind, model, s, rows = model_variant
    rng = np.random.default_rng(18)
    n_flag = n_clamped = n = 0
    signs = set()
    for _ in range(12):
        random_state(osim, model, s, rng)
        for mu in muscles(osim, model):
            p = rows[mu.getName()]
            lmt = mu.getLength(s)
            if kind == "undamped" or rng.uniform() < 0.6:
                # near the tendon's working range: strain in [-1 %, 6 %]
                at = lmt - p[mm.LS] * (1.0 + rng.uniform(-0.01, 0.06))
                lm = math.sqrt(max(at, 0.0) ** 2 + p[mm.HEIGHT] ** 2)
            else:
                lm = p[mm.LO] * rng.uniform(0.2, 1.9)
            a = rng.uniform(0.0, 1.0)
            out = compare_state(osim, model, s, mu, p, a, max(lm, 1e-4), kind)
            n += 1
            if out[5] and not out[4]:
                signs.add(out[0] > 0.0)
            n_flag += not out[5]
            n_clamped += out[4]
    assert n_flag <= n // 10
    assert signs == {True, False} and n_clamped > 0      # lengthening, shortening and clamped fibers
    print(f"\n{kind}: {n} states, {n_flag} not converged (OpenSim threw too), {n_clamped} clamped")


@needs_files
def test_clamp_region_against_opensim(osim, model_variant):
    """Fibers set below the minimum length: OpenSim clamps them to it; the state is
    clamped (v = 0, fv = 1, no fiber force) when the fiber would shorten."""
    kind, model, s, rows = model_variant
    if kind == "rigid":
        pytest.skip("a rigid tendon has no fiber-length state")
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(6):
        random_state(osim, model, s, rng)
        for mu in muscles(osim, model):
            p = rows[mu.getName()]
            for frac in (0.3, 1.0):
                out = compare_state(osim, model, s, mu, p, rng.uniform(0.05, 1.0), frac * p[mm.LMIN], kind)
                assert mu.getNormalizedFiberLength(s) == pytest.approx(mm.min_fiber_length(p), rel=1e-14)
                if out[5]:
                    seen.add(bool(out[4]))
                    if out[4]:
                        assert mu.getFiberVelocity(s) == 0.0 and out[0] == 0.0 and out[2] == 0.0
    assert True in seen


@needs_files
def test_activation_rate_against_opensim(osim, model_variant):
    kind, model, s, rows = model_variant
    for mu in list(muscles(osim, model))[:4]:
        act = mu.getActivationModel()
        p = rows[mu.getName()]
        for u in (0.0, 0.01, 0.2, 0.5, 1.0):
            for a in (-0.1, 0.0, 0.01, 0.3, 0.5, 0.99, 1.0, 1.2):
                check("activation rate", mm.activation_rate(u, a, p), act.calcDerivative(a, u), 1e-12)
    q = rows[mu.getName()].copy()
    q[mm.NO_ACT_DYN] = 1.0
    assert mm.activation_rate(1.0, 0.2, q) == 0.0


@needs_files
def test_rows_match_opensim_getters(osim, model_variant):
    kind, model, s, rows = model_variant
    for mu in muscles(osim, model):
        p = rows[mu.getName()]
        assert p[mm.LMIN] == pytest.approx(mu.getMinimumFiberLength(), rel=1e-15)
        assert p[mm.BETA] == mu.getFiberDamping()
        assert p[mm.A_MIN] == mu.getMinimumActivation()
        assert bool(p[mm.RIGID]) == mu.get_ignore_tendon_compliance()


def test_damped_newton_flags_instead_of_raising():
    """cos(phi) = 1e-20: the residual's slope is below SignificantReal, no Newton step
    is taken (OpenSim perturbs at random there), the tendon's 500 N stay unbalanced:
    not converged after 20 iterations (OpenSim would throw), v = -1 as OpenSim sets
    it, and no exception."""
    p = mm.row_from_xml(ET.fromstring("<Millard2012EquilibriumMuscle name='x'/>"))
    v, fv, err, ok = mm.damped_fiber_velocity(0.5, 1.0, 0.0, 0.5, 1e-20, p)
    assert not ok and v == -1.0 and abs(err) > 1e-6
    v, fv, err, ok = mm.damped_fiber_velocity(0.5, 1.0, 0.0, 0.5, 1.0, p)
    assert ok and abs(err) <= 1e-10 * p[mm.FO]
    assert mm.undamped_fiber_velocity(0.0, 1.0, 0.0, 0.5, 1.0, p)[2] is False


def test_zz_report_max_errors():
    print("\nmax relative error vs OpenSim:", {k: f"{v:.1e}" for k, v in sorted(MAX_ERR.items())})


def test_packed_rows_are_remembered_but_never_shared():
    """``Millard2012.packed_row`` remembers a muscle's row (a model rebuilt by
    ``Model.replace`` does not build its curves again): the same bits as
    ``row_from_params``, another row for another parameter, and a fresh, writable copy
    each call (changing one leaves the next call's alone)."""
    import nmsim
    from nmsim.muscle.families.millard2012 import Millard2012, row_from_params

    m = nmsim.load_model("gait10dof18musc")
    p = dict(m.muscles[0].params)
    a = Millard2012.packed_row(p, m.muscles[0].name)
    assert np.array_equal(a, row_from_params(p, m.muscles[0].name))
    b = Millard2012.packed_row({**p, "fiber_damping": 0.2}, m.muscles[0].name)
    assert not np.array_equal(a, b)
    a[:] = 0.0
    c = Millard2012.packed_row(p, m.muscles[0].name)
    assert np.array_equal(c, row_from_params(p, m.muscles[0].name)) and c.flags.writeable
