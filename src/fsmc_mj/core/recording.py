"""What a run tells its recorders: `RunInfo` before the first sample, then blocks of
samples and the result, through the `Recorder` protocol.

The simulation loop knows only this protocol; it does not know MCAP or Rerun exist
(`fsmc_mj.recorders`). A run without recorders takes the same code path minus the sinks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import mujoco

from fsmc_mj.core.result import RunResult


@dataclass(frozen=True)
class RunInfo:
    """What a recorder needs to describe a run before its first sample."""

    scenario_name: str
    #: The scenario file exactly as given (None when built from a mapping).
    scenario_text: str | None
    #: The resolved scenario (every default filled in) as YAML.
    resolved_yaml: str
    #: The MJCF the plant was compiled from, and the compiled model.
    mjcf_xml: str
    model: mujoco.MjModel
    seed: int
    #: Free-form string metadata (versions, git commit, ...).
    metadata: dict[str, str] = field(default_factory=dict)
    #: One label per entry of the scenario's ``faults:`` list (columns of
    #: ``RunResult.fault_active``).
    fault_labels: tuple[str, ...] = ()
    #: Whether the run has a sensor fault: the recorders then write the measured state
    #: (``RunResult.q_measured``, ``qdot_measured``) beside the true one.
    measured: bool = False
    #: The names of the signals the controller reports (``RunResult.signals``), which the
    #: recorders write each on its own channel; none for most controllers.
    signals: tuple[str, ...] = ()


class Recorder(Protocol):
    """A sink for one run. ``simulate`` calls, in order: ``start`` once,
    ``write`` for each consecutive block of samples, then ``finish`` with the
    whole result (status and metrics filled) or ``abort`` on an exception."""

    def start(self, info: RunInfo) -> None: ...

    def write(self, chunk: RunResult) -> None: ...

    def finish(self, result: RunResult) -> None: ...

    def abort(self) -> None: ...
