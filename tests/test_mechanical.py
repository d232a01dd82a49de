"""Mechanical faults, which act on the joint rather than on the command: a lock holds the
joint at its onset angle and releases it, friction raises the joint's damping and
friction loss (each against its equation); the model's own values come back outside the
window; simulate, the batched engine and the environment agree bit for bit."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from fsmc_mj import UserError, build_model, load_scenario, simulate
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.faults import (
    JOINT_FIELDS,
    LOCK_SOLIMP,
    LOCK_STEPS,
    MODEL_FIELDS,
    ActuatorFaults,
    label,
)
from fsmc_mj.core.result import RunResult
from tests.conftest import SCENARIOS, base_scenario
from tests.test_period import CGF, SEEN, SHORT, episode

JACO = SCENARIOS / "jaco" / "healthy.yaml"
#: How closely a lock holds its joint (docs/faults.md "Mechanical faults"): within a
#: moving joint's stopping distance at onset, and far closer once it stopped.
STOP_TOL, HOLD_TOL = 5e-3, 1e-4
#: When a stopped joint is held: this long after onset (ten limit time constants).
SETTLED = 0.02


def _lock_run(path: Path, joint: str, duration: float, *extra: str
              ) -> tuple[RunResult, RunResult]:
    """A run with ``joint`` locked in [1, 2) s, and the healthy run."""
    runs = (simulate(load_scenario(path, [
        f"faults=[{faults}]", f"duration={duration}", "metrics.steady_state_from=0.5",
        *extra])) for faults in (f"{{joint: {joint}, kind: lock, start: 1.0, end: 2.0}}", ""))
    return next(runs), next(runs)


def _held(r: RunResult, j: int) -> tuple[np.ndarray, float, np.ndarray]:
    """(window mask, onset angle, |q - q_on| in the window) of the first fault on joint j."""
    on = r.fault_active[:, 0]
    q_on = r.q[int(np.argmax(on)), j]
    return on, q_on, np.abs(r.q[on, j] - q_on)


def test_a_lock_holds_the_paper_arm_s_joint_and_releases_it() -> None:
    r, healthy = _lock_run(CGF, "joint2", 3.0, "controller.kind=pd")
    t = r.t
    on, q_on, drift = _held(r, 1)
    np.testing.assert_array_equal(on, (t >= 1.0 - 1e-9) & (t < 2.0 - 1e-9))
    assert abs(r.qdot[int(np.argmax(on)), 1]) > 1.0  # it was moving at onset
    assert drift.max() < STOP_TOL
    assert drift[t[on] >= 1.0 + SETTLED].max() < HOLD_TOL
    # The controller pushes against it all the while (the reference moves on).
    assert np.abs(r.e[on, 1]).max() > 0.5 and np.abs(r.tau_applied[on, 1]).max() > 50.0
    # The other joint keeps moving.
    assert np.ptp(r.q[on, 0]) > 1.0
    # Released: the joint moves again and the controller recovers its healthy tracking.
    after = t >= 2.0
    assert np.abs(r.q[after, 1] - q_on).max() > 0.2
    late = t >= 2.5
    assert np.abs(r.e[late]).max() < 2 * np.abs(healthy.e[late]).max() + 1e-4
    # What the actuator did is recorded unchanged: the lock is not an actuator fault.
    np.testing.assert_array_equal(r.fault_gain, 1.0)
    np.testing.assert_array_equal(r.fault_offset, 0.0)
    np.testing.assert_array_equal(r.tau_applied, r.tau_cmd)


def test_a_lock_holds_a_jaco_joint_while_the_others_track() -> None:
    r, healthy = _lock_run(JACO, "joint_5", 4.0)  # its FSMC
    t = r.t
    on, q_on, drift = _held(r, 4)
    assert drift.max() < STOP_TOL
    assert drift[t[on] >= 1.0 + SETTLED].max() < HOLD_TOL
    assert np.abs(r.e[on, 4]).max() > 0.3  # the reference went on without it
    others = [0, 1, 2, 3, 5]
    assert np.abs(r.e[on][:, others]).max() < 1.5 * np.abs(healthy.e[on][:, others]).max()
    after = t >= 2.0
    assert np.abs(r.q[after, 4] - q_on).max() > 0.01
    late = t >= 3.5
    assert np.abs(r.e[late, 4]).max() < 1.5 * np.abs(healthy.e[late, 4]).max()


def test_the_joint_s_own_range_and_parameters_come_back_at_release() -> None:
    sc = load_scenario(JACO, [
        "faults=[{joint: joint_2, kind: lock, start: 0.1, end: 0.2}, "
        "{joint: joint_4, kind: friction, damping: 0.5, frictionloss: 0.2, start: 0.1, "
        "end: 0.2}]", "duration=0.3", "metrics.steady_state_from=0.1"])
    model = build_model(sc)
    layer = ActuatorFaults(sc.faults, model, sc.seed)  # healthy actuators written
    own = {name: getattr(model, name).copy() for name in MODEL_FIELDS}
    assert model.jnt_limited[1] and own["jnt_range"][1, 0] < own["jnt_range"][1, 1]
    zero, q = np.zeros(6), np.linspace(0.5, 1.0, 6)
    layer.update(0.0, zero, zero, q)
    layer.update(0.1, zero, zero, q)
    np.testing.assert_array_equal(model.jnt_range[1], [q[1], q[1]])
    assert model.jnt_solref[1, 0] == 2 * sc.timestep
    assert model.dof_damping[3] == own["dof_damping"][3] + 0.5
    assert model.dof_frictionloss[3] == own["dof_frictionloss"][3] + 0.2
    layer.update(0.15, zero, zero, q + 1.0)  # the held angle is the onset's
    np.testing.assert_array_equal(model.jnt_range[1], [q[1], q[1]])
    layer.update(0.2, zero, zero, q)
    for name, values in own.items():
        np.testing.assert_array_equal(getattr(model, name), values, err_msg=name)


def test_a_lock_on_an_unlimited_joint_is_released_unlimited() -> None:
    sc = load_scenario(CGF, [*SHORT, "faults=[{joint: joint1, kind: lock, start: 0.1, "
                                     "end: 0.2}]"])
    model = build_model(sc)
    assert not model.jnt_limited.any()
    layer = ActuatorFaults(sc.faults, model, sc.seed)
    zero = np.zeros(2)
    layer.update(0.1, zero, zero, np.array([0.3, 0.0]))
    np.testing.assert_array_equal(model.jnt_limited, [1, 0])
    layer.update(0.2, zero, zero, zero)
    assert not model.jnt_limited.any()


def test_default_runs_leave_the_joints_alone() -> None:
    sc = load_scenario(CGF, SHORT)  # gain faults only
    model = build_model(sc)
    own = {name: getattr(model, name).copy() for name in JOINT_FIELDS}
    layer = ActuatorFaults(sc.faults, model, sc.seed)
    assert not layer.mechanical
    layer.update(0.0, np.ones(2), np.zeros(2), np.ones(2))
    for name, values in own.items():
        np.testing.assert_array_equal(getattr(model, name), values, err_msg=name)


# ------------------------------------------------------------------------- friction

#: One hinge about the vertical (gravity exerts no torque on it): a rotor of inertia
#: I = 0.01 + 1 · 0.5² = 0.26 kg·m² about its axis, with its own damping d0 = 0.3.
ROTOR = """<mujoco model="rotor">
  <option gravity="0 0 -9.81" timestep="0.001" integrator="RK4"/>
  <worldbody>
    <body name="link">
      <joint name="joint1" type="hinge" axis="0 0 1" damping="0.3"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
  <actuator><motor name="motor1" joint="joint1"/></actuator>
