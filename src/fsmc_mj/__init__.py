"""fsmc-mj: a MuJoCo testbench for fault-tolerant control of robot arms under faults.

The contract: ``load_scenario`` → ``simulate`` → `RunResult` (arrays, status, metrics);
``load_log`` rebuilds the `RunResult` of a run from its MCAP log.
"""

from fsmc_mj.core.errors import UserError
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import Scenario, load_scenario
from fsmc_mj.core.sim import simulate
from fsmc_mj.recorders.mcap_log import load_log

__all__ = [
    "RunResult", "Scenario", "UserError", "build_model", "load_log", "load_scenario", "simulate",
]
