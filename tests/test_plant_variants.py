"""Plant variants (``plant:`` keys): each changes MuJoCo's dynamics exactly as derived."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from fsmc_mj import UserError, build_model, load_scenario, simulate
from fsmc_mj.core.model import ModelParams
from fsmc_mj.core.plant import INTEGRATORS, model_check, variant_mjcf
from fsmc_mj.core.scenario import PlantConfig
from tests.conftest import MODEL_PATH, SCENARIOS, base_scenario

G = 9.8
# The default arm (docs/model.md): per link mass, centre of mass, inertia about it;
# l1 = link-2 mount, l2 = tip site.
M1, C1, I1, L1 = 10.0, 0.5, 0.8, 1.0
M2, C2, I2, L2 = 10.0, 0.875, 1.32375, 1.75
TOL = 1e-9


def plant_model(**plant) -> mujoco.MjModel:
    return build_model(load_scenario(base_scenario(plant=plant)))


def dynamics(model: mujoco.MjModel, q: np.ndarray, qdot: np.ndarray):
    """MuJoCo's M (mj_fullM), gravity (bias at q̇ = 0) and Coriolis (bias − gravity)."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    grav = data.qfrc_bias.copy()
    data.qvel[:] = qdot
    mujoco.mj_forward(model, data)
    full = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, full)
    return full, grav, data.qfrc_bias - grav


def states(n: int = 200, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-np.pi, np.pi, 2), rng.uniform(-10.0, 10.0, 2)


