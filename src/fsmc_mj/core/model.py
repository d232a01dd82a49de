"""The paper's two-link arm model, eq. (7)–(8): the controllers' nominal model.

Plant (eq. 7), with :math:`q` measured from the horizontal, positive up:

.. math::

    M(q)\\ddot q + B(q, \\dot q)\\dot q + G(q) = T + \\omega

With the textbook template's gravity convention (``ModelParams.gravity =
"template"``, docs/paper-origin.md) the gravity term enters with the
opposite sign, :math:`M\\ddot q + B\\dot q - w(q) = T`, where :math:`w` is the printed
:math:`G`: `gravity` then returns :math:`-w`, the torque that holds the arm.

Every controller evaluates these terms from its *own* `ModelParams` (by default the
paper's values); it never reads MuJoCo's internals, so a plant that differs from the
nominal model is a genuine model-mismatch experiment. `models/two_link.xml` is built
so that MuJoCo's dynamics equal these functions for the default parameters
(checked by ``fsmc-mj model-check`` and tests/test_model.py).

All functions accept a leading batch shape: ``q`` of shape ``(..., 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np


@dataclass(frozen=True)
class ModelParams:
    """Coefficients of eq. (8).

    Attributes
    ----------
    v : float
        Inertia term of joint 1's connector (paper: 13.3).
    q01 : float
        Inertia term of joint 2's connector (paper: 8.98).
    q02 : float
        Coupling term :math:`m_2 l_1 c_2` (paper: 8.75).
    gc1 : float
        Gravity coefficient of :math:`\\cos q_1` in :math:`G_1` (paper: 15).
    gc2 : float
        Gravity coefficient of :math:`\\cos(q_1 + q_2)` (paper: 8.75).
    g : float
        Gravitational acceleration, m/s² (paper: 9.8).
    gravity : {"eq7", "template", "off"}
        Sign convention of the gravity term: ``"eq7"`` as printed in eq. (7)
        (:math:`+G` on the left), ``"template"`` the textbook template's
        :math:`q̈ = M^{-1}(T - B\\dot q + w)` (:math:`-G` on the left), ``"off"`` no
        gravity (:math:`G = 0`: an arm in free fall, or lying in a horizontal plane).
    actuator_gain : tuple of float
        Actuator effectiveness ρ the model assumes per joint: every row of
        M, B and G is multiplied by it (:math:`M_0 = \\mathrm{diag}(ρ) M`, etc.).
        Set by the fault reading ``rho_on: model`` (docs/faults.md); 1 otherwise.
    """

    v: float = 13.3
    q01: float = 8.98
    q02: float = 8.75
    gc1: float = 15.0
    gc2: float = 8.75
    g: float = 9.8
    gravity: GravityConvention = "eq7"
    actuator_gain: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        if self.gravity not in GRAVITY_CONVENTIONS:
            raise ValueError(f"gravity must be one of {GRAVITY_CONVENTIONS}, got {self.gravity!r}")


#: The gravity conventions (`ModelParams.gravity`, ``plant.gravity``): ``eq7``,
#: M q̈ + B q̇ + G = T + ω as printed; ``template``, the textbook template's
#: M q̈ + B q̇ − G = T + ω (docs/paper-origin.md, docs/model.md); ``off``, no gravity,
#: M q̈ + B q̇ = T + ω.
GravityConvention = Literal["eq7", "template", "off"]
GRAVITY_CONVENTIONS: tuple[str, ...] = get_args(GravityConvention)
_HEALTHY = (1.0, 1.0)


PAPER = ModelParams()


def _rows(out: np.ndarray, p: ModelParams, matrix: bool) -> np.ndarray:
    """Scale row i of ``out`` (a (..., 2, 2) ``matrix`` or a (..., 2) vector) by
    ``p.actuator_gain[i]``."""
    if p.actuator_gain == _HEALTHY:
        return out
    rho = np.asarray(p.actuator_gain, dtype=float)
    return out * (rho[:, None] if matrix else rho)


def _check_state(q: np.ndarray, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (2,):
        raise ValueError(f"{name} must have shape (..., 2), got {q.shape}")
    return q


def mass_matrix(q: np.ndarray, p: ModelParams = PAPER) -> np.ndarray:
    """Inertia matrix of eq. (8).

    .. math::

        M(q) = \\begin{bmatrix} v + q_{01} + 2 q_{02}\\cos q_2 & q_{01} + q_{02}\\cos q_2 \\\\
                                q_{01} + q_{02}\\cos q_2 & q_{01} \\end{bmatrix}

    Parameters
    ----------
    q : array_like, shape (..., 2)
        Joint angles, rad.
    p : ModelParams
        Model coefficients.

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    q = _check_state(q)
    c2 = np.cos(q[..., 1])
    # Filled in place: np.stack costs more than the arithmetic for 2x2 matrices.
    out = np.empty((*q.shape[:-1], 2, 2))
    out[..., 0, 0] = p.v + p.q01 + 2.0 * p.q02 * c2
    out[..., 0, 1] = out[..., 1, 0] = p.q01 + p.q02 * c2
    out[..., 1, 1] = p.q01
    return _rows(out, p, matrix=True)


