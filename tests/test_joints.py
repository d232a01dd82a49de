"""Arms of any joint count: the scenario schema, conditions, fault layer, plant checks and
variants, references and disturbances on the three-link chain of tests/models."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from pydantic import BaseModel

from fsmc_mj import simulate
from fsmc_mj.core.arm import arm_model, check_arm
from fsmc_mj.core.conditions import names, parse
from fsmc_mj.core.disturbances import make_disturbance
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.faults import ActuatorFaults, state_of
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.references import make_reference
from fsmc_mj.core.scenario import load_scenario
from fsmc_mj.sweep import load_sweep

TESTS = Path(__file__).resolve().parent
CHAIN = TESTS / "models" / "three_link.xml"
CHAIN_SCENARIO = TESTS / "scenarios" / "three_link.yaml"
JOINTS = "the plant has 3 joints (joint1, joint2, joint3)"


def chain(**sections) -> dict:
    """A three-link scenario as a mapping: PD with its MuJoCo model, a sinusoid."""
    doc = {"name": "chain", "duration": 0.5, "plant": {"model": str(CHAIN)},
           "reference": {"kind": "sinusoid", "amplitude": 0.3},
           "controller": {"kind": "pd", "model": {"kind": "mujoco"}}}
    doc.update(sections)
    return doc


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(f"name: s\nduration: 0.5\nplant:\n  model: {CHAIN}\n{text}")
    return path


def per_joint_fields(model: BaseModel, at: str = "") -> dict[str, tuple]:
    """Every tuple of floats in a validated section, by key path."""
    out: dict[str, tuple] = {}
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            out |= per_joint_fields(value, f"{at}{name}.")
        elif isinstance(value, tuple) and value and isinstance(value[0], float):
            out[at + name] = value
    return out


# ------------------------------------------------------------------------- schema


def test_scalars_and_defaults_broadcast_to_the_plant_s_joints():
    scenario = load_scenario(chain(controller={"kind": "fsmc", "C": 10.0,
                                               "model": {"kind": "mujoco"}},
                                   disturbance={"kind": "noise", "std": 0.1}))
    assert scenario.joint_names == ("joint1", "joint2", "joint3")
    fields = per_joint_fields(scenario)
    # Defaults (initial state, the plant's variants, the gains) and given scalars.
    assert {"initial.q", "plant.mass_scale", "controller.K", "controller.C",
            "controller.model.mass_scale", "disturbance.mean"} <= fields.keys()
    assert all(len(v) == 3 for v in fields.values()), fields
    assert scenario.controller.C == (10.0, 10.0, 10.0)


def test_a_list_of_the_wrong_length_is_one_located_line(tmp_path):
    path = write(tmp_path, "reference: {kind: sinusoid}\ncontroller:\n  kind: pd\n"
                           "  kp: [400, 400]\n  model: {kind: mujoco}\n")
    with pytest.raises(UserError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}:8: controller.kp: 2 values given, {JOINTS}"
    # The same from a mapping, and from --set.
    with pytest.raises(UserError, match=f"<scenario>: plant.joint_damping: 2 values given, "
                                        f"{JOINTS.replace('(', '.').replace(')', '.')}"):
        load_scenario(chain(plant={"model": str(CHAIN), "joint_damping": [1, 2]}))
    with pytest.raises(UserError) as err:
        load_scenario(CHAIN_SCENARIO, ["controller.kd=[1, 2, 3, 4]"])
    assert str(err.value) == f"--set controller.kd=[1, 2, 3, 4]: 4 values given, {JOINTS}"


def test_a_sweep_axis_of_the_wrong_length_is_one_located_line(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(f"base: {CHAIN_SCENARIO}\naxes:\n  - key: controller.kp\n"
                    "    values:\n      - [100, 100, 100]\n      - [100, 100]\n")
    with pytest.raises(UserError) as err:
        load_sweep(path)
    assert str(err.value) == (f"{path}:6: axes.0.values.1: controller.kp=[100, 100]: "
                              f"controller.kp: 2 values given, {JOINTS}")


def test_fault_joints_are_the_plant_s(tmp_path):
    assert load_scenario(CHAIN_SCENARIO).faults[0].joint_index == 2
    path = write(tmp_path, "reference: {kind: sinusoid}\ncontroller: {kind: pd, model: "
                           "{kind: mujoco}}\nfaults:\n  - {kind: float, joint: joint4}\n")
    with pytest.raises(UserError) as err:
        load_scenario(path)
    assert str(err.value) == (f"{path}:8: faults.0.joint: must be one of the plant's joints "
                              "(joint1, joint2, joint3), got 'joint4'")


@pytest.mark.parametrize(("sections", "key", "message"), [
    ({"controller": {"kind": "pd"}}, "controller.model.kind",
     f"paper (eq. 8) is the paper's two-joint arm, {JOINTS}: use kind mujoco"),
    ({"controller": {"kind": "smc", "model": {"kind": "paper"}}}, "controller.model.kind",
     "paper (eq. 8) is the paper's two-joint arm"),
    ({"controller": {"kind": "template_smc"}}, "controller.kind",
     f"template_smc needs eq. (8) of the paper's two-joint arm, {JOINTS}"),
    ({"reference": {"kind": "paper_sinusoid"}}, "reference.kind",
     f"paper_sinusoid is the paper's two-joint reference, {JOINTS}"),
])
def test_two_joint_sections_are_refused_on_three_joints(sections, key, message):
    with pytest.raises(UserError) as err:
        load_scenario(chain(**sections))
    assert err.value.key == key and message in str(err.value)
    assert "\n" not in str(err.value)


def test_an_mjcf_that_does_not_compile_is_one_line(tmp_path):
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><body/></mujoco>")
    with pytest.raises(UserError, match=r"bad\.xml: MJCF does not compile") as err:
        load_scenario({"name": "x", "duration": 1.0,
                       "plant": {"model": str(tmp_path / "bad.xml")}})
    assert "\n" not in str(err.value)


# --------------------------------------------------------------------- conditions


def test_conditions_read_every_joint_of_the_plant(tmp_path):
    assert names(3) == ("q1", "q2", "q3", "qdot1", "qdot2", "qdot3", "e1", "e2", "e3",
                        "tau1", "tau2", "tau3", "qm1", "qm2", "qm3", "qdotm1", "qdotm2",
                        "qdotm3", "t")
    state = state_of(0.5, [0.0, 0.1, 0.2], [1.0, 1.1, 1.2], [0.0, 0.0, -0.3],
                     [5.0, 6.0, 7.0], [0.5, 0.6, 0.7], [2.0, 2.1, 2.2])
    assert state == dict(zip(names(3), [0.0, 0.1, 0.2, 1.0, 1.1, 1.2, 0.0, 0.0, -0.3,
                                        5.0, 6.0, 7.0, 0.5, 0.6, 0.7, 2.0, 2.1, 2.2, 0.5],
                             strict=True))
    assert parse("abs(e3) > 0.2 and tau3 >= 7 and qm3 > 0.65", 3)(state)
    with pytest.raises(ValueError, match=r"unknown name 'q4' \(expected q1\.\.q3, "
                                         r"qdot1\.\.qdot3, e1\.\.e3, tau1\.\.tau3, "
                                         r"qm1\.\.qm3, qdotm1\.\.qdotm3 or t\)"):
        parse("q4 > 1", 3)
    with pytest.raises(ValueError, match="unknown name 'q3'"):
        parse("q3 > 1", 2)
    # In a scenario: against the plant's joints, located.
    body = ("reference: {kind: sinusoid}\ncontroller: {kind: pd, model: {kind: mujoco}}\n"
            "faults:\n  - kind: gain\n    joint: joint3\n    value: 0.5\n    when: ")
    assert load_scenario(write(tmp_path, body + "abs(q3) > 0.1\n")).faults[0].when
    with pytest.raises(UserError) as err:
        load_scenario(write(tmp_path, body + "qdot4 > 0.1\n"))
    assert str(err.value).startswith(f"{tmp_path / 's.yaml'}:11: faults.0.when: condition "
                                     "'qdot4 > 0.1': unknown name 'qdot4'")


# ------------------------------------------------------------------------- faults


@pytest.mark.parametrize(("fault", "expected"), [
    ({"kind": "gain", "value": 0.25}, 0.25 * 8.0),
    ({"kind": "offset", "value": -3.0}, 8.0 - 3.0),
    ({"kind": "mixed", "gain": 0.5, "offset": 1.0}, 0.5 * 8.0 + 1.0),
    ({"kind": "float"}, 0.0),
    ({"kind": "stuck", "value": 2.5}, 2.5),
    ({"kind": "saturation", "limit": 1.5}, 1.5),
])
def test_a_fault_on_joint3_changes_joint3_s_applied_torque_only(fault, expected):
    scenario = load_scenario(chain(faults=[{**fault, "joint": "joint3", "start": 0.1}]))
    model = build_model(scenario)
    data = mujoco.MjData(model)
    layer = ActuatorFaults(scenario.faults, model, scenario.seed)
    command = np.array([3.0, -4.0, 8.0])

    def applied(t: float) -> np.ndarray:
        layer.update(t, command, data.actuator_force, data.qpos)
        data.ctrl[:] = command
        mujoco.mj_forward(model, data)
        return data.actuator_force.copy()

    np.testing.assert_array_equal(applied(0.0), command)  # before the window
    np.testing.assert_allclose(applied(0.1), [3.0, -4.0, expected], rtol=0, atol=1e-12)


# ------------------------------------------------------------------------- plant


def _arm(body: str, actuators: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(
        f"<mujoco><worldbody>{body}</worldbody><actuator>{actuators}</actuator></mujoco>")


LINK = '<body name="b{i}"><joint name="j{i}" type="{kind}"/><geom size="0.1" mass="1"/>'


@pytest.mark.parametrize(("kinds", "actuators", "message"), [
    ("", "", "MJCF has no joints"),
    ("hinge ball", '<motor joint="j0"/><motor joint="j1"/>',
     "joint 'j1' is a ball joint: every joint of an arm must be a hinge or a slide"),
    ("hinge hinge", '<motor joint="j0"/>', "MJCF has 2 joints and 1 actuators"),
    ("hinge slide", '<motor name="m1" joint="j1"/><motor joint="j0"/>',
     "actuator 'm1' must drive joint 'j0'"),
    ("hinge slide", '<motor joint="j0"/><position name="p" joint="j1"/>',
     "actuator 'p' must be a <motor>"),
    ("hinge hinge", '<motor joint="j0"/><motor name="c" joint="j1" ctrlrange="-1 1"/>',
     "actuator 'c' has a ctrlrange: it would clamp the command before a fault's gain"),
    ("hinge hinge", '<motor joint="j0"/><motor name="g" joint="j1" gear="0"/>',
     "actuator 'g' has gear 0: it applies no torque"),
    ("hinge hinge", '<motor joint="j0"/><general name="k" joint="j1" gainprm="0"/>',
     "actuator 'k' has gain 0: it applies no torque"),
    ("hinge hinge", '<motor joint="j0"/><general name="a" joint="j1" dyntype="filter"/>',
     "actuator 'a' must be a <motor> .fixed gain, no bias, no activation dynamics."),
    ("hinge hinge", '<motor joint="j0"/><motor name="p" jointinparent="j1"/>',
     "actuator 'p' must be a joint transmission .joint=, driving joint 'j1'."),
])
def test_check_arm_names_the_joint_or_actuator_that_does_not_fit(kinds, actuators, message):
    links = kinds.split()
    body = "".join(LINK.format(i=i, kind=k) for i, k in enumerate(links)) + "</body>" * len(
        links) if links else '<body><geom size="0.1"/></body>'
    with pytest.raises(UserError, match=message) as err:
        check_arm(_arm(body, actuators), "arm.xml")
    assert str(err.value).startswith("arm.xml: ")


PAPER_ARM = TESTS.parent / "models" / "two_link.xml"


def _paper_arm(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    """The paper's arm with each (old, new) text edit, as arm.xml in ``tmp_path``."""
    text = PAPER_ARM.read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "arm.xml"
    path.write_text(text)
    return path


