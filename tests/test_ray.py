"""`--executor ray`: the same table as the local executor, on a local Ray instance."""

from __future__ import annotations

import os

import ray

from fsmc_mj.sweep import run_sweep
from tests.test_sweep import ENGINES, write


def test_a_sweep_on_local_ray_writes_the_table_of_the_local_executor(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local instance of 2 CPUs
    path = write(tmp_path, ENGINES)
    local = run_sweep(path, workers=2, out_dir=tmp_path / "local")
    on_ray = run_sweep(path, workers=2, out_dir=tmp_path / "ray", executor="ray")
    assert on_ray.read_bytes() == local.read_bytes()
    assert not ray.is_initialized()  # the instance it started is shut down
    single = run_sweep(path, workers=2, out_dir=tmp_path / "ray-single", executor="ray",
                       engine="single")
    assert single.read_bytes() == local.read_bytes()
    assert os.listdir(tmp_path / "ray") == os.listdir(tmp_path / "local")
