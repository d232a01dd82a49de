"""`RunResult`: the one currency of fsmc-mj.

`simulate` returns it, `load_log` rebuilds it from an MCAP file, metrics, reports
and plots take it. Every array is sampled once per control period: row ``k`` holds
the arm's state at ``t[k]`` (true, and as the controller measured it), the reference
at ``t[k]``, the torque the controller commanded from the measured state and the torque
the (possibly faulty) actuator applied during the following control period.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

#: Names of the (N, n) per-joint arrays, in the order recorders write them.
JOINT_ARRAYS: tuple[str, ...] = (
    "q",
    "qdot",
    "q_ref",
    "qdot_ref",
    "qddot_ref",
    "e",
    "edot",
    "tau_cmd",
    "tau_applied",
    "s",
    "disturbance",
    "fault_gain",
    "fault_offset",
)

#: Names of the (N, n) measured state, beside the true ``q``, ``qdot``: the controller's
#: view of the arm (`fsmc_mj.core.sensing`). The recorders write it for a run with a
#: sensor fault only (`fsmc_mj.core.recording.RunInfo.measured`).
MEASURED: tuple[str, ...] = ("q_measured", "qdot_measured")

#: Run statuses. ``diverged`` and ``interrupted`` carry the time in ``status_time``.
STATUSES: tuple[str, ...] = ("ok", "diverged", "interrupted")


@dataclass
class RunResult:
    """Sampled trajectories of one run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Simulation time of each sample, s.
    q, qdot : ndarray, shape (N, n)
        True joint angles (rad) and rates (rad/s) of the arm.
    q_ref, qdot_ref, qddot_ref : ndarray, shape (N, n)
        Reference :math:`q_d, \\dot q_d, \\ddot q_d`.
    e, edot : ndarray, shape (N, n)
        Tracking error :math:`e = q_d - q` (the paper's sign) and its rate.
    tau_cmd : ndarray, shape (N, n)
        Torque commanded by the controller, N·m.
    tau_applied : ndarray, shape (N, n)
        Joint torque the actuator applied (MuJoCo's ``qfrc_actuator``), N·m.
    s : ndarray, shape (N, n)
        The controller's sliding variable (zeros for controllers without one).
    disturbance : ndarray, shape (N, n)
        External generalized force ω of eq. (7), N·m.
    fault_gain, fault_offset : ndarray, shape (N, n)
        Active actuator gain ρ and offset :math:`T_{off}` per joint.
    fault_active : ndarray of bool, shape (N, F)
        Which of the scenario's F ``faults:`` entries is active in each control period
        (column i is entry i). Defaults to no fault entries, shape (N, 0).
    q_measured, qdot_measured : ndarray, shape (N, n)
        The joint angles and rates the controller measured (`fsmc_mj.core.sensing`):
        ``q`` and ``qdot`` through the sensor faults. Default to ``q`` and ``qdot``
        (exact sensing; also what `fsmc_mj.recorders.mcap_log.load_log` gives for a log
        without the measured state's channel).
    signals : dict of str to ndarray, shape (N, n)
        The per-joint signals the controller reported each period, by name
        (`fsmc_mj.core.controllers.Controller.signals`, e.g. an observer's estimate
        ``d_hat``); empty for a controller that reports none.
    status : str
        ``"ok"``, ``"diverged"`` or ``"interrupted"``.
    status_time : float or None
        Simulation time at which the run diverged or was interrupted.
    status_reason : str
        Human-readable cause of a non-``ok`` status.
    metrics : dict
        Filled by :func:`fsmc_mj.core.metrics.compute`.
    scenario_name : str
        Name of the scenario that produced the run.
    """

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    q_ref: np.ndarray
    qdot_ref: np.ndarray
    qddot_ref: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    tau_cmd: np.ndarray
    tau_applied: np.ndarray
    s: np.ndarray
    disturbance: np.ndarray
    fault_gain: np.ndarray
    fault_offset: np.ndarray
    fault_active: np.ndarray | None = None
    q_measured: np.ndarray | None = None
    qdot_measured: np.ndarray | None = None
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    status: str = "ok"
    status_time: float | None = None
    status_reason: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)
    scenario_name: str = ""

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.t.ndim != 1:
            raise ValueError(f"t must have shape (N,), got {self.t.shape}")
        if self.q.ndim != 2:
            raise ValueError(f"q must have shape (N, n), got {self.q.shape}")
        shape = (n, self.joints)
        for name in JOINT_ARRAYS:
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
        if self.q_measured is None:
            self.q_measured = self.q
        if self.qdot_measured is None:
            self.qdot_measured = self.qdot
        for name in MEASURED:
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        for name, arr in self.signals.items():
            if arr.shape != shape:
                raise ValueError(f"signal {name!r} must have shape {shape}, got {arr.shape}")
        if self.fault_active is None:
            self.fault_active = np.zeros((n, 0), dtype=bool)
        if self.fault_active.ndim != 2 or self.fault_active.shape[0] != n:
            raise ValueError(
                f"fault_active must have shape ({n}, F), got {self.fault_active.shape}"
            )
        if self.fault_active.dtype != bool:
            raise ValueError(f"fault_active must be boolean, got {self.fault_active.dtype}")
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @property
    def joints(self) -> int:
        """Number of joints n (columns of every per-joint array)."""
        return int(self.q.shape[1])

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def arrays(self) -> dict[str, np.ndarray]:
        """All sampled arrays by name: ``t``, every entry of `JOINT_ARRAYS`, ``fault_active``
        and the `MEASURED` state."""
        return {
            "t": self.t,
            **{name: getattr(self, name) for name in JOINT_ARRAYS},
            "fault_active": self.fault_active,
            **{name: getattr(self, name) for name in MEASURED},
        }

    @classmethod
    def empty(cls, joints: int, faults: int = 0, scenario_name: str = "") -> RunResult:
        """A run of no sample, for an arm of ``joints`` joints with ``faults`` entries."""
        return cls(t=np.zeros(0), **{name: np.zeros((0, joints)) for name in JOINT_ARRAYS},
                   fault_active=np.zeros((0, faults), dtype=bool), scenario_name=scenario_name)

    def window(self, start: int, stop: int) -> RunResult:
        """Samples ``start:stop`` as a new `RunResult` (status and metrics are not carried)."""
        rows = slice(start, stop)
        return RunResult(
            **{name: arr[rows] for name, arr in self.arrays().items()},
            signals={name: arr[rows] for name, arr in self.signals.items()},
            scenario_name=self.scenario_name,
        )

    @classmethod
    def concatenate(cls, parts: Sequence[RunResult]) -> RunResult:
        """Consecutive blocks of one run as one `RunResult` (status and metrics are not
        carried)."""
        if not parts:
            raise ValueError("concatenate needs at least one RunResult")
        arrays = [part.arrays() for part in parts]
        return cls(
            **{name: np.concatenate([a[name] for a in arrays]) for name in arrays[0]},
            signals={name: np.concatenate([part.signals[name] for part in parts])
                     for name in parts[0].signals},
            scenario_name=parts[0].scenario_name,
        )

    def equal_arrays(self, other: RunResult) -> bool:
        """True when every sampled array of ``other`` (its signals too) is bit-identical
        to ours (NaN equal to NaN: a signal is NaN where it is not known)."""
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name), equal_nan=True)
            for f in fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        ) and self.signals.keys() == other.signals.keys() and all(
            np.array_equal(array, other.signals[name], equal_nan=True)
            for name, array in self.signals.items())
