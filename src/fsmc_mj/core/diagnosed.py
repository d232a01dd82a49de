"""Fault diagnosis around any controller, and active fault-tolerant control: the
scenario's ``diagnosis:`` section (docs/diagnosis.md).

`Diagnosed` wraps a controller. Each control period it steps a residual generator
(`fsmc_mj.core.observers`) with the measured state and the torque it issued in the
period before, runs a detector and the effectiveness estimator
(`fsmc_mj.core.diagnosis`) and reports their outputs as signals beside the inner
controller's own; with ``active: true`` it compensates the estimated fault. It reads
what a controller reads (the measured state, the reference, the nominal model), never
the simulator. `fsmc_mj.core.sim.prepare` wraps the scenario's controller with it
(`with_diagnosis`), so every engine runs it.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np

from fsmc_mj.core import scenario as sc
from fsmc_mj.core.controllers.base import Command, Controller, signals_of
from fsmc_mj.core.diagnosis import Cusum, EffectivenessEstimator, Threshold
from fsmc_mj.core.dynamics import DynamicsModel
from fsmc_mj.core.observers import DisturbanceObserver, MomentumObserver
from fsmc_mj.core.references import ReferenceSample

#: The signals `Diagnosed` adds to its inner controller's, in their order: the residual
#: r (N·m), the alarm (0 or 1), :math:`\hat\rho` and :math:`\hat T_{off}` (N·m; NaN
#: where not identifiable).
DIAGNOSIS_SIGNALS = ("residual", "alarm", "rho_hat", "offset_hat")
#: The least :math:`\hat\rho` active FTC divides by: a nearly dead actuator is driven
#: at most 1/RHO_MIN times harder, not without bound.
RHO_MIN = 0.2


def residual_rate(observer: str, gain: np.ndarray, model: DynamicsModel | None
                  ) -> np.ndarray:
    """K per joint (per row of ``gain``), 1/s: the rate of the residual's first-order
    filter :math:`\\dot r = K(\\tau_{un} - r)` for ``observer`` with ``gain``.

    The momentum observer's is its gain k. The NDOB's filter is
    :math:`\\dot e_d = -\\Lambda M(q)^{-1} e_d`, pose-dependent; its rate is taken at
    q = 0 as :math:`c_i / M_{ii}(0)` (exact for a joint the others do not couple to);
    ``model``, the nominal model, is needed for it only.
    """
    gain = np.asarray(gain, dtype=float)
    if observer == "momentum":
        return gain
    if model is None:
        raise ValueError("the NDOB's rate needs the nominal model")
    return gain / np.diagonal(model.mass_matrix(np.zeros(model.n)))


def make_detector(cfg: sc.DiagnosisConfig, shape: tuple[int, ...], period: float,
                  values: dict[str, np.ndarray] | None = None) -> Threshold | Cusum:
    """The detector of ``cfg`` for residuals of ``shape``, with its parameters from
    ``values`` (per-row arrays of a stacked wrapper) or ``cfg``."""
    given = {key: getattr(cfg, key) for key in sc.DETECTOR_KEYS[cfg.detector]}
    given.update(values or {})
    if cfg.detector == "threshold":
        return Threshold(shape, level=given["threshold"], slope=given["slope"])
    return Cusum(shape, drift=given["drift"], level=given["level"], period=period)


class Diagnosed(Controller):
    """A controller with fault diagnosis and, optionally, active FTC.

    Each period k, from the measured :math:`q_k, \\dot q_k` and the torque
    :math:`u_{k-1}` this wrapper issued in the period before (zero at k = 0):

    1. the residual :math:`r_k` (`MomentumObserver` or `DisturbanceObserver`, the
       wrapper's nominal model, the inner controller's);
    2. the alarm :math:`a_k` of the detector (`Threshold` or `Cusum`) on
       :math:`r_k` and the filtered command :math:`\\bar u_k`;
    3. the estimate :math:`\\hat\\rho_k, \\hat T_{off,k}` (`EffectivenessEstimator`);
    4. the inner controller's torque :math:`\\tau_k`; passive, :math:`u_k = \\tau_k`.
       Active (``active: true``), on each joint i that has raised an alarm at some
       period ≤ k (engaged for the rest of the run) and whose estimate is
       identifiable at k:

       .. math::

           u_{k,i} = \\frac{\\tau_{k,i} - \\hat T_{off,k,i}}
                          {\\mathrm{clip}(\\hat\\rho_{k,i},\\ \\rho_{min},\\ 1)}

       with :math:`\\rho_{min}` = `RHO_MIN`, so that the applied
       :math:`\\rho u + T_{off}` is :math:`\\tau` when the estimate is exact; elsewhere
       :math:`u_{k,i} = \\tau_{k,i}`.

    It reports the inner controller's signals, then `DIAGNOSIS_SIGNALS`. It stacks
    (`Controller.stack`) when its inner controllers do and its structure (observer,
    detector, estimator settings, ``active``) is equal; gains, thresholds and detector
    levels may differ per row.

    Parameters
    ----------
    inner : Controller
        The controller; its ``period`` and ``model`` are the wrapper's.
    cfg : DiagnosisConfig
        The scenario's ``diagnosis:`` section.

    Raises
    ------
    ValueError
        If the inner controller reports a signal named as one of `DIAGNOSIS_SIGNALS`.
    """

    def __init__(self, inner: Controller, cfg: sc.DiagnosisConfig) -> None:
        if not isinstance(getattr(inner, "model", None), DynamicsModel):
            raise ValueError(f"the observer runs on the controller's nominal model, and "
                             f"{type(inner).__name__} has none (a `model` attribute, a "
                             f"DynamicsModel)")
        super().__init__(inner.period, inner.model)
        own = self._inner_signals = signals_of(inner)
        if clash := set(own) & set(DIAGNOSIS_SIGNALS):
            raise ValueError(f"the controller reports {sorted(clash)}, the names of the "
                             f"diagnosis signals")
        self.inner, self.cfg = inner, cfg
        self.batchable = bool(getattr(inner, "batchable", False))
        self.signals = (*own, *DIAGNOSIS_SIGNALS)
        self.gains = ("gain", *sc.DETECTOR_KEYS[cfg.detector])
        self._set_gains(**{name: getattr(cfg, name) for name in self.gains})

    def _allocate(self) -> None:
        cfg, shape, period = self.cfg, self.shape, self.period
        observer = MomentumObserver if cfg.observer == "momentum" else DisturbanceObserver
        self._observer = observer(self.model, period, self.gain)
        self._detector = make_detector(cfg, shape, period,
                                       {key: getattr(self, key)
                                        for key in sc.DETECTOR_KEYS[cfg.detector]})
        self._estimator = EffectivenessEstimator(
            shape, residual_rate(cfg.observer, self.gain, self.model), period,
            cfg.estimator.forgetting, cfg.estimator.excitation)
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the diagnosis' memory (not the inner controller's)."""
        self._observer.reset()
        self._detector.reset()
        self._estimator.reset()
        shape = self.shape
        self._tau = np.zeros(shape)
        self._engaged = np.zeros(shape, dtype=bool)
        self._report = (np.zeros(shape), np.zeros(shape), np.full(shape, np.nan),
                        np.full(shape, np.nan))
        self._inner_report: tuple[np.ndarray, ...] = ()

    def reset(self) -> None:
        self.inner.reset()
        self.reset_state()

    def _stack_parts(self, controllers: Sequence[Controller]) -> None:
        inners = [c.inner for c in controllers]  # type: ignore[attr-defined]
        self.inner = type(inners[0]).stack(inners)

    def _structure(self) -> tuple[Hashable, ...]:
        cfg = self.cfg
        return (cfg.observer, cfg.detector, cfg.estimator, cfg.active, self.inner.batch_key())

    def compute(self, t: float, q: np.ndarray, qdot: np.ndarray,
                ref: ReferenceSample) -> Command:
        residual = self._observer.step(q, qdot, self._tau)
        estimator = self._estimator
        alarm = self._detector(residual, estimator.filtered)
        estimate = estimator.fold(residual)
        command = self.inner.compute(t, q, qdot, ref)
        if self._inner_signals:
            self._inner_report = tuple(self.inner.report())
        tau = np.asarray(command.tau, dtype=float)
        if self.cfg.active:
            self._engaged |= alarm
            use = self._engaged & estimate.identifiable
            with np.errstate(invalid="ignore"):  # NaN estimates sit in unused rows
                rho = np.clip(estimate.rho, RHO_MIN, 1.0)
                tau = np.where(use, (tau - estimate.offset) / rho, tau)
        estimator.advance(tau)
        self._tau = tau.copy()
        self._report = (residual, alarm.astype(float), estimate.rho, estimate.offset)
        return Command(tau, command.s)

    def report(self) -> tuple[np.ndarray, ...]:
        return (*self._inner_report, *self._report)


def with_diagnosis(controller: Controller, cfg: sc.DiagnosisConfig | None) -> Controller:
    """``controller`` wrapped in `Diagnosed` for a ``diagnosis:`` section, else itself."""
    return controller if cfg is None else Diagnosed(controller, cfg)
