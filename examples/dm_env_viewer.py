"""Watch a scenario in dm_control's interactive viewer, the FSMC (or the scenario's law) driving.

``dm_control.viewer.launch(env, policy)`` opens a window, so it needs a display (X11
or Wayland, with OpenGL); without one this script exits with a one-line message. In
the viewer: space pauses, backspace restarts the episode (the policy resets the
controller), the right panel shows the physics.

    python examples/dm_env_viewer.py [SCENARIO.yaml] [--set controller.kind=smc ...]
"""

from __future__ import annotations

import os

from _common import scenario_env_policy


def main() -> None:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SystemExit("dm_env_viewer: no display (DISPLAY/WAYLAND_DISPLAY unset): "
                         "run examples/dm_env_headless.py instead")
    _, env, policy = scenario_env_policy("dm_env_viewer", __doc__.splitlines()[0])
    from dm_control import viewer

    viewer.launch(env, policy=policy)


if __name__ == "__main__":
    main()
