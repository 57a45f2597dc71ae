"""The QP's force bounds: the paper's instantaneous envelope (12) or the forces the
activation dynamics reach by the next tick (``envelope="reachable"``, track's default).

The oracles: each family's ``force_at`` is inverted by its own velocity law
(``activation_for_velocity``, a separate closed form), its ends are the envelope's, and
the reachable activations are scipy's solve_ivp(Radau) of the activation ODE (1) over one
control step, not the families' exact steps.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import nmsim
from nmsim.codes import FLAG_ENVELOPE_CLAMPED
from nmsim.errors import OptionValueError
from nmsim.models import load_model
from nmsim.muscle.families import FAMILIES
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation.data import pack_model
from nmsim.simulation.kernel import reachable_envelope
from nmsim.simulation.settings import make_settings


def _millard_row(rng):
    F = FAMILIES["millard2012"]
    params = {k: v.default for k, v in F.parameters.items() if not v.optional}
    params.update(max_isometric_force=800.0, optimal_fiber_length=0.1, tendon_slack_length=0.25,
                  pennation_angle_at_optimal=float(rng.uniform(0.0, 0.3)))
    return F.packed_row(params)


def family_rows():
    """(family code, name, parameter row) for muscles of every family: rengifo2010's and
    arm26's (thelen2003) built-in muscles and Millard muscles from default curves."""
    rng = np.random.default_rng(0)
    rows = []
    for model in ("rengifo2010", "arm26"):
        pk = pack_model(load_model(model))
        rows += [(int(pk.family[i]), model, np.array(pk.mus[i])) for i in range(pk.mus.shape[0])]
    rows += [(fam.MILLARD2012, "millard", _millard_row(rng)) for _ in range(3)]
    return rows


ROWS = family_rows()


@pytest.mark.parametrize("code,name,p", ROWS, ids=[f"{r[1]}-{k}" for k, r in enumerate(ROWS)])
def test_force_at_is_the_velocity_law_inverted(code, name, p):
    """force_at(L, v, a) is the force at which the family's velocity law gives v at a
    (activation_for_velocity returns a), and the envelope's ends are it at a_min and 1."""
    rng = np.random.default_rng(code)
    vmax_scale = 10.0 if code != fam.RENGIFO2010 else 1.0
    a_min = fam.a_min(code, p)
    n = 0
    for _ in range(300):
        L = rng.uniform(0.6, 1.5)
        v = rng.uniform(-0.6, 0.6) * vmax_scale
        a = rng.uniform(max(a_min, 0.05), 1.0)
        fmin, fmax, _, _ = fam.envelope(code, L, v, p)
        assert fam.force_at(code, L, v, a_min, p) == pytest.approx(fmin, rel=1e-13, abs=1e-15)
        assert fam.force_at(code, L, v, 1.0, p) == pytest.approx(fmax, rel=1e-13, abs=1e-15)
        f = fam.force_at(code, L, v, a, p)
        if code == fam.MILLARD2012:   # the fiber's force along the tendon: linear in a
            f0, f1 = fam.force_at(code, L, v, 0.0, p), fam.force_at(code, L, v, 1.0, p)
            assert f == pytest.approx(f0 + a * (f1 - f0), rel=1e-12)
            continue
        if f <= 1e-3:
            continue
        if code == fam.THELEN2003 and v / vmax_scale / (0.25 + 0.75 * a) < -0.9:
            continue   # beyond the law's maximal shortening velocity at a: extrapolated, not inverted
        assert fam.activation_for_velocity(code, L, v, f, p) == pytest.approx(a, rel=1e-8)
        n += 1
    assert code == fam.MILLARD2012 or n > 100


def _activation_ode(code, p, u, a0, h):
    """Activation after h s under u, by Radau on the family's activation_rate (1)."""
    sol = solve_ivp(lambda t, y: [fam.activation_rate(code, u, y[0], p)], (0.0, h), [a0],
                    method="Radau", rtol=1e-12, atol=1e-14)
    return float(sol.y[0, -1])


