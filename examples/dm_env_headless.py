"""Run one dm_env episode with the scenario's FSMC as the policy, under an actuator fault.

The scenario is the paper's CGF 60 % (both actuators keep 40 % of the torque) unless a
file is given; ``--set`` overrides keys as in ``fsmc-mj run``. Prints the episode's
return (sum of the rewards −‖e‖²) and the largest tracking error.

    python examples/dm_env_headless.py [SCENARIO.yaml] [--set controller.kind=smc ...]
"""

from __future__ import annotations

import numpy as np
from _common import scenario_env_policy


def main() -> None:
    scenario, env, policy = scenario_env_policy("dm_env_headless", __doc__.splitlines()[0])
    step = env.reset()
    episode_return, max_error = 0.0, 0.0
    while not step.last():
        step = env.step(policy(step))
        episode_return += step.reward
        error = step.observation["q_d"] - step.observation["q"]
        max_error = max(max_error, float(np.abs(error).max()))
    print(f"{scenario.name}: {scenario.description}")
    print(f"{scenario.controller.kind}: return {episode_return:.6g} over "
          f"{step.observation['t'][0]:g} s, max |e| {max_error:.4g} rad")


if __name__ == "__main__":
    main()
