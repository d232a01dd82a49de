"""Benchmark the online fractional operators: ``python benchmarks/bench_fractional.py``.

Prints µs per step (marginal cost at step n, see `fsmc_mj.bench_fractional`) and, with
``--json FILE``, writes the rows with the machine they were measured on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

from fsmc_mj import bench_fractional


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    parser.add_argument("--budget", type=float, default=20.0, help="seconds per cell")
    parser.add_argument("--quick", action="store_true", help="n up to 1e4 and 2 channels")
    args = parser.parse_args()
    sizes = (1_000, 10_000) if args.quick else (1_000, 10_000, 100_000, 600_000)
    channels = (2,) if args.quick else (2, 1000)
    rows = bench_fractional.run(sizes, channels, max_seconds_per_cell=args.budget)
    print(bench_fractional.format_table(rows))
    if args.json:
        machine = {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpu": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
        }
        with open(args.json, "w") as f:
            json.dump({"machine": machine, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