#: The edit that takes the paper's arm's motors away: `arm_model` adds them.
NO_MOTORS = ('<motor name="joint1_motor" joint="joint1"/>\n'
             '    <motor name="joint2_motor" joint="joint2"/>', "")


@pytest.mark.parametrize(("edit", "message"), [
    (('integrator="RK4"/>', 'integrator="RK4"><flag actuation="disable"/></option>'),
     "MJCF disables actuation .option flag actuation='disable'.: its motors would apply no "
     "torque"),
    (('integrator="RK4"', 'integrator="RK4" actuatorgroupdisable="0"'),
     "actuator 'joint1_motor' is in group 0, which option actuatorgroupdisable disables"),
    (('<joint name="joint2"/>', '<joint name="joint2" actuatorfrcrange="-40 40"/>'),
     "joint 'joint2' has an actuatorfrcrange: it would cap the applied torque .limit it with "
     "the actuator's forcerange, or plant.torque_limit."),
])
def test_an_arm_whose_motors_would_be_disabled_or_capped_is_refused(tmp_path, edit, message):
    path = _paper_arm(tmp_path, edit)
    with pytest.raises(UserError, match=f"^{path}: {message}"):
        arm_model(path)
    # A group other than the disabled ones drives the arm.
    arm_model(_paper_arm(tmp_path, ('integrator="RK4"', 'integrator="RK4" '
                                    'actuatorgroupdisable="3"')))


