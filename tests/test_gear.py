"""Actuators with a gear and a gain other than 1: commands, faults, limits and the logged
applied torque are joint torques, so a geared arm moves as the same arm with plain motors."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from fsmc_mj import simulate
from fsmc_mj.core.arm import check_arm
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.scenario import load_scenario
from tests.test_period import SEEN, episode

CHAIN = Path(__file__).resolve().parent / "models" / "three_link.xml"
#: Gear and gain of each joint's actuator in the geared copy of the chain: a reduction,
#: a fraction and a reversed motor, each with a gain other than 1.
GEARED = (("100", "0.02"), ("0.5", "3"), ("-4", "1.5"))
PLAIN = '<motor name="joint{i}_motor" joint="joint{i}"/>'


def geared_chain(tmp_path: Path) -> Path:
    """tests/models/three_link.xml with `GEARED` actuators (``general``: fixed gain, no
    bias, no dynamics); the rest of the file as it is."""
    text = CHAIN.read_text()
    for i, (gear, gain) in enumerate(GEARED, start=1):
        plain = PLAIN.format(i=i)
        assert plain in text
        text = text.replace(plain, f'<general name="joint{i}_motor" joint="joint{i}" '
                                   f'gear="{gear}" gainprm="{gain}"/>')
    path = tmp_path / "geared.xml"
    path.write_text(text)
    return path


def scenario(model: Path, **sections):
    doc = {"name": "gear", "duration": 1.0, "plant": {"model": str(model)},
           "reference": {"kind": "sinusoid", "amplitude": [0.5, 0.4, 0.3]},
           "controller": {"kind": "pd", "kp": 400.0, "kd": 40.0,
                          "model": {"kind": "mujoco"}}}
    doc.update(sections)
    return load_scenario(doc)


FAULTS = [
    {"kind": "gain", "joint": "joint1", "value": 0.4, "start": 0.2},
    {"kind": "offset", "joint": "joint2", "value": -3.0, "start": 0.3, "end": 0.6},
    {"kind": "offset", "joint": "joint1", "value": 2.0, "offset_on": "command", "start": 0.5},
    {"kind": "stuck", "joint": "joint3", "start": 0.4, "end": 0.7},
    {"kind": "saturation", "joint": "joint2", "limit": 5.0, "start": 0.6},
    {"kind": "delay", "joint": "joint3", "value": 0.01, "start": 0.75},
    {"kind": "drift", "joint": "joint1", "rate": 4.0, "start": 0.8},
]


@pytest.mark.parametrize("faults", [[], FAULTS], ids=["healthy", "faults"])
def test_a_geared_arm_moves_as_the_same_arm_with_plain_motors(tmp_path, faults):
    plain = simulate(scenario(CHAIN, faults=faults))
    geared = simulate(scenario(geared_chain(tmp_path), faults=faults))
    assert plain.status == geared.status == "ok"
    # ctrl = u / (gear · gain) and back: a rounding of each torque, nothing more.
    for name in ("tau_applied", "q", "qdot", "tau_cmd", "fault_offset", "fault_gain"):
        np.testing.assert_allclose(getattr(geared, name), getattr(plain, name),
                                   rtol=1e-9, atol=1e-9, err_msg=name)
    if faults:  # the faults act: the applied torque is not the command
        assert np.abs(plain.tau_applied - plain.tau_cmd).max() > 1.0


def test_the_logged_applied_torque_is_the_joint_torque_not_the_actuator_force(tmp_path):
    geared = simulate(scenario(geared_chain(tmp_path), duration=0.2))
    model = build_model(scenario(geared_chain(tmp_path)))
    data = mujoco.MjData(model)
    data.ctrl[:] = 1.0
    mujoco.mj_forward(model, data)
    gear_gain = np.array([float(a) * float(b) for a, b in GEARED])
    np.testing.assert_allclose(data.qfrc_actuator, gear_gain, rtol=1e-15)
    # Healthy: what the joint got is what the controller asked for.
    np.testing.assert_allclose(geared.tau_applied, geared.tau_cmd, rtol=1e-12, atol=1e-12)


def test_torque_limit_bounds_the_joint_torque_of_a_geared_arm(tmp_path):
    limit = [20.0, 15.0, 10.0]
    sc = scenario(geared_chain(tmp_path), duration=0.3, plant={
        "model": str(geared_chain(tmp_path)), "torque_limit": limit},
        controller={"kind": "pd", "kp": 5000.0, "kd": 40.0,
                    "model": {"kind": "mujoco"}})
    model = build_model(sc)
    gears = np.abs([float(g) for g, _ in GEARED])
    np.testing.assert_allclose(model.actuator_forcerange[:, 1], np.array(limit) / gears)
    run = simulate(sc)
    peak = np.abs(run.tau_applied).max(axis=0)
    np.testing.assert_allclose(peak, limit, rtol=1e-12)  # reached, not exceeded
    assert (np.abs(run.tau_cmd).max(axis=0) > limit).all()


def test_a_saturation_fault_limits_the_joint_torque_of_a_geared_arm(tmp_path):
    faults = [{"kind": "saturation", "joint": j, "limit": 2.0, "start": 0.0}
              for j in ("joint1", "joint2", "joint3")]
    run = simulate(scenario(geared_chain(tmp_path), duration=0.3, faults=faults))
    np.testing.assert_allclose(np.abs(run.tau_applied).max(axis=0), 2.0, rtol=1e-12)


def test_actuator_gravity_compensation_is_refused():
    text = CHAIN.read_text().replace('<joint name="joint2"',
                                     '<joint name="joint2" actuatorgravcomp="true"')
    text = text.replace('<body name="link2"', '<body name="link2" gravcomp="1"')
    model = mujoco.MjModel.from_xml_string(text)
    with pytest.raises(UserError, match="joint 'joint2' has actuatorgravcomp"):
        check_arm(model, "arm.xml")


def test_the_batched_engine_and_the_environment_give_a_geared_arm_s_run_bit_for_bit(
        tmp_path):
    sc = scenario(geared_chain(tmp_path), duration=0.5, faults=FAULTS[:4])
    alone = simulate(sc)
    (batched,) = simulate_batch([sc])
    assert batched.equal_arrays(alone)
    seen, end = episode(sc)
    assert end == (alone.status, alone.status_time, alone.status_reason)
    for name in SEEN:
        np.testing.assert_array_equal(getattr(seen, name), getattr(alone, name), err_msg=name)
