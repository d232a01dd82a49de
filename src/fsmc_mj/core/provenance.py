"""Where a run came from: package versions and the git commit, for log metadata."""

from __future__ import annotations

import functools
import subprocess
from importlib import metadata as importlib_metadata
from pathlib import Path

import mujoco
import numpy as np


def version() -> str:
    """fsmc_mj's installed version ('unknown' when run from an uninstalled tree)."""
    try:
        return importlib_metadata.version("fsmc-mj")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def git_commit() -> str:
    """The commit of the source tree fsmc_mj runs from, or 'unknown'."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def metadata() -> dict[str, str]:
    """Versions and commit as strings."""
    return {
        "fsmc_mj_version": version(),
        "mujoco_version": mujoco.__version__,
        "numpy_version": np.__version__,
        "git_commit": git_commit(),
    }
