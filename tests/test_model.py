"""The plant must be the paper's arm: MuJoCo's dynamics against eq. (8)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fsmc_mj.core import model as eq8
from fsmc_mj.core.arm import default_model_path
from fsmc_mj.core.plant import model_check


@pytest.fixture(scope="module")
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(default_model_path()))


def test_mujoco_equals_eq8_at_1000_random_states(mj_model):
    check = model_check(mj_model, states=1000, seed=1)
    assert check.mass_matrix < 1e-9
    assert check.coriolis < 1e-9
    assert check.gravity < 1e-9


def test_model_check_detects_a_different_arm(mj_model):
    # The check must be able to fail: a 1 % heavier nominal link 2 is caught.
    wrong = eq8.ModelParams(q01=8.98 * 1.01)
    assert model_check(mj_model, params=wrong, states=20).mass_matrix > 1e-3


def test_eq8_closed_form_values():
    # Hand evaluation of eq. (8) at q = (0, 0), qdot = (1, 2).
    q, qd = np.array([0.0, 0.0]), np.array([1.0, 2.0])
    assert np.allclose(eq8.mass_matrix(q), [[13.3 + 8.98 + 17.5, 8.98 + 8.75], [17.73, 8.98]])
    assert np.allclose(eq8.coriolis_matrix(q, qd), 0.0)  # sin(0) = 0
    assert np.allclose(eq8.gravity(q), [(15 + 8.75) * 9.8, 8.75 * 9.8])
    q = np.array([0.3, np.pi / 2])
    b = eq8.coriolis_matrix(q, qd)
    assert np.allclose(b, [[-8.75 * 2, -8.75 * 3], [8.75 * 1, 0.0]])


def test_mass_matrix_is_positive_definite_everywhere():
    q2 = np.linspace(-np.pi, np.pi, 181)
    q = np.stack([np.zeros_like(q2), q2], -1)
    assert np.all(np.linalg.eigvalsh(eq8.mass_matrix(q)) > 0)


def test_batched_evaluation_matches_single():
    rng = np.random.default_rng(3)
    q, qd, a = rng.normal(size=(3, 5, 2))
    batch = eq8.computed_torque(q, qd, a)
    single = np.array([eq8.computed_torque(q[i], qd[i], a[i]) for i in range(5)])
    assert np.allclose(batch, single, rtol=0, atol=1e-12)


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 2\)"):
        eq8.gravity(np.zeros(3))


def test_arm_geometry(mj_model):
    data = mujoco.MjData(mj_model)
    data.qpos[:] = [np.pi / 2, 0.0]  # straight up: angles from the horizontal, positive up
    mujoco.mj_kinematics(mj_model, data)
    tip = data.site("tip").xpos
    assert np.allclose(tip, [0.0, 0.0, 2.75], atol=1e-12)
    assert mj_model.opt.gravity[2] == pytest.approx(-9.8)


def test_computed_torque_is_eq7_with_eq8_terms():
    rng = np.random.default_rng(4)
    for _ in range(50):
        q, qd, a = rng.normal(size=(3, 2)) * 2
        expected = eq8.mass_matrix(q) @ a + eq8.coriolis_matrix(q, qd) @ qd + eq8.gravity(q)
        assert np.allclose(eq8.computed_torque(q, qd, a), expected, rtol=1e-13, atol=1e-10)


@pytest.mark.parametrize("params", [
    eq8.PAPER, dataclasses.replace(eq8.PAPER, gravity="template"),
    dataclasses.replace(eq8.PAPER, actuator_gain=(0.4, 1.7)),
    dataclasses.replace(eq8.PAPER, actuator_gain=(0.0, 0.5), gravity="template"),
], ids=["paper", "template", "gain", "gain template"])
@pytest.mark.parametrize("shape", [(2,), (7, 2), (3, 4, 2)])
def test_computed_torque_is_m_a_plus_b_qdot_plus_g_to_the_bit(params, shape):
    # computed_torque sums the terms without building M and B: the same bits as
    # M a + B q̇ (each product by columns) + G.
    def product(matrix: np.ndarray, x: np.ndarray) -> np.ndarray:
        return matrix[..., 0] * x[..., :1] + matrix[..., 1] * x[..., 1:]

    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform(-10.0, 10.0, shape) * rng.choice([1.0, 1e-300, 1e10], shape)
        qdot, accel = rng.normal(0.0, 50.0, shape), rng.normal(0.0, 1e3, shape)
        terms = (product(eq8.mass_matrix(q, params), accel)
                 + product(eq8.coriolis_matrix(q, qdot, params), qdot)) + eq8.gravity(q, params)
        np.testing.assert_array_equal(eq8.computed_torque(q, qdot, accel, params), terms)