def test_an_unnamed_joint_of_a_file_without_motors_is_one_line(tmp_path):
    path = _paper_arm(tmp_path, NO_MOTORS, ('<joint name="joint2"/>', "<joint/>"))
    with pytest.raises(UserError, match=f"^{path}: MJCF joint 1 has no name"):
        arm_model(path)


def test_added_motors_take_no_default_actuator_values_of_the_file(tmp_path):
    path = _paper_arm(tmp_path, NO_MOTORS, (
        '<motor gear="1" ctrllimited="false" forcelimited="false"/>',
        '<general gear="3" forcerange="-5 5" forcelimited="true" ctrlrange="-1 1" '
        'ctrllimited="true" actlimited="true" actrange="0 1" gainprm="2" group="4"/>'))
    model = arm_model(path).model
    np.testing.assert_array_equal(model.actuator_gear, [[1, 0, 0, 0, 0, 0]] * 2)
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], [1, 1])
    np.testing.assert_array_equal(model.actuator_group, [0, 0])
    for limited in ("ctrllimited", "forcelimited", "actlimited"):
        assert not getattr(model, f"actuator_{limited}").any(), limited
    limited = arm_model(path, (7.0, 8.0)).model
    np.testing.assert_array_equal(limited.actuator_forcerange, [[-7, 7], [-8, 8]])
    assert limited.actuator_forcelimited.all()


