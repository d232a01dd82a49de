"""Plants by name (``plant.builtin``) and the Kinova Jaco arm dm_control ships: its MJCF
has no actuators, so a torque motor per joint is added (`fsmc_mj.core.arm.with_motors`)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from fsmc_mj import UserError, load_scenario
from fsmc_mj.core.arm import BUILTINS, default_model_path, file_joints
from fsmc_mj.core.plant import build_plant

JACO_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
JACO = {"name": "jaco", "duration": 0.1, "plant": {"builtin": "jaco"},
        "reference": {"kind": "constant", "value": list(BUILTINS["jaco"].home or ())},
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


def test_plant_variants_apply_to_a_model_with_added_motors() -> None:
    plain = build_plant(load_scenario(JACO))[0]
    damped = build_plant(load_scenario(JACO, ["plant.joint_damping=0.5"]))[0]
    assert damped.nu == 6
    np.testing.assert_allclose(damped.dof_damping, plain.dof_damping + 0.5)


def test_file_joints_of_the_jaco_check_its_added_motors() -> None:
    assert file_joints(BUILTINS["jaco"].mjcf()) == JACO_JOINTS