</mujoco>
"""
INERTIA, D0 = 0.26, 0.3


def _rotor(tmp_path: Path, faults: list[dict], qdot0: float, duration: float,
           mjcf: str = ROTOR) -> RunResult:
    path = tmp_path / "rotor.xml"
    path.write_text(mjcf)
    return simulate(load_scenario(base_scenario(
        duration=duration, plant={"model": str(path)},
        initial={"q": [0.0], "qdot": [qdot0]},
        reference={"kind": "constant", "value": 0.0},
        controller={"kind": "pd", "model": {"kind": "mujoco"}},
        metrics={"steady_state_from": 0.1}, faults=faults)))


def test_friction_damping_decays_the_speed_as_its_equation(tmp_path: Path) -> None:
    # The motor floats: I q̈ = −(d0 + Δd) q̇, q̇ = q̇(t0) exp(−(d0 + Δd)(t − t0)/I).
    r = _rotor(tmp_path, [{"joint": "joint1", "kind": "float"},
                          {"joint": "joint1", "kind": "friction", "damping": 0.5,
                           "start": 0.5, "end": 1.0}], 2.0, 1.5)
    t = r.t
    # The rate of the step that ends at t (it began inside the window).
    rate = (D0 + 0.5 * ((t > 0.5 + 1e-9) & (t < 1.0 + 1e-9))) / INERTIA
    expected = 2.0 * np.exp(-np.concatenate([[0.0], np.cumsum(rate[1:]) * 0.001]))
    np.testing.assert_allclose(r.qdot[:, 0], expected, rtol=1e-9)
    np.testing.assert_array_equal(r.fault_active[:, 1], (t >= 0.5 - 1e-9) & (t < 1.0 - 1e-9))


@pytest.mark.parametrize("torque", [0.5, 0.95])
def test_friction_loss_holds_a_joint_at_rest_against_a_smaller_torque(tmp_path: Path,
                                                                      torque: float) -> None:
    r = _rotor(tmp_path, [{"joint": "joint1", "kind": "stuck", "value": torque},
                          {"joint": "joint1", "kind": "friction", "frictionloss": 1.0}],
               0.0, 1.0)
    np.testing.assert_array_equal(r.tau_applied[:, 0], torque)
    # MuJoCo's friction loss is a soft constraint: below the loss the joint creeps at
    # the speed where its force R⁻¹ b q̇ and the damping balance τ, q̇ = τ c/(1 + d0 c),
    # c = R/b, R = (1 − i)/(i I), b = 2/(i_max tc) (MuJoCo's default impedance i = 0.9,
    # i_max = 0.95, time constant tc = 0.02 s): 4e-3 rad/s per N·m here, where it would
    # be 1.1 rad/s after 1 s without the loss.
    c = (1 - 0.9) / (0.9 * INERTIA) * 0.95 * 0.02 / 2
    creep = torque * c / (1 + D0 * c)
    np.testing.assert_allclose(r.qdot[500:, 0], creep, rtol=1e-4)
    assert np.abs(r.q[:, 0]).max() < 1.1 * creep


def test_friction_loss_lets_a_larger_torque_through_less_the_loss(tmp_path: Path) -> None:
    # Sliding: I q̈ = τ − f − d0 q̇, q̇ = (τ − f)/d0 · (1 − exp(−d0 t/I)).
    torque, loss = 2.0, 1.0
    r = _rotor(tmp_path, [{"joint": "joint1", "kind": "stuck", "value": torque},
                          {"joint": "joint1", "kind": "friction", "frictionloss": loss}],
               0.0, 1.0)
    expected = (torque - loss) / D0 * (1.0 - np.exp(-D0 * r.t / INERTIA))
    np.testing.assert_allclose(r.qdot[:, 0], expected, rtol=0, atol=2e-3)
    assert r.q[-1, 0] > 1.0


# ------------------------------------------------------------------------- engines

MECHANICAL = {
    "lock": "{joint: joint2, kind: lock, start: 0.1, end: 0.2}",
    "friction": "{joint: joint1, kind: friction, damping: 5.0, frictionloss: 20.0, "
                "start: 0.05, end: 0.25}",
    "intermittent lock": "{joint: joint1, kind: intermittent, period: 0.1, duty: 0.4, "
                         "fault: {kind: lock}}",
    "intermittent friction": "{joint: joint2, kind: intermittent, windows: [[0.05, 0.1], "
                             "[0.15, 0.25]], fault: {kind: friction, damping: 3.0}}",
    "lock when": "{joint: joint1, kind: lock, when: 'qdot1 < -1.0', latch: true}",
}


@pytest.mark.parametrize("fault", MECHANICAL)
def test_simulate_batch_and_environment_agree_bit_for_bit(fault: str) -> None:
    sc = load_scenario(CGF, [*SHORT, f"faults=[{MECHANICAL[fault]}]"])
    alone = simulate(sc)
    assert alone.status == "ok" and alone.fault_active.any() and not alone.fault_active.all()
    # It changes the motion (the other engines must reproduce a real effect).
    assert not np.array_equal(alone.q, simulate(load_scenario(CGF, [*SHORT, "faults=[]"])).q)
    other = load_scenario(CGF, [*SHORT, "controller.kind=pd", "controller.kp=300.0"])
    batched, healthy = simulate_batch([sc, other])
    assert batched.equal_arrays(alone) and batched.metrics == alone.metrics
    assert healthy.equal_arrays(simulate(other))  # its own model was not touched
    seen, end = episode(sc)
    assert end == (alone.status, alone.status_time, alone.status_reason)
    for name in SEEN:
        np.testing.assert_array_equal(getattr(seen, name), getattr(alone, name), err_msg=name)


def test_an_environment_episode_starts_with_the_joints_as_built() -> None:
    # The lock is still on when the first episode ends: the second starts unlocked.
    sc = load_scenario(CGF, [*SHORT, "faults=[{joint: joint1, kind: lock, start: 0.2}]"])
    from fsmc_mj.env import make_env

    env = make_env(sc)
    model = env.physics.model.ptr
    built = {name: getattr(model, name).copy() for name in JOINT_FIELDS}
    starts = []
    for _ in range(2):
        step = env.reset()
        starts.append({name: getattr(model, name).copy() for name in MODEL_FIELDS})
        while not step.last():
            step = env.step(np.zeros(2))
        assert model.jnt_limited[0]
    for name, values in starts[0].items():
        np.testing.assert_array_equal(starts[1][name], values, err_msg=name)
        if name in built:
            np.testing.assert_array_equal(values, built[name], err_msg=name)


def test_an_intermittent_lock_holds_a_new_angle_at_each_on_phase() -> None:
    r = simulate(load_scenario(CGF, [*SHORT, "faults=[" + MECHANICAL["intermittent lock"]
                                     + "]"]))
    on = r.fault_active[:, 0]
    starts = np.flatnonzero(on & ~np.roll(on, 1))
    assert len(starts) == 3
    held = []
    for k in starts:
        stop = k + int(np.argmin(on[k:])) if not on[k:].all() else len(on)
        held.append(r.q[k, 0])
        assert np.abs(r.q[k:stop, 0] - r.q[k, 0]).max() < STOP_TOL
    assert np.ptp(held) > 0.01  # each on-phase holds where that phase found the joint


def test_labels_name_the_mechanical_kinds() -> None:
    sc = load_scenario(base_scenario(faults=[
        {"joint": "joint1", "kind": "lock", "start": 1.0, "end": 2.0},
        {"joint": "joint2", "kind": "friction", "damping": 0.5, "frictionloss": 0.2,
         "start": 1.0}]))
    assert [label(i, f) for i, f in enumerate(sc.faults)] == [
        "0: lock joint1 [1, 2) s", "1: friction joint2 [1, ∞) s"]


def test_a_lock_yields_to_a_steady_torque_as_its_soft_constraint(tmp_path: Path) -> None:
    # At rest against τ, the limit's force k r / R balances it: r = τ R / k with
    # R = (1 − i)/(i I), k = i/(i_max² tc²), i = i_max = 0.99 (LOCK_SOLIMP) and
    # tc = LOCK_STEPS · h, so r = τ (1 − i) tc² / I: the holding accuracy of
    # docs/faults.md.
    torque = 5.0
    r = _rotor(tmp_path, [{"joint": "joint1", "kind": "stuck", "value": torque},
                          {"joint": "joint1", "kind": "lock", "start": 0.1}], 0.0, 0.6)
    on = r.fault_active[:, 1]
    q_on = r.q[int(np.argmax(on)), 0]
    i, tc = LOCK_SOLIMP[0], LOCK_STEPS * 0.001
    assert LOCK_SOLIMP[1] == i
    offset = torque * (1 - i) * tc**2 / INERTIA
    np.testing.assert_allclose(r.q[r.t >= 0.3, 0] - q_on, offset, rtol=1e-3)
    assert abs(r.qdot[int(np.argmax(on)), 0]) > 1.0  # stopped from a moving start


@pytest.mark.parametrize(("flag", "fault", "said"), [
    ("limit", {"kind": "lock"}, "faults.0.kind: a lock fault acts through MuJoCo's joint "
     "limits, which the MJCF disables (option flag limit='disable')"),
    ("constraint", {"kind": "friction", "frictionloss": 1.0}, "MuJoCo's friction loss"),
    ("damper", {"kind": "intermittent", "period": 0.1, "duty": 0.5,
                "fault": {"kind": "friction", "damping": 1.0}}, "MuJoCo's joint damping"),
])
def test_a_mechanical_fault_the_mjcf_disables_is_refused(tmp_path: Path, flag: str,
                                                         fault: dict, said: str) -> None:
    mjcf = ROTOR.replace('integrator="RK4"/>',
                         f'integrator="RK4"><flag {flag}="disable"/></option>')
    with pytest.raises(UserError, match=re.escape(said)):
        _rotor(tmp_path, [{"joint": "joint1", **fault}], 0.0, 0.2, mjcf)
    # The same flag with friction it does not void, or with no mechanical fault, runs.
    _rotor(tmp_path, [{"joint": "joint1", "kind": "friction", "damping": 1.0}]
           if flag != "damper" else [], 0.0, 0.2, mjcf)
