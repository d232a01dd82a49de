"""The controller interface shared by SMC, FSMC, PD and user controllers."""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Hashable, Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.references import ReferenceSample


class Command(NamedTuple):
    """What a controller returns each control period.

    ``tau``: commanded joint torques, shape ``controller.shape`` ((n,), or
    (batch, n) for a stacked controller). ``s``: the sliding variable (zeros for
    controllers without one), same shape.
    """

    tau: np.ndarray
    s: np.ndarray


class Controller(ABC):
    """A joint-torque controller, called once per control period.

    Subclasses implement `compute`; state that must persist between periods
    (fractional memory) lives in the object and is cleared by `reset`. A
    controller sees only the measured state, the reference and its own nominal
    model `model` (`fsmc_mj.core.dynamics.DynamicsModel`: by default the paper's eq. 8),
    never the simulator's internals.

    The laws of fsmc-mj are also vectorised over a leading batch axis: their
    per-joint gains (`gains`) may have shape (batch, n) (n = ``model.n`` joints), and
    `compute` then takes ``q`` and ``qdot`` of shape (batch, n) and returns torques of
    that shape. Row
    ``b`` is the controller built with row ``b`` of each gain, computed with the
    same floating-point operations; `stack` builds one from single controllers
    (the batched engine, `fsmc_mj.core.batch`).

    Parameters
    ----------
    period : float
        Control period, s: the scenario's (`fsmc_mj.core.sim.check_controller`), since the
        gains and fractional memory are discretised for it.
    model : DynamicsModel
        The controller's nominal model.
    """

    #: Whether `stack` can combine this controller with others (user controllers: no).
    batchable: bool = False
    #: Names of the per-joint gain attributes, shape (n,) or (batch, n).
    gains: ClassVar[tuple[str, ...]] = ()
    #: Names of the per-joint signals the controller reports each period (`report`),
    #: which every engine records (``RunResult.signals``) and the recorders write.
    signals: ClassVar[tuple[str, ...]] = ()

    def __init__(self, period: float, model: DynamicsModel = PAPER_DYNAMICS) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self.period = float(period)
        self.model = model
        #: Shape of q, qdot and of the torque: (n,), or (batch, n) when stacked.
        self.shape: tuple[int, ...] = (model.n,)

    @abstractmethod
    def compute(
        self, t: float, q: np.ndarray, qdot: np.ndarray, ref: ReferenceSample
    ) -> Command:
        """Torque for the control period starting at time ``t``."""

    def reset(self) -> None:  # noqa: B027 - stateless controllers need no reset
        """Forget all memory (start of a new run)."""

    def report(self) -> tuple[np.ndarray, ...]:
        """The `signals` of the last `compute`, in their order, each of shape `shape`
        (none unless the controller names some)."""
        return ()

    def torque_for(self, q: np.ndarray, qdot: np.ndarray, accel: np.ndarray) -> np.ndarray:
        """τ = M(q) a + b(q, q̇) − f_p(q, q̇) from the nominal model
        (`fsmc_mj.core.dynamics.DynamicsModel.computed_torque`)."""
        return self.model.computed_torque(q, qdot, accel)

    # ------------------------------------------------------------------ batching

    def _set_gains(self, **values: Any) -> None:
        """Store the per-joint gains and derive `shape` from them.

        A gain of one value per joint (shape (n,)) is shared by every row; a gain of
        shape (batch, n) gives each row its own. Then `_allocate` sizes the state.
        """
        n = self.model.n
        arrays = {}
        for name, value in values.items():
            array = np.asarray(value, dtype=float)
            arrays[name] = array.reshape(n) if array.ndim <= 1 else array
        shape = np.broadcast_shapes(*(a.shape for a in arrays.values()))
        if len(shape) > 2 or shape[-1:] != (n,):
            raise ValueError(f"gains must have shape ({n},) or (batch, {n}), got {shape}")
        self.shape = shape
        for name, array in arrays.items():
            setattr(self, name, np.broadcast_to(array, shape).copy())
        self._allocate()

    def _allocate(self) -> None:  # noqa: B027 - stateless controllers hold no state
        """Size the state that persists between periods for `shape`."""

    def _stack_parts(self, controllers: Sequence[Controller]) -> None:  # noqa: B027
        """Stack what the controllers hold besides their `gains` (a wrapper: its inner
        controllers), on the copy of the first that `stack` returns, before its gains
        are set; plain laws hold nothing else."""

    def _structure(self) -> tuple[Hashable, ...]:
        """What, besides `gains`, must be equal for controllers to be stacked."""
        return ()

    def batch_key(self) -> tuple[Hashable, ...]:
        """Controllers with equal keys can be combined by `stack`."""
        return (type(self), self.period, self.model, *self._structure())

    @classmethod
    def stack(cls, controllers: Sequence[Controller]) -> Controller:
        """One controller whose row ``b`` is ``controllers[b]``.

        Parameters
        ----------
        controllers : sequence of Controller
            Single (shape (n,)) controllers of one `batchable` class with equal
            `batch_key`.

        Returns
        -------
        Controller
            Of shape (len(controllers), n), freshly reset.

        Raises
        ------
        ValueError
            If the controllers cannot be stacked.
        """
        first = controllers[0]
        key = first.batch_key()
        if not first.batchable or any(
            len(c.shape) != 1 or c.batch_key() != key for c in controllers
        ):
            raise ValueError("only single controllers of one batchable kind and structure "
                             "can be stacked")
        stacked = copy.copy(first)
        stacked._stack_parts(controllers)
        stacked._set_gains(**{name: np.stack([getattr(c, name) for c in controllers])
                              for name in first.gains})
        stacked.reset()
        return stacked


def signals_of(controller: Controller) -> tuple[str, ...]:
    """The names of the signals ``controller`` reports (`Controller.signals`); none for a
    user's object that only has `Controller.compute` and `Controller.reset`."""
    return tuple(getattr(controller, "signals", ()))