@pytest.mark.parametrize("code,name,p", ROWS[::3], ids=[f"{r[1]}-{3 * k}" for k, r in enumerate(ROWS[::3])])
def test_reachable_envelope_is_the_force_at_the_activations_reached(code, name, p):
    """The reachable bounds are the forces at the activations that (1), integrated by Radau
    over one control step from a under u = a_min and u = 1, reaches; they lie inside (12)."""
    rng = np.random.default_rng(7)
    a_min, h = fam.a_min(code, p), 1e-3
    for _ in range(20):
        L, v, a = rng.uniform(0.7, 1.3), rng.uniform(-0.3, 0.3), rng.uniform(max(a_min, 0.02), 0.95)
        lo, hi, fpas, fact = reachable_envelope(code, L, v, a, h, p)
        assert (fpas, fact) == fam.envelope(code, L, v, p)[2:]   # (12)'s parts, bit for bit
        a_lo, a_hi = (_activation_ode(code, p, u, a, h) for u in (a_min, 1.0))
        assert a_min < a_lo < a < a_hi < 1.0
        assert lo == pytest.approx(fam.force_at(code, L, v, a_lo, p), rel=1e-8)
        assert hi == pytest.approx(fam.force_at(code, L, v, a_hi, p), rel=1e-8)
        fmin, fmax, _, _ = fam.envelope(code, L, v, p)
        if fmin > 0.0:
            assert fmin < lo < hi < fmax


def test_envelope_option_is_validated_and_recorded():
    with pytest.raises(OptionValueError, match="unknown envelope 'soon'"):
        make_settings(2, criterion=27, envelope="soon")
    s = make_settings(2, criterion=27)
    assert s.envelope == "instantaneous" and "(12) at the fiber state" in json.loads(s.to_json())["force_bounds"]
    r = make_settings(2, criterion=27, envelope="reachable")
    assert "one control step" in json.loads(r.to_json())["force_bounds"]


def test_reachable_run_keeps_its_bounds_and_paper_runs_keep_twelve():
    """A 50-ms paper run with each envelope: the default's force bounds are (12) at the
    recorded fiber state, the reachable run's are those at the activations reachable from the
    recorded activation; the QP's forces stay within the bounds of their own run."""
    T = 0.05
    runs = {e: nmsim.simulate("rengifo2010", criterion=27, duration=T, envelope=e)
            for e in ("instantaneous", "reachable")}
    m = load_model("rengifo2010")
    pk = pack_model(m)
    fo = np.array([mu.params["fo"] for mu in m.muscles])
    for e, ds in runs.items():
        assert ds.attrs["run_status"] == "completed"
        assert json.loads(ds.attrs["settings"])["force_bounds"] == json.loads(
            make_settings(2, criterion=27, envelope=e).to_json())["force_bounds"]
        a, L, v = (ds[k].values for k in ("activation", "fiber_length_norm", "fiber_velocity_norm"))
        for k in range(1, ds.sizes["time"] - 1, 7):
            for i in range(m.n_muscles):
                p = pk.mus[i]
                if e == "instantaneous":
                    want = fam.envelope(int(pk.family[i]), L[k, i], v[k, i], p)[:2]
                else:
                    want = reachable_envelope(int(pk.family[i]), L[k, i], v[k, i], a[k, i], 1e-3, p)[:2]
                got = ds.force_min.values[k, i] / fo[i], ds.force_max.values[k, i] / fo[i]
                np.testing.assert_allclose(got, np.maximum(want, 0.0), rtol=1e-9, atol=1e-12)
        f, lo, hi = ds.force_des.values, ds.force_min.values, ds.force_max.values
        assert np.all(f >= lo - 1e-6 * fo) and np.all(f <= hi + 1e-6 * fo)
    assert "reachable by the next tick" in runs["reachable"].force_max.attrs["long_name"]
    assert "reachable" not in runs["instantaneous"].force_max.attrs["long_name"]
    # the reachable interval is narrower wherever the activation is away from its ends
    width = {e: (d.force_max - d.force_min).values[1:] for e, d in runs.items()}
    assert np.all(width["reachable"] <= width["instantaneous"] + 1e-9)
    assert np.median(width["reachable"] / np.maximum(width["instantaneous"], 1e-9)) < 0.5


def test_track_defaults_to_the_reachable_bounds():
    from nmsim.analysis.track import ARM26_IK

    ds = nmsim.track("arm26", ARM26_IK, t_start=0.5, t_end=0.52)
    assert "one control step" in json.loads(ds.attrs["settings"])["force_bounds"]
    assert not np.any(ds.step_flags.values & FLAG_ENVELOPE_CLAMPED)
    paper = nmsim.track("arm26", ARM26_IK, t_start=0.5, t_end=0.52, envelope="instantaneous")
    assert "(12) at the fiber state" in json.loads(paper.attrs["settings"])["force_bounds"]


