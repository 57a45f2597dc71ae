"""What OpenSim's model library holds that nmsim cannot model is refused in one line that
names the component: the 9 models with contact, and the deprecated Schutte1993 wrist. A
contact force can be left out by name (``--drop-force``): recorded in the provenance and
warned about by every load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

from nmsim.io.osim_import import OsimImportError, import_osim  # noqa: E402
from nmsim.models.loader import model_from_dict, model_from_text, model_to_toml  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
#: (file, the component its one-line refusal names)
REFUSED = [("Jumper/DynamicJumperModel.osim", "HuntCrossleyForce is a contact force"),
           ("ToyLanding/ToyLandingModel.osim", "HuntCrossleyForce is a contact force"),
           ("ToyLanding/ToyLandingModel_AFO.osim", "BushingForce is not supported"),
           ("ToyLanding/ToyLandingModel_activeAFO.osim", "BushingForce is not supported"),
           ("BouncingBlock/bouncing_block.osim", "PointOnLineConstraint is not supported"),
           ("BouncingBlock/bouncing_block_weak_spring.osim", "PointOnLineConstraint is not supported"),
           ("WalkerModel/WalkerModel.osim", "HuntCrossleyForce is a contact force"),
           ("WalkerModel/WalkerModelTerrain.osim", "HuntCrossleyForce is a contact force"),
           ("SoccerKick/SoccerKickingModel.osim", "FreeJoint is not supported"),
           ("WristModel/wrist.osim", "mass > 0")]


def _file(rel):
    path = MODELS / rel
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    return path


@pytest.mark.parametrize("rel, says", REFUSED, ids=[r for r, _ in REFUSED])
def test_refused_in_one_line(rel, says):
    with pytest.raises(OsimImportError) as exc:
        import_osim(_file(rel))
    msg = str(exc.value)
    assert "\n" not in msg and says in msg, msg
    if "contact force" in msg:
        assert "--drop-force" in msg


def test_drop_force_imports_the_walker_without_its_contact(tmp_path):
    """WalkerModel with its six HuntCrossleyForces dropped: a passive 7-coordinate model
    whose mass matrix is OpenSim's (forces off) at a random state, each dropped force in
    ``[[provenance.dropped]]`` and in a warning of every load, the model file round-trips;
    a name the ForceSet lacks is refused with a suggestion."""
    from test_model_library import OpenSimDynamics

    path = _file("WalkerModel/WalkerModel.osim")
    om = osim.Model(str(path))
    fs = om.getForceSet()
    contact = [fs.get(k).getName() for k in range(fs.getSize()) if fs.get(k).getConcreteClassName() == "HuntCrossleyForce"]
    assert len(contact) == 6
    d = import_osim(path, drop_forces=contact)
    m = model_from_dict(d)
    assert m.n_muscles == 0 and m.n_coordinates == 7
    assert [x["name"] for x in d["provenance"]["dropped"]] == contact
    assert all("contact force" in x["reason"] for x in d["provenance"]["dropped"])
    back = model_from_text(model_to_toml(m))
    assert sum("the import dropped" in w for w in back.warnings) == 6
    od = OpenSimDynamics(path)
    rng = np.random.default_rng(3)
    q = np.array(m.q_rest) + rng.uniform(-0.2, 0.2, m.n_coordinates)
    full = {**m.full_coordinates(q)}
    M, _ = od.at(full, {n: 0.0 for n in od.names}, {n: 0.0 for n in od.names})
    idx = [od.names.index(n) for n in m.coordinate_names]
    Mo = M[np.ix_(idx, idx)]
    assert np.max(np.abs(m.mass_matrix(q) - Mo)) <= 1e-9 * np.max(np.abs(Mo))
    with pytest.raises(OsimImportError, match="no force named 'LFootForc'.*did you mean 'LFootForce'"):
        import_osim(path, drop_forces=["LFootForc"])


def test_cli_drop_force(tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    path = _file("WalkerModel/WalkerModel.osim")
    out = tmp_path / "walker.toml"
    r = CliRunner().invoke(cli, ["model", "import-osim", str(path), "--output", str(out)])
    assert r.exit_code == 2 and "--drop-force" in r.output
    om = osim.Model(str(path))
    fs = om.getForceSet()
    args = [a for k in range(fs.getSize()) if fs.get(k).getConcreteClassName() == "HuntCrossleyForce"
            for a in ("--drop-force", fs.get(k).getName())]
    r = CliRunner().invoke(cli, ["model", "import-osim", str(path), "--output", str(out), *args])
    assert r.exit_code == 0, r.output
    assert "[[provenance.dropped]]" in out.read_text()
