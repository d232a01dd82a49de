"""The controllers' own model of the arm: `DynamicsModel` and its two kinds.

A controller computes its torque from a nominal model of the arm it believes it
drives, never from the simulator's state. `DynamicsModel` is that model's interface;
`PaperDynamics` is the paper's eq. (8) in closed form (`fsmc_mj.core.model`) and
`MujocoDynamics` a MuJoCo model of its own, compiled from an MJCF file. `nominal_model`
builds one from a scenario's ``controller.model`` section (docs/model.md).
"""

from __future__ import annotations

import copy
import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from fsmc_mj.core import model as eq8
from fsmc_mj.core import scenario as sc
from fsmc_mj.core.arm import joint_names, model_facts
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.plant import variant_mjcf


class DynamicsModel(ABC):
    """A rigid-body model of an n-joint arm, as a controller uses it.

    The model's equation of motion is

    .. math::

        M(q)\\,\\ddot q + b(q, \\dot q) = \\tau + f_p(q, \\dot q), \\qquad
        b(q, \\dot q) = C(q, \\dot q)\\,\\dot q + G(q)

    with :math:`M` the mass matrix, :math:`C` the Coriolis/centrifugal matrix (the
    paper's :math:`B`), :math:`G` the torque that holds the arm still against gravity
    and :math:`f_p` the passive joint forces (damping, springs) where the model has
    them. With an actuator gain :math:`\\rho` (the fault reading ``rho_on: model``),
    row i of every term is multiplied by :math:`\\rho_i`.

    Every method takes states with a leading run axis: ``q`` and ``qdot`` of shape
    (..., n).

    Attributes
    ----------
    n : int
        Number of joints.
    """

    n: int

    @property
    @abstractmethod
    def actuator_gain(self) -> tuple[float, ...]:
        """ρ per joint the model assumes (1 for a healthy actuator)."""

    @abstractmethod
    def with_actuator_gain(self, gain: Sequence[float]) -> DynamicsModel:
        """This model with actuator gain ``gain`` (one ρ per joint)."""

    @abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """:math:`M(q)`, shape (..., n, n)."""

    @abstractmethod
    def bias(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """:math:`b(q, \\dot q) = C(q, \\dot q)\\dot q + G(q)`, shape (..., n)."""

    def passive(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """:math:`f_p(q, \\dot q)`, shape (..., n): none unless the model has them."""
        return np.zeros(np.broadcast_shapes(np.shape(q), np.shape(qdot)))

    def coriolis_transposed(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """:math:`C^T(q, \\dot q)\\,\\dot q`, shape (..., n): with
        :math:`\\dot M = C + C^T`, the generalised momentum :math:`p = M \\dot q` obeys
        :math:`\\dot p = \\tau + f_p + C^T \\dot q - G` (a momentum observer's model).

        .. math::

            \\left(C^T \\dot q\\right)_k = \\tfrac12\\,\\dot q^T
            \\frac{\\partial M}{\\partial q_k}\\,\\dot q

        Here :math:`\\partial M / \\partial q_k` is the central difference of
        `mass_matrix` over :math:`q_k \\pm h`, :math:`h = 10^{-5} \\max(1, |q_k|)` (about
        the cube root of the float spacing: truncation and rounding errors balance near
        1e-10 of M's scale), on the healthy model, then row k times ρ_k as every term. A
        model with the derivative in closed form overrides it.
        """
        q, qdot = np.broadcast_arrays(np.asarray(q, dtype=float),
                                      np.asarray(qdot, dtype=float))
        healthy = self.with_actuator_gain((1.0,) * self.n)
        out = np.empty(q.shape)
        for k in range(self.n):
            up, down = q.copy(), q.copy()
            step = 1e-5 * np.maximum(1.0, np.abs(q[..., k]))
            up[..., k] += step
            down[..., k] -= step
            width = (up[..., k] - down[..., k])[..., None, None]  # the step as rounded
            slope = (healthy.mass_matrix(up) - healthy.mass_matrix(down)) / width
            out[..., k] = 0.5 * (qdot * matvec(slope, qdot)).sum(axis=-1)
        return out * np.asarray(self.actuator_gain)

    def computed_torque(self, q: np.ndarray, qdot: np.ndarray, accel: np.ndarray
                        ) -> np.ndarray:
        """Inverse dynamics: the torque that gives acceleration ``accel``.

        .. math::

            \\tau = M(q)\\,a + b(q, \\dot q) - f_p(q, \\dot q)

        The common form of SMC, FSMC and the computed-torque PD: each law only chooses
        :math:`a`.

        Returns
        -------
        ndarray, shape (..., n)
        """
        return matvec(self.mass_matrix(q), accel) + self.bias(q, qdot) - self.passive(q, qdot)


@dataclass(frozen=True)
class PaperDynamics(DynamicsModel):
    """The paper's eq. (8) in closed form (`fsmc_mj.core.model`), for the two-link arm.

    .. math::

        M(q)\\,\\ddot q + B(q, \\dot q)\\,\\dot q + G(q) = \\tau

    with :math:`M`, :math:`B`, :math:`G` of `fsmc_mj.core.model` for ``params``; in the
    template's gravity convention (``params.gravity``) `gravity` is :math:`-G`. No
    passive forces. Equal parameters give equal models (controllers with them stack in
    `fsmc_mj.core.batch`).

    Parameters
    ----------
    params : ModelParams
        The coefficients of eq. (8), the gravity convention and the actuator gain.
    """

    params: eq8.ModelParams = eq8.PAPER
    n = 2

    @property
    def actuator_gain(self) -> tuple[float, ...]:
        return self.params.actuator_gain

    def with_actuator_gain(self, gain: Sequence[float]) -> PaperDynamics:
        return PaperDynamics(dataclasses.replace(
            self.params, actuator_gain=(float(gain[0]), float(gain[1]))))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return eq8.mass_matrix(q, self.params)

    def coriolis_matrix(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """:math:`B(q, \\dot q)` of eq. (8), shape (..., 2, 2)."""
        return eq8.coriolis_matrix(q, qdot, self.params)

    def coriolis_transposed(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """:math:`B^T \\dot q` in closed form (`fsmc_mj.core.model.coriolis_transposed`)."""
        return eq8.coriolis_transposed(q, qdot, self.params)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """:math:`G(q)` of eq. (8) in the model's convention, shape (..., 2)."""
        return eq8.gravity(q, self.params)

    def bias(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return eq8.bias(q, qdot, self.params)

    def computed_torque(self, q: np.ndarray, qdot: np.ndarray, accel: np.ndarray
                        ) -> np.ndarray:
        # fsmc_mj.core.model's own sum, in its order of operations.
        return eq8.computed_torque(q, qdot, accel, self.params)


#: The paper's arm with the paper's values: every controller's default model.
PAPER_DYNAMICS = PaperDynamics()


class MujocoDynamics(DynamicsModel):
    """A MuJoCo model of the arm that is the controller's own.

    Each evaluation writes the state into this object's own `MjData` (`data`; never a
    simulator's) and runs MuJoCo's position and velocity stages (`mj_fwdPosition`,
    `mj_fwdVelocity`), which compute the composite inertia and the recursive
    Newton–Euler terms with velocities; then

    .. math::

        M = \\texttt{mj\\_fullM}, \\qquad b = \\texttt{qfrc\\_bias}, \\qquad
        f_p = \\texttt{qfrc\\_passive}

    :math:`M` includes the joints' armature, :math:`f_p` their damping and stiffness;
    friction loss, joint limits and contacts are constraint forces and are not in the
    model. A batch of states is evaluated row by row (a nominal model, not a simulator:
    one MjData serves every row).

    Parameters
    ----------
    model : mujoco.MjModel
        The compiled nominal model; only hinge and slide joints (``nq == nv``).
    actuator_gain : sequence of float, optional
        ρ per joint (default 1).

    Raises
    ------
    ValueError
        If the model has ball or free joints.
    """

    def __init__(self, model: mujoco.MjModel,
                 actuator_gain: Sequence[float] | None = None) -> None:
        if model.nq != model.nv:
            raise ValueError("a nominal model needs hinge and slide joints only "
                             f"(nq = {model.nq}, nv = {model.nv})")
        self.mjmodel = model
        self.data = mujoco.MjData(model)
        self.n = model.nv
        gain = (1.0,) * self.n if actuator_gain is None else tuple(map(float, actuator_gain))
        if len(gain) != self.n:
            raise ValueError(f"actuator_gain needs {self.n} values, got {len(gain)}")
        self._gain = gain
        self._full = np.zeros((self.n, self.n))

    @property
    def actuator_gain(self) -> tuple[float, ...]:
        return self._gain

    def with_actuator_gain(self, gain: Sequence[float]) -> MujocoDynamics:
        if len(gain) != self.n:
            raise ValueError(f"actuator_gain needs {self.n} values, got {len(gain)}")
        other = copy.copy(self)  # shares the MjModel and MjData: evaluations are sequential
        other._gain = tuple(map(float, gain))
        return other

    def terms(self, q: np.ndarray, qdot: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:math:`(M, b, f_p)` at every row of (q, q̇), row i scaled by ρ_i.

        Returns
        -------
        tuple of ndarray
            Shapes (..., n, n), (..., n), (..., n).
        """
        q, qdot = np.broadcast_arrays(np.asarray(q, dtype=float),
                                      np.asarray(qdot, dtype=float))
        if q.shape[-1:] != (self.n,):
            raise ValueError(f"q must have shape (..., {self.n}), got {q.shape}")
        rows = q.reshape(-1, self.n), qdot.reshape(-1, self.n)
        m = np.empty((len(rows[0]), self.n, self.n))
        b = np.empty((len(rows[0]), self.n))
        p = np.empty_like(b)
        model, data = self.mjmodel, self.data
        for i, (qi, vi) in enumerate(zip(*rows, strict=True)):
            data.qpos[:] = qi
            data.qvel[:] = vi
            mujoco.mj_fwdPosition(model, data)
            mujoco.mj_fwdVelocity(model, data)
            mujoco.mj_fullM(model, data, self._full)
            m[i] = self._full
            b[i] = data.qfrc_bias
            p[i] = data.qfrc_passive
        rho = np.asarray(self._gain)
        shape = q.shape[:-1]
        return ((rho[:, None] * m).reshape(*shape, self.n, self.n),
                (rho * b).reshape(*shape, self.n), (rho * p).reshape(*shape, self.n))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return self.terms(q, np.zeros_like(np.asarray(q, dtype=float)))[0]

    def bias(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return self.terms(q, qdot)[1]

    def passive(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return self.terms(q, qdot)[2]

    def computed_torque(self, q: np.ndarray, qdot: np.ndarray, accel: np.ndarray
                        ) -> np.ndarray:
        m, b, p = self.terms(q, qdot)  # one evaluation for the three terms
        return matvec(m, accel) + b - p


def matvec(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(..., n, n) times (..., n), each row summed alone: a row of a batch is computed
    as that state alone (`matmul` may round a stack differently)."""
    return (m * np.asarray(x, dtype=float)[..., None, :]).sum(axis=-1)


def nominal_model(cfg: sc.NominalModel | sc.MujocoNominalModel,
                  mjcf: Path | None = None) -> DynamicsModel:
    """The runtime model of a scenario's ``controller.model`` section.

    Parameters
    ----------
    cfg : NominalModel or MujocoNominalModel
        The section.
    mjcf : Path, optional
        For ``kind: mujoco``, the resolved file (`fsmc_mj.core.scenario.Scenario.nominal_mjcf`).

    Raises
    ------
    UserError
        If the MJCF of a ``kind: mujoco`` model does not compile, cannot carry its
        scales or gravity, or does not have the plant's n hinge or slide joints (n: the
        length of the section's per-joint values, validated for the plant).
    TypeError
        If ``kind: mujoco`` is given without ``mjcf``.
    """
    if isinstance(cfg, sc.NominalModel):
        return PaperDynamics(eq8.ModelParams(**cfg.model_dump()))
    if mjcf is None:
        raise TypeError("a kind mujoco nominal model needs its MJCF file "
                        "(Scenario.nominal_mjcf)")
    where = str(mjcf)
    key = "controller.model.mjcf"
    model = _compile(lambda: mujoco.MjModel.from_xml_path(where), where, key)
    joints = len(cfg.mass_scale)
    if model.nv != joints or model.nq != joints:
        raise UserError(f"the nominal model needs the plant's {joints} hinge or slide joints, "
                        f"the MJCF has nq = {model.nq}, nv = {model.nv}", file=where, key=key)
    context = sc.joint_context(joint_names(model))
    variant = sc.PlantConfig.model_validate({"mass_scale": cfg.mass_scale,
                                       "length_scale": cfg.length_scale,
                                       "gravity": cfg.gravity}, context=context)
    if variant != sc.PlantConfig.model_validate({}, context=context):
        refusal = variant.refusal(model_facts(model, mjcf))
        if refusal is not None:
            raise UserError(refusal[1], file=where, key=f"controller.model.{refusal[0]}")
        try:
            root = variant_mjcf(mjcf, variant, model)
        except UserError as exc:  # it names the plant's keys
            raise UserError(exc.message, file=where, key="controller.model") from None
        xml = root.to_xml_string()
        model = _compile(lambda: mujoco.MjModel.from_xml_string(xml, root.get_assets()),
                         where, key)
    return MujocoDynamics(model)


def _compile(compile_, where: str, key: str) -> mujoco.MjModel:
    try:
        return compile_()
    except ValueError as exc:
        raise UserError(f"MJCF does not compile: {exc}", file=where, key=key) from None