def test_cli_refuses_an_unknown_envelope(tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    r = CliRunner().invoke(cli, ["simulate", "--criterion", "27", "--duration", "0.01", "--envelope", "later",
                                 "--out", str(tmp_path / "x.nc")])
    assert r.exit_code == 2 and "later" in r.output and not (tmp_path / "x.nc").exists()


# ---------------------------------------------------------------- honest residuals (issue 19 item 6)
def test_actuator_shares_by_hand():
    from nmsim.analysis.residuals import actuator_shares

    g = np.array([[[2.0, 0.0], [-1.0, 0.0]]])          # 1 tick, 2 actuators, 2 coordinates
    muscles = np.array([[-7.0, 0.0]])
    ext = np.array([[0.0, 0.0]])
    share = actuator_shares(g, muscles, ext)
    np.testing.assert_allclose(share[0], [[0.2, 0.0], [0.1, 0.0]])   # 2/(7+2+1), 1/10; 0 where nothing acts


def test_static_optimization_flags_a_reserve_that_carries_the_elbow():
    """arm26 with its muscles at a tenth of their strength and a cheap elbow reserve: the
    reserve's share is |its torque| / (|R F| + |its torque|) at every frame (from the
    result's own columns), frames above the limit are flagged and reported in one line."""
    from nmsim.analysis.track import ARM26_IK
    from nmsim.skeleton.forces import Actuator

    arm = load_model("arm26")
    weak = arm.replace(max_isometric_force=[0.1 * mu.params["max_isometric_force"] for mu in arm.muscles])
    reserve = Actuator(name="elbow_reserve", coordinate="r_elbow_flex", optimal_force=10.0)
    ds = nmsim.static_optimization(weak, ARM26_IK, actuators=[reserve], t_start=0.3, t_end=0.6)
    j = list(ds.joint.values).index("r_elbow_flex")
    g = ds.actuator_force.values[:, 0]
    want = np.abs(g) / (np.abs(ds.torque.values[:, j]) + np.abs(g))
    np.testing.assert_allclose(ds.actuator_share.values[:, 0], want, rtol=1e-12)
    assert set(ds.actuator_share_coordinate.values[:, 0]) == {"r_elbow_flex"}
    over = ds.actuator_over_limit.values[:, 0]
    assert np.array_equal(over, want > 0.05) and over.any()
    report = json.loads(ds.attrs["actuator_share_report"])
    assert report[0]["actuator"] == "elbow_reserve" and report[0]["ticks_over"] == int(over.sum())
    assert report[0]["peak_share"] == pytest.approx(want.max())
    line = [w for w in json.loads(ds.attrs["run_warnings"]) if w.startswith("actuator elbow_reserve")]
    assert len(line) == 1 and "of r_elbow_flex" in line[0]
    with pytest.raises(OptionValueError, match="actuator_share_limit"):
        nmsim.static_optimization(weak, ARM26_IK, actuators=[reserve], actuator_share_limit=0.0)


@pytest.mark.parametrize("code,name,p", ROWS[::3], ids=[f"{r[1]}-{3 * k}" for k, r in enumerate(ROWS[::3])])
def test_envelope_reaching_is_force_at_and_the_envelope_bit_for_bit(code, name, p):
    """dispatch.envelope_reaching (millard2012: one evaluation of the curves for the four
    numbers the kernel's tick needs) is force_at at both activations and (12)'s passive and
    active parts, to the last bit; at a_min and 1 its ends are (12)'s (millard2012's (12) is
    this function: bit for bit; the others' to 1e-13)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        L, v = rng.uniform(0.5, 1.6), rng.uniform(-0.5, 0.5)
        a1, a2 = np.sort(rng.uniform(0.0, 1.0, 2))
        got = fam.envelope_reaching(code, L, v, a1, a2, p)
        env = fam.envelope(code, L, v, p)
        assert got == (fam.force_at(code, L, v, a1, p), fam.force_at(code, L, v, a2, p), env[2], env[3])
        ends = fam.envelope_reaching(code, L, v, fam.a_min(code, p), 1.0, p)
        if code == fam.MILLARD2012:   # (12) is this very function there
            assert ends == env
        else:
            np.testing.assert_allclose(ends, env, rtol=1e-13, atol=1e-15)
