"""The fault-injecting actuator layer, inside MuJoCo's actuator model.

A MuJoCo ``motor`` computes ``force = gain·ctrl + bias``. A fault rewrites the
actuator's parameters for the control periods in which it is active, so that
``data.actuator_force`` *is* the faulty applied torque:

.. math::

    T_a = \\rho\\,u + T_{off}

with :math:`\\rho` written to ``actuator_gainprm[i, 0]`` (times the healthy gain)
and :math:`T_{off}` to ``actuator_biasprm[i, 0]`` (bias type affine). This is the
paper's fault model (section 3.2: "the torque has multiplied by a coefficient ρ
and then added with the offset value T_off"). Several faults active on one
joint combine: gains multiply, offsets add.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from fsmc_mj import scenario as sc
from fsmc_mj.plant import JOINT_NAMES

# Fault times are compared with sample times k·T; this absorbs the rounding of k·T.
_TIME_EPS = 1e-9


def _effect(fault: sc.GainFault | sc.OffsetFault | sc.MixedFault) -> tuple[float, float]:
    """(ρ, T_off) contributed by one fault while it is active."""
    match fault:
        case sc.GainFault():
            return fault.value, 0.0
        case sc.OffsetFault():
            return 1.0, fault.value
        case sc.MixedFault():
            return fault.gain, fault.offset
    raise TypeError(f"unknown fault {fault!r}")


def is_active(fault: sc.GainFault | sc.OffsetFault | sc.MixedFault, t: float) -> bool:
    """Whether ``fault`` is on at time ``t``: start ≤ t < end."""
    return fault.start <= t + _TIME_EPS and (fault.end is None or t + _TIME_EPS < fault.end)


class ActuatorFaults:
    """Writes the active faults of each control period into the MuJoCo actuators.

    Parameters
    ----------
    faults : sequence of fault configs
        The scenario's ``faults:`` list.
    model : mujoco.MjModel
        The plant; its actuators 0 and 1 drive joint1 and joint2. It is modified
        in place (the healthy gains are remembered).
    """

    def __init__(self, faults: Sequence[sc.Fault], model: mujoco.MjModel) -> None:
        self.faults = list(faults)
        self.model = model
        self._joint = [JOINT_NAMES.index(f.joint) for f in self.faults]
        self._healthy_gain = model.actuator_gainprm[:2, 0].copy()
        self._healthy_bias = model.actuator_biasprm[:2, 0].copy()
        # A motor's bias type is NONE, which ignores biasprm: make it affine. Its
        # length and velocity coefficients stay 0 (plant.check_arm requires motors).
        model.actuator_biastype[:2] = mujoco.mjtBias.mjBIAS_AFFINE
        self._events = sorted({f.start for f in self.faults} |
                              {f.end for f in self.faults if f.end is not None})
        self._next_event = -np.inf
        self.gain = np.ones(2)
        self.offset = np.zeros(2)
        self._write()

    def update(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Set the actuators for the control period starting at ``t``.

        Faults are piecewise constant, so the active set is recomputed only when
        ``t`` passes a start or end time (times must not decrease between calls).

        Returns
        -------
        gain, offset : ndarray, shape (2,)
            The active ρ and T_off per joint.
        """
        if t + _TIME_EPS >= self._next_event:
            gain, offset = np.ones(2), np.zeros(2)
            for joint, fault in zip(self._joint, self.faults, strict=True):
                if is_active(fault, t):
                    rho, t_off = _effect(fault)
                    gain[joint] *= rho
                    offset[joint] += t_off
            self.gain, self.offset = gain, offset
            self._write()
            later = [x for x in self._events if x > t + _TIME_EPS]
            self._next_event = min(later, default=np.inf)
        return self.gain, self.offset

    def _write(self) -> None:
        self.model.actuator_gainprm[:2, 0] = self._healthy_gain * self.gain
        self.model.actuator_biasprm[:2, 0] = self._healthy_bias + self.offset