def coriolis_matrix(q: np.ndarray, qdot: np.ndarray, p: ModelParams = PAPER) -> np.ndarray:
    """Coriolis/centrifugal matrix :math:`B(q, \\dot q)` of eq. (8).

    .. math::

        B(q, \\dot q) = \\begin{bmatrix}
            -q_{02}\\dot q_2 \\sin q_2 & -q_{02}(\\dot q_1 + \\dot q_2)\\sin q_2 \\\\
             q_{02}\\dot q_1 \\sin q_2 & 0 \\end{bmatrix}

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    q = _check_state(q)
    qdot = _check_state(qdot, "qdot")
    h = p.q02 * np.sin(q[..., 1])
    out = np.empty((*q.shape[:-1], 2, 2))
    out[..., 0, 0] = -h * qdot[..., 1]
    out[..., 0, 1] = -h * (qdot[..., 0] + qdot[..., 1])
    out[..., 1, 0] = h * qdot[..., 0]
    out[..., 1, 1] = 0.0
    return _rows(out, p, matrix=True)


def coriolis_transposed(q: np.ndarray, qdot: np.ndarray, p: ModelParams = PAPER
                        ) -> np.ndarray:
    """:math:`B^T(q, \\dot q)\\,\\dot q` of eq. (8), the term of the generalised momentum's
    rate :math:`\\dot p = \\tau + B^T \\dot q - G` (`fsmc_mj.core.dynamics`).

    .. math::

        B^T(q, \\dot q)\\,\\dot q = \\tfrac12 \\frac{\\partial}{\\partial q}
        \\left(\\dot q^T M(q) \\dot q\\right) = \\begin{bmatrix} 0 \\\\
        -q_{02} \\sin q_2\\, \\dot q_1 (\\dot q_1 + \\dot q_2) \\end{bmatrix}

    Returns
    -------
    ndarray, shape (..., 2)
    """
    q = _check_state(q)
    qdot = _check_state(qdot, "qdot")
    out = np.zeros(np.broadcast_shapes(q.shape, qdot.shape))
    out[..., 1] = -p.q02 * np.sin(q[..., 1]) * qdot[..., 0] * (qdot[..., 0] + qdot[..., 1])
    return _rows(out, p, matrix=False)


def gravity(q: np.ndarray, p: ModelParams = PAPER) -> np.ndarray:
    """Gravity vector of eq. (8).

    .. math::

        G(q) = \\begin{bmatrix} 15 g\\cos q_1 + 8.75 g\\cos(q_1 + q_2) \\\\
                                8.75 g \\cos(q_1 + q_2) \\end{bmatrix}

    With ``p.gravity == "template"`` the result is :math:`-G(q)` (the template's
    :math:`-w`): in both conventions it is the torque that holds the arm still. With
    ``"off"`` it is zero.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    q = _check_state(q)
    out = np.empty(q.shape)
    out[..., 1] = p.gc2 * p.g * np.cos(q[..., 0] + q[..., 1])
    out[..., 0] = p.gc1 * p.g * np.cos(q[..., 0]) + out[..., 1]
    if p.gravity == "template":
        out = -out
    elif p.gravity == "off":
        out[:] = 0.0
    return _rows(out, p, matrix=False)


