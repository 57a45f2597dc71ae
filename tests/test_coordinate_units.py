"""Each coordinate carries its unit into every result: a rotation in rad, a translation
(gait10dof18musc's pelvis_tx, pelvis_ty) in m. The Dataset's coordinates ``units`` and
``force_units``, the variables' ``units`` attributes, track's tracking errors, the summary's
peak errors and the forward command's report say which; a rotational model keeps "rad"."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.analysis.summary import peak_errors_deg, peak_errors_m, summarize
from nmsim.io.dataset import add_coordinate_units, coordinate_units_of, read_netcdf, write_netcdf

GAIT = Path("/work/shared/opensim/gait10dof18musc")
needs_gait = pytest.mark.skipif(not (GAIT / "subject01.osim").is_file(), reason="gait10dof18musc not available")
opensim = pytest.importorskip("opensim")


@pytest.fixture(scope="module")
def gait():
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    return model_from_dict(import_osim(GAIT / "subject01.osim"))


def test_rotational_model_keeps_rad():
    ds = nmsim.simulate(criterion=27, duration=0.01)
    assert ds.q.attrs["units"] == "rad" and ds.torque.attrs["units"] == "N m"
    assert coordinate_units_of(ds) == ["rad", "rad"] and list(ds.force_units.values) == ["N m", "N m"]
    assert set(peak_errors_deg(ds)) == {"shoulder", "elbow"} and peak_errors_m(ds) == {}


def test_add_coordinate_units_refuses_other_units():
    import xarray as xr

    ds = xr.Dataset({"q": (("time", "joint"), [[0.0]])}, coords={"joint": ["a"]})
    with pytest.raises(ValueError, match="'rad' or 'm'"):
        add_coordinate_units(ds, ["deg"])
    assert coordinate_units_of(ds) == ["rad"]   # a file without the coordinate: nmsim's old, rotational


@needs_gait
def test_translations_are_in_metres_everywhere(gait, tmp_path, capsys):
    from nmsim.io.opensim_files import read_motion

    units = dict(zip(gait.coordinate_names, gait.coordinate_units))
    assert units["pelvis_tx"] == units["pelvis_ty"] == "m" and units["knee_angle_r"] == "rad"
    mot = read_motion(GAIT / "IK" / "subject01_walk_IK.mot", gait, unknown="ignore")
    assert mot.units.sel(joint="pelvis_ty").item() == "m" and mot.q.attrs["units"] == "rad or m (units)"
    # pelvis_ty is the pelvis height in m (about 0.9-1 m), not an angle converted from degrees
    assert 0.8 < float(mot.q.sel(joint="pelvis_ty").mean()) < 1.1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)        # RRA's repeated last row
        ds = nmsim.track(gait, GAIT / "RRA" / "subject_adjusted_Kinematics_q.sto", t_start=0.6, t_end=0.62,
                         cutoff_hz=None)
    assert ds.units.sel(joint="pelvis_tx").item() == "m" and ds.force_units.sel(joint="pelvis_tx").item() == "N"
    assert ds.units.sel(joint="hip_flexion_r").item() == "rad"
    assert ds.q.attrs["units"] == "rad or m (units)" and ds.torque_des.attrs["units"] == "N m or N (force_units)"
    assert ds.moment_arm.attrs["units"] == "m or 1 (units)"
    assert json.loads(ds.attrs["tracking_error_units"]) == units
    err = np.abs(ds.q.values - ds.q_des.values).max(axis=0)
    got = json.loads(ds.attrs["tracking_error_max"])
    np.testing.assert_allclose([got[c] for c in gait.coordinate_names], err, rtol=1e-12)
    s = summarize(ds)
    assert set(s["peak_error_m"]) == {"pelvis_tx", "pelvis_ty"}
    assert "pelvis_tx" not in s["peak_error_deg"] and "knee_angle_r" in s["peak_error_deg"]
    assert s["peak_error_m"]["pelvis_ty"] == pytest.approx(err[gait.coordinate_names.index("pelvis_ty")])
    fw = nmsim.forward(gait, excitation=0.05, duration=0.002)
    assert coordinate_units_of(fw) == list(gait.coordinate_units) and fw.qdot.attrs["units"] == "rad/s or m/s (units)"
    path = write_netcdf(ds, tmp_path / "walk.nc")
    back = read_netcdf(path)
    assert coordinate_units_of(back) == list(gait.coordinate_units)
    assert back.q.attrs["units"] == "rad or m (units)"