def test_check_arm_takes_n_hinge_or_slide_joints():
    body = "".join(LINK.format(i=i, kind=k) for i, k in enumerate(["slide", "hinge", "hinge",
                                                                   "slide"])) + "</body>" * 4
    check_arm(_arm(body, "".join(f'<motor joint="j{i}"/>' for i in range(4))), "arm.xml")
    check_arm(mujoco.MjModel.from_xml_path(str(CHAIN)), str(CHAIN))


def test_variants_act_on_each_joint_of_the_chain():
    base = build_model(load_scenario(chain()))
    plant = {"model": str(CHAIN), "mass_scale": [1.0, 1.0, 2.0], "joint_damping": [0, 0.5, 0],
             "torque_limit": [10, 20, 30]}
    model = build_model(load_scenario(chain(plant=plant)))
    np.testing.assert_allclose(model.body_mass[1:4], base.body_mass[1:4] * [1, 1, 2])
    np.testing.assert_allclose(model.dof_damping, base.dof_damping + np.array([0, 0.5, 0]))
    np.testing.assert_array_equal(model.actuator_forcerange, [[-10, 10], [-20, 20], [-30, 30]])


# --------------------------------------------------------- references, disturbances


def test_references_and_disturbances_have_one_value_per_joint():
    scenario = load_scenario(chain(disturbance={"kind": "noise", "std": [0.1, 0.2, 0.3]}))
    assert [x.shape for x in make_reference(scenario.reference)(0.3)] == [(3,)] * 3
    step = load_scenario(chain(reference={"kind": "step", "final": [1, 2, 3]})).reference
    assert [x.shape for x in make_reference(step)(0.3)] == [(3,)] * 3
    assert make_disturbance(scenario.disturbance, scenario.seed)(0.0).shape == (3,)
    wave = load_scenario(chain(disturbance={"kind": "sinusoid", "amplitude": 1.0})).disturbance
    assert make_disturbance(wave)(0.1).shape == (3,)
    assert make_disturbance(load_scenario(chain()).disturbance)(0.0).shape == (3,)


