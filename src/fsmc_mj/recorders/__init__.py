"""Recorders: the sinks of `fsmc_mj.core.recording.Recorder` that write a run as it is
produced (MCAP, Rerun), and what they share: `Pending` blocks, `log_time_ns`."""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.result import RunResult


def log_time_ns(t: np.ndarray) -> np.ndarray:
    """``round(t * 1e9)`` for each sample time: the MCAP log time and the Rerun
    ``sim_time`` of the sample, ns (int64)."""
    return np.rint(np.asarray(t) * 1e9).astype(np.int64)


class Pending:
    """The samples a recorder has taken and not yet written, in order.

    Both recorders write larger blocks than `simulate` hands them (an MCAP chunk, a
    batch of ``send_columns``); this holds the blocks in between.

    Parameters
    ----------
    n_faults : int
        Entries of the run's ``faults:`` list: every block's ``fault_active`` must
        have this many columns.
    """

    def __init__(self, n_faults: int) -> None:
        self.n_faults = n_faults
        self._blocks: list[RunResult] = []
        #: Samples held.
        self.count = 0

    def add(self, block: RunResult) -> None:
        """Take the samples of ``block`` (the next ones of the run)."""
        if not len(block):
            return
        if block.fault_active.shape[1] != self.n_faults:
            raise ValueError(f"fault_active has {block.fault_active.shape[1]} columns, "
                             f"the run has {self.n_faults} faults")
        self._blocks.append(block)
        self.count += len(block)

    def add_rest(self, result: RunResult, written: int) -> None:
        """Take the samples of the whole ``result`` that are neither ``written`` yet nor
        held (what `Recorder.finish` receives beyond the blocks it was given)."""
        held = written + self.count
        if len(result) > held:
            self.add(result.window(held, len(result)))

    def take(self, count: int | None = None) -> RunResult | None:
        """The first ``count`` samples held (all when None) as one block, or None if
        none are held; the rest stay."""
        if not self._blocks:
            return None
        merged = self._blocks[0] if len(self._blocks) == 1 else RunResult.concatenate(self._blocks)
        n = len(merged) if count is None else count
        rest = merged.window(n, len(merged))
        self._blocks = [rest] if len(rest) else []
        self.count = len(rest)
        return merged.window(0, n)
