"""The controllers' nominal model as an interface: eq. (8) and a MuJoCo model of its own."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core import model as eq8
from fsmc_mj.core.arm import default_model_path
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.controllers import PD, make_controller
from fsmc_mj.core.dynamics import (
    PAPER_DYNAMICS,
    DynamicsModel,
    MujocoDynamics,
    PaperDynamics,
    nominal_model,
)
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.faults import with_model_faults
from fsmc_mj.core.references import ReferenceSample
from fsmc_mj.core.scenario import MujocoNominalModel
from fsmc_mj.core.sim import prepare
from tests.conftest import base_scenario

CHAIN = Path(__file__).parent / "models" / "three_link.xml"


def _mujoco(gravity: str = "eq7", **scales) -> MujocoDynamics:
    cfg = MujocoNominalModel(kind="mujoco", gravity=gravity, **scales)
    return nominal_model(cfg, default_model_path())


def _states(rng, count, n=2):
    return rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-10.0, 10.0, (count, n))


@pytest.mark.parametrize("gravity", ["eq7", "template"])
def test_mujoco_model_of_the_paper_arm_equals_eq8_at_1000_states(gravity):
    q, qdot = _states(np.random.default_rng(3), 1000)
    paper = PaperDynamics(eq8.ModelParams(gravity=gravity))
    mj = _mujoco(gravity)
    assert np.abs(mj.mass_matrix(q) - paper.mass_matrix(q)).max() < 1e-10
    assert np.abs(mj.bias(q, qdot) - paper.bias(q, qdot)).max() < 1e-10
    assert np.abs(mj.passive(q, qdot)).max() == 0.0  # two_link.xml has no damping
    # The conventions differ (the check can fail): gravity's sign flips b at rest.
    other = PaperDynamics(eq8.ModelParams(gravity="eq7" if gravity == "template" else "template"))
    assert np.abs(mj.bias(q, 0 * qdot) - other.bias(q, 0 * qdot)).max() > 100.0


def test_paper_dynamics_computed_torque_is_eq8_bit_for_bit():
    q, qdot = _states(np.random.default_rng(4), 50)
    accel = np.random.default_rng(5).normal(size=(50, 2))
    p = eq8.ModelParams(q01=7.0, actuator_gain=(0.5, 1.5))
    model = PaperDynamics(p)
    assert np.array_equal(model.computed_torque(q, qdot, accel),
                          eq8.computed_torque(q, qdot, accel, p))
    assert np.allclose(model.bias(q, qdot),
                       (eq8.coriolis_matrix(q, qdot, p) @ qdot[..., None])[..., 0]
                       + eq8.gravity(q, p), rtol=1e-14, atol=0.0)
    assert model.with_actuator_gain((1.0, 1.0)) == PaperDynamics(
        eq8.ModelParams(q01=7.0))


def test_coriolis_transposed_of_eq8_is_b_transposed_times_qdot():
    q, qdot = _states(np.random.default_rng(8), 500)
    p = eq8.ModelParams(q02=7.5, actuator_gain=(0.5, 1.5))
    paper = PaperDynamics(p)
    b_t = np.swapaxes(eq8.coriolis_matrix(q, qdot, eq8.ModelParams(q02=7.5)), -1, -2)
    expected = np.array([0.5, 1.5]) * (b_t @ qdot[..., None])[..., 0]
    np.testing.assert_allclose(paper.coriolis_transposed(q, qdot), expected,
                               rtol=1e-12, atol=1e-10)
    # The generic central difference of M agrees with the closed form.
    generic = DynamicsModel.coriolis_transposed(paper, q, qdot)
    assert np.abs(generic - expected).max() < 1e-7 * np.abs(expected).max()
    assert np.abs(_mujoco().coriolis_transposed(q, qdot)
                  - PAPER_DYNAMICS.coriolis_transposed(q, qdot)).max() < 1e-6


def test_coriolis_transposed_of_a_mujoco_chain_closes_mdot_equals_c_plus_ct():
    """On the three-link chain: Ṁ q̇ (a difference of M along q̇) − C q̇ (MuJoCo's
    Newton–Euler bias less gravity) = Cᵀ q̇ (a difference of M along each q_k)."""
    model = MujocoDynamics(mujoco.MjModel.from_xml_path(str(CHAIN)))
    q, qdot = _states(np.random.default_rng(9), 50, 3)
    h = 1e-5
    mdot = (model.mass_matrix(q + h * qdot) - model.mass_matrix(q - h * qdot)) / (2 * h)
    c_qdot = model.bias(q, qdot) - model.bias(q, 0 * qdot)
    lhs = (mdot @ qdot[..., None])[..., 0] - c_qdot
    ct = model.coriolis_transposed(q, qdot)
    assert np.abs(ct).max() > 1.0  # a test of something
    assert np.abs(lhs - ct).max() < 1e-6 * np.abs(ct).max()


def test_a_batch_is_evaluated_row_by_row_as_single_states():
    q, qdot = _states(np.random.default_rng(6), 7)
    mj = _mujoco()
    m, b, p = mj.terms(q, qdot)
    for i in range(7):
        mi, bi, pi = mj.terms(q[i], qdot[i])
        assert np.array_equal(m[i], mi) and np.array_equal(b[i], bi)
        assert np.array_equal(p[i], pi)


def test_computed_torque_gives_the_asked_acceleration_on_a_three_link_chain():
    plant = mujoco.MjModel.from_xml_path(str(CHAIN))
    data = mujoco.MjData(plant)
    model = MujocoDynamics(mujoco.MjModel.from_xml_path(str(CHAIN)))
    assert model.n == 3 and model.data is not data and model.mjmodel is not plant
    rng = np.random.default_rng(7)
    worst = worst_without_passive = 0.0
    for _ in range(100):
        q, qdot = _states(rng, 1, 3)
        accel = rng.normal(scale=5.0, size=3)
        tau = model.computed_torque(q[0], qdot[0], accel)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q[0], qdot[0], tau
        mujoco.mj_forward(plant, data)
        worst = max(worst, float(np.abs(data.qacc - accel).max()))
        # Damping matters on this chain: leaving f_p out is visibly wrong.
        data.ctrl[:] = tau + model.passive(q[0], qdot[0])
        mujoco.mj_forward(plant, data)
        worst_without_passive = max(worst_without_passive,
                                    float(np.abs(data.qacc - accel).max()))
    assert worst < 1e-10
    assert worst_without_passive > 1e-2


def test_computed_torque_pd_holds_a_step_on_a_three_link_chain():
    plant = mujoco.MjModel.from_xml_path(str(CHAIN))
    data = mujoco.MjData(plant)
    pd = PD(plant.opt.timestep, kp=[900.0] * 3, kd=[60.0] * 3,
            model=MujocoDynamics(mujoco.MjModel.from_xml_path(str(CHAIN))))
    assert pd.shape == (3,)
    target = np.array([0.6, -0.4, 0.9])
    ref = ReferenceSample(target, np.zeros(3), np.zeros(3))
    data.qpos[:] = [0.1, 0.2, -0.3]
    for _ in range(1500):
        data.ctrl[:] = pd.compute(data.time, data.qpos.copy(), data.qvel.copy(), ref).tau
        mujoco.mj_step(plant, data)
    assert np.abs(data.qpos - target).max() < 1e-12
    assert np.abs(data.qvel).max() < 1e-10


def _scenario(law: dict, model: dict | None = None, **changes):
    controller = dict(law, **({"model": model} if model else {}))
    return load_scenario(base_scenario(controller=controller, **changes))


def test_kind_mujoco_controller_holds_its_own_model_and_data():
    setup = prepare(_scenario({"kind": "pd"}, {"kind": "mujoco"}, duration=0.1))
    model = setup.controller.model
    assert isinstance(model, MujocoDynamics)
    assert model.mjmodel is not setup.model
    assert model.data.model is model.mjmodel  # its own MjData, of its own MjModel


@pytest.mark.parametrize("law", ["smc", "fsmc", "pd"])
def test_kind_mujoco_tracks_as_kind_paper_on_the_paper_arm(law):
    # Measured over 1 s: |Δe| ≤ 6e-16 rad, |Δτ| ≤ 2e-10 N·m (FSMC; SMC 5e-13, PD 1e-12).
    paper = simulate(_scenario({"kind": law}, duration=1.0))
    mj = simulate(_scenario({"kind": law}, {"kind": "mujoco"}, duration=1.0))
    assert paper.status == mj.status == "ok"
    assert np.abs(mj.e - paper.e).max() < 1e-13
    assert np.abs(mj.tau_cmd - paper.tau_cmd).max() < 1e-8


def test_stacked_controllers_on_a_mujoco_model_compute_each_row_as_alone():
    model = _mujoco()
    single = [PD(0.001, kp=kp, kd=[30.0, 50.0], model=model) for kp in ([100.0, 200.0],
                                                                          [400.0, 900.0])]
    stacked = PD.stack(single)
    rng = np.random.default_rng(9)
    q, qdot = _states(rng, 2)
    ref = ReferenceSample(*rng.normal(size=(3, 2, 2)))
    tau = stacked.compute(0.0, q, qdot, ref).tau
    for i, pd in enumerate(single):
        row = ReferenceSample(ref.q[i], ref.qdot[i], ref.qddot[i])
        assert np.array_equal(tau[i], pd.compute(0.0, q[i], qdot[i], row).tau)


def test_batched_runs_with_kind_mujoco_equal_each_run_alone():
    scenarios = [_scenario({"kind": "pd", "kp": kp}, {"kind": "mujoco"}, duration=0.3)
                 for kp in (100.0, 400.0)]
    for batched, scenario in zip(simulate_batch(scenarios), scenarios, strict=True):
        alone = simulate(scenario)
        assert np.array_equal(batched.q, alone.q)
        assert np.array_equal(batched.tau_cmd, alone.tau_cmd)


def test_the_mujoco_model_is_its_own_not_the_plants():
    # A heavier nominal link 2 than the plant's changes the torque: mismatch is testable.
    exact = simulate(_scenario({"kind": "pd"}, {"kind": "mujoco"}, duration=0.5))
    heavy = simulate(_scenario({"kind": "pd"}, {"kind": "mujoco", "mass_scale": [1.0, 1.3]},
                               duration=0.5))
    assert np.abs(heavy.tau_cmd - exact.tau_cmd).max() > 1.0


def test_rho_on_model_scales_the_mujoco_model_as_eq8():
    faults = [{"joint": "joint2", "kind": "gain", "value": 0.4, "start": 0.2,
               "rho_on": "model"}]
    paper = simulate(_scenario({"kind": "pd"}, duration=0.5, faults=faults))
    mj = simulate(_scenario({"kind": "pd"}, {"kind": "mujoco"}, duration=0.5, faults=faults))
    healthy = simulate(_scenario({"kind": "pd"}, {"kind": "mujoco"}, duration=0.5))
    assert np.abs(mj.e - paper.e).max() < 1e-13  # measured: 4e-16 rad
    assert np.abs(mj.e - healthy.e).max() > 1e-3  # the fault acted


def test_actuator_gain_scales_rows_of_the_mujoco_model():
    q, qdot = _states(np.random.default_rng(8), 5)
    mj = _mujoco()
    scaled = mj.with_actuator_gain((0.5, 2.0))
    assert scaled.actuator_gain == (0.5, 2.0) and mj.actuator_gain == (1.0, 1.0)
    rho = np.array([0.5, 2.0])
    assert np.allclose(scaled.mass_matrix(q), rho[:, None] * mj.mass_matrix(q), rtol=1e-15)
    assert np.allclose(scaled.bias(q, qdot), rho * mj.bias(q, qdot), rtol=1e-15)
    wrapped = with_model_faults(make_controller(
        _scenario({"kind": "pd"}, {"kind": "mujoco"}).controller, 0.001,
        mjcf=default_model_path()), [])
    assert isinstance(wrapped.model, MujocoDynamics)


@pytest.mark.parametrize(("model", "message"), [
    ({"kind": "mujoco", "v": 13.3}, "controller.model.v: unknown key: 'v' is a key of kind "
                                    "'paper', and controller.model.kind is 'mujoco'"),
    ({"mjcf": "x.xml"}, "controller.model.mjcf: unknown key: 'mjcf' is a key of kind 'mujoco'"),
    ({"kind": "mujoco", "mjcf": "missing.xml"}, "controller.model.mjcf: no such MJCF file"),
    ({"kind": "mujoco", "mass_scale": 0.0}, "controller.model.mass_scale"),
])
def test_bad_controller_model_is_one_line(model, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(")) as err:
        _scenario({"kind": "pd"}, model)
    assert "\n" not in str(err.value)


def test_template_laws_refuse_kind_mujoco():
    with pytest.raises(UserError, match="template laws need the Coriolis matrix"):
        _scenario({"kind": "template_smc"}, {"kind": "mujoco"})


def test_mjcf_is_relative_to_the_scenario_file_and_must_fit_the_plant(tmp_path, monkeypatch):
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "chain.xml").write_text(CHAIN.read_text())
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><body/></mujoco>")
    path = tmp_path / "scenarios" / "s.yaml"
    path.write_text("duration: 0.1\ncontroller:\n  kind: pd\n  model:\n    kind: mujoco\n"
                    "    mjcf: chain.xml\n")
    scenario = load_scenario(path)
    assert scenario.nominal_mjcf == tmp_path / "scenarios" / "chain.xml"
    with pytest.raises(UserError, match="needs the plant's 2 hinge or slide joints, the MJCF "
                                        "has nq = 3") as err:
        prepare(scenario)
    assert err.value.key == "controller.model.mjcf"
    # A path given by --set is relative to the working directory, where it was typed.
    monkeypatch.chdir(tmp_path)
    overridden = load_scenario(path, ["controller.model.mjcf=bad.xml"])
    assert overridden.nominal_mjcf == tmp_path / "bad.xml"
    with pytest.raises(UserError, match="MJCF does not compile"):
        prepare(overridden)