# --------------------------------------------------------------------- end to end


def test_the_three_link_chain_runs_under_pd_with_its_joint3_fault():
    result = simulate(load_scenario(CHAIN_SCENARIO))
    assert result.status == "ok"
    last = result.t >= result.t[-1] - 1.0
    error = np.abs(result.q_ref - result.q)[last].max(axis=0)
    # Healthy joints track to under 0.06 rad; joint 3 at half its torque lags.
    assert error[:2].max() < 0.06 and error[2] > error[:2].max()
    faulty = result.t >= 1.0 - 1e-9
    np.testing.assert_array_equal(result.fault_gain[:, 2], np.where(faulty, 0.5, 1.0))
    np.testing.assert_array_equal(result.fault_gain[:, :2], 1.0)


@pytest.mark.parametrize(("kind", "duration", "bound"), [("smc", 5.0, 0.05),
                                                         ("fsmc", 2.0, 0.01)])
def test_smc_and_fsmc_track_the_chain_with_its_mujoco_model(kind, duration, bound):
    # The paper's SMC gains (λ = 1) converge slowly from the start's velocity error.
    scenario = load_scenario(CHAIN_SCENARIO, [f"controller={{kind: {kind}, model: "
                                              "{kind: mujoco}}", "faults=[]",
                                              f"duration={duration}"])
    result = simulate(scenario)
    assert result.status == "ok"
    last = result.t >= result.t[-1] - 1.0
    assert np.abs(result.q_ref - result.q)[last].max() < bound


def test_a_model_reading_of_the_joint3_fault_acts_on_row_3_of_the_nominal_model():
    # PD is computed-torque: ρ in row 3 of M0, B0, G0 scales the command of joint 3 by ρ,
    # which the applied reading does to the applied torque (docs/faults.md).
    applied = simulate(load_scenario(CHAIN_SCENARIO))
    model = simulate(load_scenario(CHAIN_SCENARIO, ["faults.0.rho_on=model"]))
    np.testing.assert_array_equal(model.fault_gain, 1.0)
    np.testing.assert_allclose(model.q, applied.q, rtol=0, atol=1e-9)
    late = model.t >= 1.0
    np.testing.assert_allclose(model.tau_cmd[late, 2], applied.tau_cmd[late, 2] * 0.5,
                               rtol=1e-9, atol=1e-9)
