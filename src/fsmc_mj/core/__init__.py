"""The core: one run of one arm, from its scenario to its result.

Configuration and scenario schema (`scenario`, `yamlfiles`), the plant (`arm`, `plant`,
`model` for the paper's eq. 8), the controller's own models (`dynamics`), references,
disturbances, fractional operators, controllers, faults, the control period
(`period`), `sim` and `batch` that drive it, `result` and `metrics`, and what recorders
are told (`recording`). Below it nothing of fsmc-mj; above it recorders, studies, the
paper application and the CLI (docs/architecture.md).
"""
