"""Shared test helpers."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from fsmc_mj.core.recording import RunInfo

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
MODEL_PATH = ROOT / "models" / "two_link.xml"
#: The joints of the paper's arm (MODEL_PATH), in the order of its columns.
PAPER_JOINTS = ("joint1", "joint2")
#: An arm of three joints, joint1..joint3, for the tests of arms other than the paper's.
THREE_LINK_PATH = ROOT / "tests" / "models" / "three_link.xml"


def cli(*argv: Any) -> tuple[int, str, str]:
    """``fsmc-mj ARGV`` in-process: (exit code, stdout, stderr)."""
    from fsmc_mj.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    code = info.value.code
    return code if isinstance(code, int) else 1, out.getvalue(), err.getvalue()


def quat_matrix(quat_wxyz) -> np.ndarray:
    """The 3x3 rotation matrix of a w, x, y, z quaternion (MuJoCo's convention)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, dtype=float))
    return mat.reshape(3, 3)


def make_run_info(fault_labels: tuple[str, ...] = (), model_path: Path = MODEL_PATH,
                  **metadata: str) -> RunInfo:
    """A RunInfo for recorder tests, on the arm of ``model_path`` (the real arm), with the
    given metadata."""
    mjcf = model_path.read_text()
    return RunInfo(
        scenario_name="unit test",
        scenario_text="name: unit test\n",
        resolved_yaml="name: unit test\nduration: 3.0\n",
        mjcf_xml=mjcf,
        model=mujoco.MjModel.from_xml_string(mjcf),
        seed=42,
        metadata={"git_commit": "0123abc", **metadata},
        fault_labels=fault_labels,
    )


def base_scenario(**changes) -> dict:
    """A short fault-free scenario as a mapping; keyword arguments replace top-level keys."""
    doc = {
        "name": "test",
        "duration": 2.0,
        "timestep": 0.001,
        "initial": {"q": [1.0, 0.0], "qdot": [0.0, 0.0]},
        "reference": {"kind": "paper_sinusoid"},
        "controller": {"kind": "pd"},
    }
    doc.update(changes)
    return doc


@pytest.fixture
def scenario_dir() -> Path:
    return SCENARIOS