def array_fields(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {name: getattr(model, name) for name in dir(model)
            if not name.startswith("_") and isinstance(getattr(model, name), np.ndarray)}


def test_default_plant_is_the_mjcf_file_unchanged():
    explicit = dict(payload_mass=0, mass_scale=1, length_scale=[1, 1], joint_damping=0,
                    joint_friction=0, torque_limit=None)
    for model in (plant_model(), plant_model(**explicit)):
        reference = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
        reference.opt.timestep = 0.001
        reference.opt.integrator = INTEGRATORS["rk4"]
        got, want = array_fields(model), array_fields(reference)
        assert got.keys() == want.keys()
        for name, value in want.items():
            assert np.array_equal(got[name], value), name


def test_pymjcf_round_trip_changes_no_physics():
    # The variant path with nothing to change: only names may differ (PyMJCF names
    # the unnamed light), never a number the dynamics use.
    base = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    root = variant_mjcf(MODEL_PATH, PlantConfig(), base)
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    got, want = array_fields(model), array_fields(base)
    for name, value in want.items():
        if not name.startswith("name"):
            assert np.array_equal(got[name], value), name


def test_payload_adds_the_point_mass_terms():
    m = 5.0
    plain, loaded = plant_model(), plant_model(payload_mass=m)
    for q, qdot in states():
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        # A point mass m at distance L2 along link 2, at (l1 cos q1 + L2 cos(q1+q2), …).
        dm = m * np.array([
            [L1**2 + L2**2 + 2 * L1 * L2 * c2, L2**2 + L1 * L2 * c2],
            [L2**2 + L1 * L2 * c2, L2**2],
        ])
        dg = m * G * np.array([L1 * np.cos(q[0]) + L2 * np.cos(q.sum()), L2 * np.cos(q.sum())])
        h = m * L1 * L2 * s2
        dc = np.array([-h * (2 * qdot[0] * qdot[1] + qdot[1] ** 2), h * qdot[0] ** 2])
        (m0, g0, c0), (m1, g1, c1) = dynamics(plain, q, qdot), dynamics(loaded, q, qdot)
        np.testing.assert_allclose(m1 - m0, dm, rtol=0, atol=TOL)
        np.testing.assert_allclose(g1 - g0, dg, rtol=0, atol=TOL)
        np.testing.assert_allclose(c1 - c0, dc, rtol=0, atol=TOL)


def equivalent_params(mass_scale, length_scale, payload) -> ModelParams:
    """eq. (8) coefficients of a variant, by hand from docs/model.md's standard form."""
    (sm1, sm2), (sl1, sl2) = mass_scale, length_scale
    m1, c1, i1, l1 = sm1 * M1, sl1 * C1, sm1 * sl1**2 * I1, sl1 * L1
    m2, c2, i2, tip = sm2 * M2, sl2 * C2, sm2 * sl2**2 * I2, sl2 * L2
    return ModelParams(
        v=m1 * c1**2 + i1 + (m2 + payload) * l1**2,
        q01=m2 * c2**2 + i2 + payload * tip**2,
        q02=(m2 * c2 + payload * tip) * l1,
        gc1=m1 * c1 + (m2 + payload) * l1,
        gc2=m2 * c2 + payload * tip,
        g=G,
    )


@pytest.mark.parametrize(
    ("mass_scale", "length_scale", "payload"),
    [((1.3, 0.7), (1.0, 1.0), 0.0), ((1.0, 1.0), (1.2, 0.8), 0.0), ((0.9, 1.5), (0.7, 1.3), 2.5)],
)
def test_scales_match_the_hand_formulas(mass_scale, length_scale, payload):
    model = plant_model(mass_scale=list(mass_scale), length_scale=list(length_scale),
                        payload_mass=payload)
    check = model_check(model, equivalent_params(mass_scale, length_scale, payload), states=200)
    assert check.worst < TOL, check
    # Geometry follows the length: link 2's mount, the tip site (and payload body).
    assert model.body("link2").pos[0] == pytest.approx(length_scale[0] * L1, abs=1e-15)
    assert model.site("tip").pos[0] == pytest.approx(length_scale[1] * L2, abs=1e-15)
    # Names, and so the fault layer's actuator indices, are kept.
    assert [model.actuator(i).name for i in range(2)] == ["joint1_motor", "joint2_motor"]


def test_documented_payload_coefficients():
    # docs/model.md lists the matched nominal model for a 5 kg payload.
    params = ModelParams(v=18.3, q01=24.2925, q02=17.5, gc1=20.0, gc2=17.5)
    assert model_check(plant_model(payload_mass=5.0), params, states=50).worst < TOL


def test_torque_limit_saturates_the_applied_torque():
    limit = np.array([30.0, 20.0])
    scenario = load_scenario(base_scenario(
        duration=0.5,
        plant={"torque_limit": limit.tolist()},
        reference={"kind": "step", "initial": [1.0, 0.0], "final": [2.0, -1.0]},
        controller={"kind": "pd", "kp": 4000, "kd": 100},
        faults=[{"joint": "joint1", "kind": "gain", "value": 2.0, "start": 0.2},
                {"joint": "joint2", "kind": "offset", "value": 50.0, "start": 0.1}],
    ))
    result = simulate(scenario)
    assert result.status == "ok"
    unclamped = result.fault_gain * result.tau_cmd + result.fault_offset
    assert (np.abs(unclamped) > limit).any(axis=0).all()  # both joints saturate
    assert (np.abs(result.tau_applied) <= limit).all()
    np.testing.assert_array_equal(result.tau_applied, np.clip(unclamped, -limit, limit))
    # In MuJoCo's data: the actuator force, and the joint torque it makes.
    model = build_model(scenario)
    data = mujoco.MjData(model)
    for command in ([1e4, -1e4], [-1e4, 1e4], [10.0, -5.0]):
        data.ctrl[:] = command
        mujoco.mj_step(model, data)
        expected = np.clip(command, -limit, limit)
        np.testing.assert_array_equal(data.actuator_force, expected)
        np.testing.assert_allclose(data.qfrc_actuator, expected, rtol=0, atol=1e-12)


def test_damping_is_viscous_and_changes_the_motion():
    b = np.array([2.0, 0.5])
    model = plant_model(joint_damping=b.tolist())
    assert np.array_equal(model.dof_damping, b)
    data = mujoco.MjData(model)
    for q, qdot in states(20):
        data.qpos[:], data.qvel[:] = q, qdot
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qfrc_damper, -b * qdot, rtol=0, atol=1e-12)
    short = dict(duration=0.5)
    plain = simulate(load_scenario(base_scenario(**short)))
    damped = simulate(load_scenario(base_scenario(**short, plant={"joint_damping": b.tolist()})))
    assert np.abs(damped.q - plain.q).max() > 1e-4


