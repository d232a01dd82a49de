"""Plants by name (``plant.builtin``) and the Kinova Jaco arm dm_control ships: its MJCF
has no actuators, so a torque motor per joint is added (`fsmc_mj.core.arm.with_motors`)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from fsmc_mj import UserError, load_log, load_scenario, simulate
from fsmc_mj.core.arm import BUILTINS, default_model_path, file_joints
from fsmc_mj.core.plant import build_model, build_plant
from fsmc_mj.recorders.mcap_log import McapRecorder, run_info
from tests.conftest import cli

JACO_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
HOME = BUILTINS["jaco"].home or ()
JACO = {"name": "jaco", "duration": 0.1, "plant": {"builtin": "jaco"},
        "reference": {"kind": "constant", "value": list(HOME)},
        "controller": {"kind": "pd", "model": {"kind": "mujoco"}}}


def scenario_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text("name: s\nduration: 0.1\n" + text)
    return path


def test_two_link_by_name_is_the_default_plant_and_resolves_as_before() -> None:
    default = load_scenario({"name": "a", "duration": 0.1})
    named = load_scenario({"name": "a", "duration": 0.1, "plant": {"builtin": "two_link"}})
    assert named.plant_path == default.plant_path == default_model_path()
    assert build_plant(named)[1] == build_plant(default)[1] == default_model_path().read_text()
    # A scenario that names no plant resolves without the key (its logs stay the same).
    assert "builtin" not in default.resolved()["plant"]
    assert named.resolved()["plant"]["builtin"] == "two_link"


def test_the_jaco_loads_by_name_from_dm_control_with_six_joints() -> None:
    sc = load_scenario(JACO)
    assert sc.joint_names == JACO_JOINTS
    assert sc.plant_path.parts[-3:] == ("third_party", "kinova", "jaco_arm.xml")
    assert "dm_control" in sc.plant_path.parts
    bare = mujoco.MjModel.from_xml_path(str(sc.plant_path))
    assert (bare.njnt, bare.nu) == (6, 0)  # the file itself has no actuators


@pytest.mark.parametrize(("plant", "line", "message"), [
    ("plant:\n  builtin: jaco\n  model: arm.xml\n", 4,
     "plant.builtin: builtin and model exclude each other"),
    ("plant:\n  builtin: kuka\n", 4,
     "plant.builtin: unknown builtin plant 'kuka' (expected one of two_link, jaco)"),
])
def test_a_plant_named_twice_or_unknown_is_one_located_line(tmp_path: Path, plant: str,
                                                            line: int, message: str) -> None:
    path = scenario_file(tmp_path, plant)
    with pytest.raises(UserError) as err:
        load_scenario(path)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{path}:{line}: {message}")


def test_the_schema_alone_refuses_a_plant_named_twice_or_unknown() -> None:
    from pydantic import ValidationError

    from fsmc_mj.core.scenario import PlantConfig

    for plant in ({"builtin": "jaco", "model": "a.xml"}, {"builtin": "kuka"}):
        with pytest.raises(ValidationError):
            PlantConfig.model_validate(plant)


def test_a_model_without_actuators_gets_a_torque_motor_per_joint() -> None:
    sc = load_scenario(JACO, ["plant.torque_limit=[1, 2, 3, 4, 5, 6]"])
    model, xml = build_plant(sc)
    assert model.nu == 6
    names = [model.actuator(i).name for i in range(6)]
    assert names == list(JACO_JOINTS)
    np.testing.assert_array_equal(model.actuator_trnid[:, 0], np.arange(6))
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 1.0)
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], 1.0)
    assert not model.actuator_ctrllimited.any()
    assert model.actuator_forcelimited.all()
    np.testing.assert_array_equal(model.actuator_forcerange,
                                  [[-v, v] for v in (1, 2, 3, 4, 5, 6)])
    # The text the logs attach compiles on its own (its mesh folder is absolute) to the
    # same model.
    again = mujoco.MjModel.from_xml_string(xml)
    for field in ("body_mass", "body_inertia", "geom_size", "jnt_range", "dof_armature",
                  "dof_frictionloss", "dof_damping", "mesh_vert", "actuator_forcerange"):
        np.testing.assert_array_equal(getattr(again, field), getattr(model, field), field)


def test_the_added_motors_drive_the_joints_like_any_arm_s() -> None:
    model, _ = build_plant(load_scenario(JACO, ["plant.torque_limit=null"]))
    assert not model.actuator_forcelimited.any()
    data = mujoco.MjData(model)
    data.ctrl[:] = [1.0, -2.0, 3.0, 0.5, -0.5, 0.25]
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.qfrc_actuator, data.ctrl)


def test_plant_variants_apply_to_a_model_with_added_motors(tmp_path: Path) -> None:
    plain = build_plant(load_scenario(JACO))[0]
    sc = load_scenario(JACO, ["plant.joint_damping=0.5", "plant.mass_scale=2"])
    damped, xml = build_plant(sc)
    assert damped.nu == 6
    np.testing.assert_allclose(damped.dof_damping, plain.dof_damping + 0.5)
    links = damped.jnt_bodyid  # the base, without a joint, is no link
    np.testing.assert_array_equal(damped.body_mass[links], 2 * plain.body_mass[links])
    assert damped.body_mass[1] == plain.body_mass[1]
    np.testing.assert_array_equal(damped.mesh_vert, plain.mesh_vert)
    # The variant's text names the mesh files again (not PyMJCF's hashed names): the log
    # of a run compiles to the plant it ran on.
    again = mujoco.MjModel.from_xml_string(xml)
    np.testing.assert_array_equal(again.body_inertia, damped.body_inertia)
    mcap = McapRecorder(tmp_path)
    simulate(load_scenario(JACO, ["plant.joint_damping=0.5", "plant.mass_scale=2",
                                  "duration=0.01"]), recorders=[mcap])
    info, _ = run_info(mcap.path)
    np.testing.assert_array_equal(info.model.body_mass, damped.body_mass)


def test_file_joints_of_the_jaco_check_its_added_motors() -> None:
    assert file_joints(BUILTINS["jaco"].mjcf()) == JACO_JOINTS


def test_the_jaco_s_torque_limits_are_dm_control_s() -> None:
    from dm_control.entities.manipulators.kinova import jaco_arm

    large, small = jaco_arm._LARGE_JOINT_MAX_TORQUE, jaco_arm._SMALL_JOINT_MAX_TORQUE
    sc = load_scenario(JACO)
    assert sc.plant.torque_limit == (large,) * 3 + (small,) * 3 == (30.5,) * 3 + (6.8,) * 3
    model = build_model(sc)
    np.testing.assert_array_equal(model.actuator_forcerange[:, 1], sc.plant.torque_limit)
    assert model.actuator_forcelimited.all()
    # The paper's arm has no default limit; a scenario may lift the Jaco's.
    assert load_scenario({"name": "a", "duration": 0.1}).plant.torque_limit is None
    assert load_scenario(JACO, ["plant.torque_limit=null"]).plant.torque_limit is None


def test_the_jaco_starts_at_its_home_pose_inside_its_ranges_and_free_of_contacts() -> None:
    sc = load_scenario(JACO)
    assert sc.initial.q == HOME
    model = build_model(sc)
    data = mujoco.MjData(model)
    data.qpos[:] = HOME
    mujoco.mj_forward(model, data)
    assert data.ncon == 0
    limited = model.jnt_limited.astype(bool)
    assert list(np.flatnonzero(limited)) == [1, 2]  # joint_2, joint_3
    lo, hi = model.jnt_range[limited].T
    assert np.all((lo < np.array(HOME)[limited]) & (np.array(HOME)[limited] < hi))
    assert not np.all((lo <= 0) & (hi >= 0))  # q = 0 is outside them
    # Gravity loads joint_2 beyond its friction loss: holding the pose takes torque.
    assert abs(data.qfrc_bias[1]) > model.dof_frictionloss[1]
    # A scenario that gives initial.q keeps it.
    given = [0.0, 2.0, 2.0, 0.0, 0.0, 0.0]
    assert load_scenario(JACO, [f"initial.q={given}"]).initial.q == tuple(given)


def test_initial_q_outside_a_joint_range_is_one_located_line(tmp_path: Path) -> None:
    path = scenario_file(tmp_path, "plant: {builtin: jaco}\n"
                         "reference: {kind: constant, value: [0, 2.5, 1.6, 0, 0, 0]}\n"
                         "controller: {kind: pd, model: {kind: mujoco}}\n"
                         "initial:\n  q: [0, 2.5, 6.0, 0, 0, 0]\n")
    with pytest.raises(UserError) as err:
        load_scenario(path)
    assert str(err.value) == (f"{path}:7: initial.q: joint 'joint_3' starts at 6 rad, "
                              "outside its range [0.331613, 5.95157] rad")
    code, _, stderr = cli("run", path, "--out", tmp_path / "out")
    assert code == 2 and stderr.count("\n") == 1 and "joint 'joint_3' starts at 6 rad" in stderr
    assert not (tmp_path / "out").exists()
    # Starting on the reference, initial.q is not used.
    assert load_scenario(path, ["initial.from_reference=true"]).initial.from_reference


def contacts(sc, q: np.ndarray) -> list[int]:
    """``data.ncon`` of the plant of ``sc`` at each row of ``q``."""
    model = build_model(sc)
    data = mujoco.MjData(model)
    counts = []
    for row in q:
        data.qpos[:] = row
        mujoco.mj_forward(model, data)
        counts.append(data.ncon)
    return counts


def test_computed_torque_pd_holds_the_home_pose() -> None:
    sc = load_scenario(JACO, ["duration=0.5"])
    result = simulate(sc)
    assert result.status == "ok"
    # The nominal model (MuJoCo's, of the same file) cancels gravity: the arm stays put.
    assert np.abs(result.e).max() < 1e-9
    assert result.metrics["joint_2"]["peak_torque"] > 3.0  # gravity's 3.6 N·m on joint_2
    assert contacts(sc, result.q[::50]) == [0] * 10
    # With its motors limited to 1e-9 N·m the same arm sags: the controller holds it.
    unpowered = simulate(load_scenario(JACO, ["duration=0.5", "plant.torque_limit=1e-9"]))
    assert np.abs(unpowered.e[:, 1]).max() > 1e-2


def test_computed_torque_pd_tracks_a_sinusoid_about_home_and_logs_it(tmp_path: Path) -> None:
    sc = load_scenario(JACO, ["duration=1.0", "initial.from_reference=true",
                              f"reference={{kind: sinusoid, offset: {list(HOME)}, "
                              "amplitude: 0.1, frequency: 0.5}"])
    mcap = McapRecorder(tmp_path)
    result = simulate(sc, recorders=[mcap])
    assert result.status == "ok"
    # The joints' friction loss (2 and 1 N·m) is not in the nominal model: it leaves
    # about 1.2e-3 rad of error.
    assert np.abs(result.e).max() < 2e-3
    peaks = np.array([result.metrics[j]["peak_torque"] for j in sc.joint_names])
    assert np.all(peaks < sc.plant.torque_limit) and peaks.min() > 1.0
    assert contacts(sc, result.q[::100]) == [0] * 10
    assert load_log(mcap.path).equal_arrays(result)
    # The attached MJCF is the plant with its motors, and compiles from the log alone.
    info, _ = run_info(mcap.path)
    assert info.model.nu == 6 and info.mjcf_xml == build_plant(sc)[1]


def test_a_faulty_jaco_run_s_log_reads_back_exactly_from_its_payloads(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from fsmc_mj.recorders import mcap_log

    sc = load_scenario(JACO, ["duration=0.2",
                              "faults=[{kind: gain, joint: joint_6, value: 0.5, start: 0.1}]"])
    mcap = McapRecorder(tmp_path)
    result = simulate(sc, recorders=[mcap])
    assert result.fault_active[-1].all() and not result.fault_active[0].any()

    def refuse(*_: object) -> None:
        raise AssertionError("the log's payloads were not read directly")

    # Messages of more than 15 fields (Reference: 19) are read as written, not decoded
    # one by one.
    monkeypatch.setattr(mcap_log, "_arrays_from_messages", refuse)
    assert load_log(mcap.path).equal_arrays(result)


def test_a_payload_is_welded_at_the_plants_payload_site() -> None:
    # The Jaco's is its wristsite, the paper's arm's the tip; plant.payload_site picks one.
    def gravity_at_home(plant: dict) -> np.ndarray:
        model = build_model(load_scenario({**JACO, "plant": {"builtin": "jaco", **plant}}))
        data = mujoco.MjData(model)
        data.qpos[:] = HOME
        mujoco.mj_forward(model, data)
        return data.qfrc_bias.copy()

    bare, loaded = gravity_at_home({}), gravity_at_home({"payload_mass": 1.0})
    model = build_model(load_scenario({**JACO, "plant": {"builtin": "jaco",
                                                         "payload_mass": 1.0}}))
    wrist = model.site("wristsite").bodyid[0]
    assert model.body("payload").parentid[0] == wrist
    assert abs(loaded[1] - bare[1]) > 0.3  # a kilogram at the wrist loads the shoulder
    assert "payload_site" not in load_scenario(JACO).resolved()["plant"]
    with pytest.raises(UserError, match=r"<scenario>: plant.payload_site: the MJCF has no "
                                        r"site named 'elbow' \(its sites on links: tip\)"):
        load_scenario({"name": "a", "duration": 0.1, "plant": {
            "payload_mass": 1.0, "payload_site": "elbow"}})


@pytest.mark.parametrize("plant", [
    {"payload_mass": 0.5}, {"mass_scale": [1.0, 1.2, 1.0, 1.0, 1.0, 1.0]},
    {"joint_damping": 0.1}, {"joint_friction": 0.1}, {"torque_limit": 5.0},
    {"gravity": "template"}])
def test_plant_variants_build_on_the_jaco(plant: dict) -> None:
    base = build_model(load_scenario(JACO))
    model = build_model(load_scenario({**JACO, "plant": {"builtin": "jaco", **plant}}))
    key, value = next(iter(plant.items()))
    match key:
        case "payload_mass":
            assert model.body_mass.sum() == pytest.approx(base.body_mass.sum() + value)
        case "mass_scale":
            body = model.jnt_bodyid[1]  # joint_2's link
            np.testing.assert_allclose(model.body_mass[body], 1.2 * base.body_mass[body])
        case "joint_damping":
            np.testing.assert_allclose(model.dof_damping, base.dof_damping + value)
        case "joint_friction":
            np.testing.assert_allclose(model.dof_frictionloss, base.dof_frictionloss + value)
        case "torque_limit":
            np.testing.assert_array_equal(model.actuator_forcerange[:, 1], value)
        case "gravity":
            np.testing.assert_array_equal(model.opt.gravity, -base.opt.gravity)


def test_a_length_scale_on_a_link_drawn_by_meshes_is_refused_at_its_key(
        tmp_path: Path) -> None:
    # The scenario's validation refuses it, naming the key's line, not the Jaco's MJCF.
    path = tmp_path / "s.yaml"
    path.write_text("duration: 0.5\nplant:\n  builtin: jaco\n"
                    "  length_scale: [1, 1.1, 1, 1, 1, 1]\n")
    with pytest.raises(UserError) as info:
        load_scenario(path)
    assert str(info.value) == (f"{path}:4: plant.length_scale: the link of 'joint_2' is drawn "
                               "by meshes, which a length scale cannot resize (use 1 for it)")
    with pytest.raises(UserError, match=r"^--set plant.length_scale=1.1: the link of "
                                        r"'joint_1' is drawn by meshes"):
        load_scenario(path, ["plant.length_scale=1.1"])


def test_a_missing_mesh_file_is_one_line_naming_it(tmp_path: Path) -> None:
    (tmp_path / "arm.xml").write_text(
        '<mujoco><asset><mesh name="m" file="nope.stl"/></asset><worldbody><body>'
        '<joint name="j" type="hinge"/><geom type="mesh" mesh="m"/></body></worldbody>'
        '</mujoco>')
    path = scenario_file(tmp_path, "plant: {model: arm.xml}\ncontroller: {kind: pd, model: "
                                   "{kind: mujoco}}\nreference: {kind: constant, value: 0}\n")
    code, _, err = cli("run", str(path), "--out", str(tmp_path / "logs"))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "arm.xml: MJCF does not compile" in err and "nope.stl" in err
    assert not (tmp_path / "logs").exists()


def test_a_length_scale_of_a_nominal_jaco_drawn_by_meshes_is_one_line(tmp_path: Path) -> None:
    from fsmc_mj.core.dynamics import nominal_model

    nominal = {"kind": "mujoco", "length_scale": [1, 1, 1.1, 1, 1, 1]}
    # The plant's own file: refused at the scenario's key, before anything is built.
    path = scenario_file(tmp_path, "plant: {builtin: jaco}\n"
                         f"reference: {{kind: constant, value: {list(HOME)}}}\n"
                         "controller:\n  kind: pd\n  model:\n    kind: mujoco\n"
                         "    length_scale: [1, 1, 1.1, 1, 1, 1]\n")
    with pytest.raises(UserError) as err:
        load_scenario(path)
    assert str(err.value) == (f"{path}:9: controller.model.length_scale: the link of "
                              "'joint_3' is drawn by meshes, which a length scale cannot "
                              "resize (use 1 for it)")
    # Another file, named by mjcf: refused when the model is built, naming that file.
    mjcf = str(BUILTINS["jaco"].mjcf())
    scenario = load_scenario({**JACO, "controller": {"kind": "pd", "model": {
        **nominal, "mjcf": mjcf}}})
    with pytest.raises(UserError, match=r"jaco_arm.xml: controller.model.length_scale: the "
                                        r"link of 'joint_3' is drawn by meshes"):
        nominal_model(scenario.controller.model, scenario.nominal_mjcf)
