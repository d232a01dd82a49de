"""What both dm_env examples share: the command line and building env and policy."""

from __future__ import annotations

import argparse
from pathlib import Path

from fsmc_mj import Scenario, UserError, load_scenario
from fsmc_mj.core.controllers import make_controller
from fsmc_mj.env import make_env, policy_from

DEFAULT = Path(__file__).resolve().parents[1] / "scenarios" / "paper" / "cgf_60.yaml"


def scenario_env_policy(prog: str, description: str) -> tuple[Scenario, object, object]:
    """Parse ``[SCENARIO.yaml] [--set KEY=VALUE ...]``; return the scenario, its dm_env
    environment and its controller as a policy (one-line exit on bad input)."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("scenario", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a scenario key")
    args = parser.parse_args()
    try:
        scenario = load_scenario(args.scenario, args.overrides)
        env = make_env(scenario)
    except UserError as exc:
        raise SystemExit(f"{prog}: error: {exc}") from None
    return scenario, env, policy_from(make_controller(scenario.controller, scenario.period),
                                      scenario)