def bias(q: np.ndarray, qdot: np.ndarray, p: ModelParams = PAPER) -> np.ndarray:
    """Bias torque of eq. (7), :math:`B(q, \\dot q)\\dot q + G(q)`.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    qdot = _check_state(qdot, "qdot")
    return _matvec(coriolis_matrix(q, qdot, p), qdot) + gravity(q, p)


def computed_torque(
    q: np.ndarray, qdot: np.ndarray, accel: np.ndarray, p: ModelParams = PAPER
) -> np.ndarray:
    """Inverse dynamics of eq. (7): the torque that gives acceleration ``accel``.

    .. math::

        T = M(q)\\,a + B(q, \\dot q)\\dot q + G(q)

    This is the common form of every law in the paper (eq. 10, 13) and of the
    computed-torque PD baseline: each controller only chooses the acceleration
    :math:`a`.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    # The sum of `mass_matrix` @ a, `coriolis_matrix` @ q̇ and `gravity`, element by
    # element with the same operations in the same order (the same bits), without
    # building the matrices: a control period calls this once per run.
    q, qdot, accel = _check_state(q), _check_state(qdot, "qdot"), _check_state(accel, "accel")
    if q.ndim == 1 and qdot.ndim == 1 and accel.ndim == 1:
        # One run: NumPy scalars (what unpacking gives) cost less than 0-d arrays.
        (q1, q2), (w1, w2), (a1, a2) = q, qdot, accel
    else:
        q1, q2, w1, w2 = q[..., 0], q[..., 1], qdot[..., 0], qdot[..., 1]
        a1, a2 = accel[..., 0], accel[..., 1]
    c2, h = np.cos(q2), p.q02 * np.sin(q2)
    m00, m01, m11 = p.v + p.q01 + 2.0 * p.q02 * c2, p.q01 + p.q02 * c2, p.q01
    b00, b01, b10, b11 = -h * w2, -h * (w1 + w2), h * w1, 0.0
    g1 = p.gc2 * p.g * np.cos(q1 + q2)
    g0 = p.gc1 * p.g * np.cos(q1) + g1
    if p.gravity == "template":
        g0, g1 = -g0, -g1
    elif p.gravity == "off":
        g0 = g1 = 0.0
    m10 = m01
    if p.actuator_gain != _HEALTHY:  # row i of M, B and G times rho_i, as `_rows` does
        r0, r1 = (float(r) for r in p.actuator_gain)
        m00, m01, b00, b01, g0 = m00 * r0, m01 * r0, b00 * r0, b01 * r0, g0 * r0
        m10, m11, b10, b11, g1 = m10 * r1, m11 * r1, b10 * r1, b11 * r1, g1 * r1
    out = np.empty(np.broadcast_shapes(q.shape, qdot.shape, accel.shape))
    out[..., 0] = m00 * a1 + m01 * a2 + (b00 * w1 + b01 * w2) + g0
    out[..., 1] = m10 * a1 + m11 * a2 + (b10 * w1 + b11 * w2) + g1
    return out


def _matvec(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(..., 2, 2) @ (..., 2) by columns: cheaper than einsum/matmul for tiny matrices."""
    return m[..., 0] * x[..., :1] + m[..., 1] * x[..., 1:]