def test_friction_holds_a_torque_below_it():
    friction = np.array([10.0, 6.0])
    moved = {}
    for f in (0.0, 1.0):
        model = plant_model(joint_friction=(f * friction).tolist())
        data = mujoco.MjData(model)
        data.qpos[:] = [np.pi / 2, 0.0]  # upright: no gravity torque
        data.ctrl[:] = 0.5 * friction
        for _ in range(1000):
            mujoco.mj_step(model, data)
            assert (np.abs(data.qfrc_constraint) <= f * friction + 1e-9).all()
        moved[f] = np.abs(data.qpos - [np.pi / 2, 0.0]).max()
    # MuJoCo's friction loss is a soft constraint: a held joint creeps slightly.
    assert moved[1.0] < 0.01 < 0.5 < moved[0.0]


BAD = [
    ("payload_mass: -1.0", "plant.payload_mass: must be greater than or equal to 0"),
    ("mass_scale: 0", "plant.mass_scale: must be > 0 for each joint, got [0.0, 0.0]"),
    ("length_scale: [1.0, 0.0]", "plant.length_scale: must be > 0 for each joint"),
    ("joint_damping: [-1, 0]", "plant.joint_damping: must be >= 0 for each joint"),
    ("joint_friction: -0.5", "plant.joint_friction: must be >= 0 for each joint"),
    ("torque_limit: 0", "plant.torque_limit: must be > 0 for each joint"),
    ("torque_limit: [1, 2, 3]",
     "plant.torque_limit: 3 values given, the plant has 2 joints (joint1, joint2)"),
    ("mass_scale: '2'", "plant.mass_scale: must be a number or a list of 2 numbers (one per "
                        "joint: joint1, joint2), got '2'"),
]


