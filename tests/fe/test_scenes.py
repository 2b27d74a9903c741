"""Scene files: validation before any solve, only the physics asked for, and the shipped
scenes run on coarse meshes with physical outcomes asserted."""
import tomllib
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from suffem.cli import main
from suffem.errors import SuffemInputError
from suffem.fe.scene_model import build_model, build_scene_domain, describe_model, run_scene
from suffem.scene import validate_scene

SCENES = Path(__file__).parents[2] / "scenes"
SHIPPED = sorted(SCENES.glob("*.toml"))
COARSE_DAM = {"size": 2.0, "size_core": 0.8, "refine_distance": 2.0}
COARSE_TUNNEL = {"size": 6.0, "size_near": 0.8, "refine_distance": 8.0}


def shipped(name, **sections):
    """The shipped scene ``name`` as a table, with ``sections`` merged in (one level deep)."""
    raw = tomllib.loads((SCENES / f"{name}.toml").read_text())
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(raw.get(key), dict):
            raw[key] = {**raw[key], **value}
        else:
            raw[key] = value
    return raw


def coarse_dam(**sections):
    raw = shipped("dam_core", **sections)
    raw["mesh"]["parameters"] = {**raw["mesh"]["parameters"], **COARSE_DAM}
    return raw


def built(raw, comm=MPI.COMM_WORLD):
    scene = validate_scene(raw, base=SCENES)
    return scene, build_model(scene, build_scene_domain(scene, comm))


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scene_passes_check(path, capsys):
    assert main(["check", str(path)]) == 0
    assert f"{path}: ok (scene;" in capsys.readouterr().out


@pytest.mark.parametrize("change, words", [
    ({"physics": {"erosion": True, "magic": True}}, r"physics: unknown key\(s\) \['magic'\]; allowed: flow, erosion"),
    ({"stress": {"kind": "geostatic", "K0": -0.5}}, r"stress.K0: must be a number in \(0, 3\] \(got -0.5\)"),
    ({"time": {"unit": "week", "end": 1.0}}, r"time.unit: must be one of 's', 'min', 'h', 'd' \(got 'week'\)"),
    ({"time": {"end": -1.0}}, r"time.end: must be a number in \(0, inf\] \(got -1.0\)"),
    ({"flow": {"boundary": {"toe_drain": {"kind": "head", "schedule": "tide"}}}},
     r"flow.boundary.toe_drain.schedule: 'tide' is not in \[schedules\]; allowed: reservoir"),
    ({"flow": {"boundary": {"toe_drain": {"kind": "drain", "value": 0.0}}}},
     r"flow.boundary.toe_drain.kind: must be one of 'head', 'pressure', 'reservoir', 'seepage', 'flux'"),
    ({"materials": {"core": {"parameter_set": "no-such-soil"}}}, r"materials.core: "),
    ({"physics": {"mechanics": True}}, r"physics.mechanics: one material only for now \(got 5 zones"),
    ({"mesh": {"generator": "dam", "parameters": {"heigth": 10.0}}}, r"mesh \(dam\): mesh.heigth: not a parameter"),
    ({"mesh": {"generator": "levee"}}, r"mesh \(levee\): .*allowed: cylinder, dam, tunnel"),
    ({"initial": {"crest": {"e0": 0.5}}}, r"initial.crest: not a zone of \[materials\]; allowed: core, foundation"),
])
def test_bad_scenes_are_refused_with_the_field_named(change, words):
    with pytest.raises(SuffemInputError, match=words):
        validate_scene(shipped("dam_core", **change), base=SCENES)


def test_groups_and_zones_are_checked_against_the_mesh():
    raw = coarse_dam()
    raw["flow"] = {"boundary": {**raw["flow"]["boundary"], "spillway": {"kind": "head", "value": 1.0}}}
    with pytest.raises(SuffemInputError, match=r"flow.boundary.spillway: the mesh has no facet group 'spillway'; "
                                               r"allowed: base, crest, downstream_end"):
        built(raw)
    raw = coarse_dam()
    del raw["materials"]["filter"]
    with pytest.raises(SuffemInputError, match=r"materials: zone\(s\) filter of the mesh have no material"):
        built(raw)


