"""Tooling: `bench` measures the closed loop, recording, sweeps, the paper suite and the
fractional operators (``fsmc-mj bench``)."""