@pytest.mark.parametrize(("line", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_plant_values_are_one_line_errors(tmp_path, line, expected):
    path = tmp_path / "bad.yaml"
    text = yaml.safe_dump(base_scenario(), sort_keys=False) + "plant:\n  model: null\n"
    path.write_text(f"{text}  {line}\n")
    key_line = text.count("\n") + 1
    with pytest.raises(UserError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}:{key_line}: {expected}"), message


def test_payload_needs_a_tip_site(tmp_path):
    arm = tmp_path / "no_tip.xml"
    text = MODEL_PATH.read_text()
    arm.write_text("\n".join(line for line in text.splitlines() if 'name="tip"' not in line))
    with pytest.raises(UserError, match=r"plant\.payload_mass: payload_mass needs a site"):
        load_scenario(base_scenario(plant={"model": str(arm), "payload_mass": 1.0}))
    build_model(load_scenario(base_scenario(plant={"model": str(arm), "mass_scale": 2})))


def _edited_arm(tmp_path: Path, old: str, new: str) -> Path:
    """The paper's arm (MODEL_PATH) with ``old`` replaced by ``new``, as arm.xml."""
    text = MODEL_PATH.read_text()
    assert old in text
    path = tmp_path / "arm.xml"
    path.write_text(text.replace(old, new))
    return path


#: Variants the MJCF cannot carry: the edit of the paper's arm, the plant: keys and the
#: key blamed with its message. Each is refused by the scenario's validation.
UNCARRIED = [
    (("<worldbody>", '<worldbody><site name="fixed" pos="0 0 1"/>'),
     "payload_mass: 1\n  payload_site: fixed", "payload_site",
     "site 'fixed' is fixed to the world, on no link: a payload there would load no joint "
     "(the MJCF's sites on links are tip)"),
    (("<worldbody>", '<worldbody><body name="stand"><site name="top"/></body>'),
     "payload_mass: 1\n  payload_site: top", "payload_site", "site 'top' is fixed to the world"),
    (("", ""), "payload_mass: 1\n  payload_site: nosuch", "payload_site",
     "the MJCF has no site named 'nosuch' (its sites on links: tip)"),
    (("", ""), "payload_site: nosuch", "payload_site", "the MJCF has no site named 'nosuch'"),
    (('inertiafromgeom="false"', 'inertiafromgeom="true"'), "mass_scale: [1, 2]",
     "mass_scale", "payload and scales need explicit inertia: the plant's MJCF sets "
     "compiler inertiafromgeom='true'"),
    (('<body name="link2"', '<body name="payload"/><body name="link2"'), "payload_mass: 1",
     "payload_mass", "payload_mass adds a body 'payload', but the MJCF has one"),
]


@pytest.mark.parametrize(("edit", "keys", "key", "message"), UNCARRIED,
                         ids=[u[2] + "-" + u[1].split()[-1] for u in UNCARRIED])
def test_a_variant_the_mjcf_cannot_carry_is_refused_at_its_yaml_line(tmp_path, edit, keys,
                                                                      key, message):
    _edited_arm(tmp_path, *edit)
    path = tmp_path / "s.yaml"
    text = yaml.safe_dump(base_scenario(), sort_keys=False) + "plant:\n  model: arm.xml\n"
    path.write_text(f"{text}  {keys}\n")
    line = text.count("\n") + 1 + keys.split("\n").index(
        next(k for k in keys.split("\n") if k.strip().startswith(key)))
    with pytest.raises(UserError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}:{line}: plant.{key}: {message}")


def test_a_payload_site_set_on_the_command_line_is_blamed_on_it(tmp_path):
    _edited_arm(tmp_path, "<worldbody>", '<worldbody><site name="fixed"/>')
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(base_scenario(plant={"model": "arm.xml", "payload_mass": 1}),
                                   sort_keys=False))
    with pytest.raises(UserError) as info:
        load_scenario(path, ["plant.payload_site=fixed"])
    assert str(info.value).startswith("--set plant.payload_site=fixed: site 'fixed' is fixed "
                                      "to the world")
    payload = build_model(load_scenario(path, ["plant.payload_site=tip"])).body("payload")
    assert payload.mass[0] == 1.0


@pytest.mark.parametrize("name", ["payload_mismatch", "damping_friction"])
def test_example_scenarios_validate_and_run(name):
    path = SCENARIOS / "examples" / f"{name}.yaml"
    scenario = load_scenario(path)
    assert scenario.description
    assert scenario.plant.model_copy(update={"model": None}) != PlantConfig()
    result = simulate(load_scenario(path, ["duration=1.0", "metrics.steady_state_from=0.5"]))
    assert result.status == "ok"


def test_a_variant_logs_its_own_mjcf():
    from fsmc_mj.core.plant import PAYLOAD_BODY
    from fsmc_mj.core.sim import prepare, run_info

    plain = run_info(prepare(load_scenario(base_scenario(duration=0.1))))
    heavy = run_info(prepare(load_scenario(base_scenario(duration=0.1,
                                                         plant={"payload_mass": 2.0}))))
    assert PAYLOAD_BODY not in plain.mjcf_xml and PAYLOAD_BODY in heavy.mjcf_xml
    # The attached text rebuilds the model that ran.
    rebuilt = mujoco.MjModel.from_xml_string(heavy.mjcf_xml)
    assert rebuilt.body_mass.sum() == pytest.approx(heavy.model.body_mass.sum())


def test_the_joint_names_are_the_plant_files():
    from fsmc_mj.core.arm import file_joints, joint_names

    chain = Path(__file__).parent / "models" / "three_link.xml"
    assert file_joints(chain) == ("joint1", "joint2", "joint3")
    assert load_scenario({"name": "x", "duration": 1.0}).joint_names == ("joint1", "joint2")
    assert joint_names(mujoco.MjModel.from_xml_path(str(chain)))[2] == "joint3"