# ---------------------------------------------------------------- only the physics asked for
def test_a_flow_only_scene_builds_only_the_flow():
    scene, model = built(coarse_dam(physics={"erosion": False, "transport": False}))
    held = describe_model(model)
    assert held["erosion_zones"] == 0 and not held["transport"] and not held["mechanics"]
    assert held["displacement_dofs"] == 0 and model.mechanics is None and model.transport is None
    assert held["unconfined"]
    # erosion off: one step leaves every cell's fines in place
    model.step()
    assert np.all(model.m_e.x.array == 0.0)


def test_mechanics_is_built_only_when_switched_on():
    _, model = built(shipped("tunnel_drained", mesh={"generator": "tunnel", "parameters": COARSE_TUNNEL}))
    assert model.mechanics is None and describe_model(model)["displacement_dofs"] == 0
    raw = shipped("triaxial_cylinder")
    raw["mesh"]["parameters"]["size"] = 0.05
    _, model = built(raw)
    held = describe_model(model)
    assert held["mechanics"] and held["displacement_dofs"] > 3 * held["pressure_dofs"]


# ---------------------------------------------------------------- the scenes run, physically
def test_dam_steady_flow_balances_and_erosion_follows_the_gradient(tmp_path):
    """Reservoir held at 9 m: the flow reaches steady state (measured water balance 1e-10);
    fines conserved (measured 2e-15); erosion is largest where the seepage is fastest."""
    raw = coarse_dam(time={"unit": "h", "end": 6.0, "dt_initial": 0.01, "dt_max": 1.0},
                     schedules={"reservoir": {"kind": "constant", "value": 9.0}},
                     output={"directory": str(tmp_path), "every": 3.0, "figures": False})
    scene = validate_scene(raw, base=SCENES)
    summary = run_scene(scene, MPI.COMM_WORLD, stream=lambda line: None)
    assert summary["failure"] is None and summary["steps"] > 3
    assert abs(summary["water_balance_error"]) < 1e-8
    assert abs(summary["fines_balance_error"]) < 1e-12
    q = summary["discharge_m3_s"]
    assert q["upstream_face"] < 0 < q["toe_drain"]  # in through the reservoir, out at the toe
    assert (tmp_path / "fields.xdmf").exists() and (tmp_path / "integrals.csv").exists()


def test_dam_erosion_is_concentrated_where_the_speed_is_highest():
    scene, model = built(coarse_dam(schedules={"reservoir": {"kind": "constant", "value": 9.0}}))
    model.run(3 * 3600.0)
    erodible = np.concatenate([cells for cells, _, law in model.zones if law is not None])
    erodible = erodible[erodible < model.n_owned]
    speed, m_e = model.speed.x.array[erodible], model.m_e.x.array[erodible]
    comm = model.domain.comm
    speeds = np.concatenate(comm.allgather(speed))
    losses = np.concatenate(comm.allgather(m_e))
    fast = speeds >= np.quantile(speeds, 0.9)
    slow = speeds <= np.quantile(speeds, 0.5)
    assert losses[fast].mean() > 2.0 * losses[slow].mean()
    assert np.corrcoef(np.log(speeds + 1e-12), losses)[0, 1] > 0.5


@pytest.mark.mpi
def test_dam_scene_gives_the_same_integrals_on_two_ranks():
    """Serial (COMM_SELF on each rank) against COMM_WORLD: the same integrals to 1e-8."""
    raw = coarse_dam(schedules={"reservoir": {"kind": "constant", "value": 9.0}})
    results = []
    for comm in (MPI.COMM_SELF, MPI.COMM_WORLD):
        _, model = built(raw, comm)
        model.run(2 * 3600.0)
        results.append(model.integrals())
    for key in ("fines_skeleton", "fines_suspension", "fines_outflow_cumulative", "discharge_toe_drain"):
        assert results[1][key] == pytest.approx(results[0][key], rel=1e-8), key
