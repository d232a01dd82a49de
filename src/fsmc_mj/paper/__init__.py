"""The paper's experiments side by side with the paper's numbers.

Table 1 (constant gain faults, sinusoid references), Table 2 (constant deviation
faults, step references) and the two hardware extremes (Figs. 6, 7), each under
SMC, FSMC and the PD baseline, in one of three profiles:

- ``literal``: every value the paper states, every omitted value at the default
  documented in docs/reproduction.md (the scenario files as they are);
- ``calibrated``: the omitted values fitted to Tables 1 and 2 by
  ``fsmc-mj calibrate`` and stored in scenarios/paper/profiles/calibrated.yaml;
- ``template``: the textbook example the paper's model comes from
  (docs/paper-origin.md): its bound-based SMC, the same law with the
  paper's fractional terms as the FSMC, its gravity sign, initial state and
  0.8-scaled nominal model (scenarios/paper/profiles/template.yaml).

Every profile runs under a fault-model `Reading` (where ρ and T_off enter, how
"CGF x %" maps to ρ); its default is the paper's text, and ``--reading NAME``
picks one of `READINGS` (docs/reproduction.md "Fault-model readings").

A profile is named (``literal`` or a file in scenarios/paper/profiles/) or given as
the path of a profile file (what ``fsmc-mj calibrate --out`` writes).

The paper's values and the tolerances of ``--check`` live in
scenarios/paper/check/expected.yaml. Data flows one way: cells → runs (`simulate`) →
`build_report` (tables, claims) → `check` / writers / figures.

The modules: `experiments` (tables, columns, laws), `profiles` (profiles, readings,
expected values), `cells` (cells and their runs), `claims`, `report` (tables, check,
writers), `figures`, `calibrate` and `sensitivity`; this package gives their names.
"""

from __future__ import annotations

from fsmc_mj.paper.cells import (
    Cell,
    CellRun,
    all_cells,
    cell_groups,
    cell_overrides,
    reading_overrides,
    run_cells,
    run_replacing_logs,
)
from fsmc_mj.paper.claims import (
    CLAIMS,
    claims,
)
from fsmc_mj.paper.experiments import (
    CONTROLLERS,
    EXPERIMENTS,
    FAULT_KINDS,
    FIGURE_FILES,
    GROUPS,
    HARDWARE_METRICS,
    LABELS,
    LOG_MARKER,
    REPORT_FILES,
    paper_dir,
)
from fsmc_mj.paper.profiles import (
    READINGS,
    Expected,
    JointValues,
    LooserCell,
    Profile,
    Reading,
    load_expected,
    load_profile,
    profile_label,
    profile_names,
    reading_name,
    reading_named,
)
from fsmc_mj.paper.report import (
    REQUIRED_CLAIMS,
    TABLE_HEADER,
    build_report,
    check,
    hardware_rows,
    markdown,
    remove_figures,
    table_rows,
    write_generated_section,
    write_outputs,
    write_profile_section,
)

__all__ = [
    "CLAIMS",
    "CONTROLLERS",
    "EXPERIMENTS",
    "FAULT_KINDS",
    "FIGURE_FILES",
    "GROUPS",
    "HARDWARE_METRICS",
    "LABELS",
    "LOG_MARKER",
    "READINGS",
    "REPORT_FILES",
    "REQUIRED_CLAIMS",
    "TABLE_HEADER",
    "Cell",
    "CellRun",
    "Expected",
    "JointValues",
    "LooserCell",
    "Profile",
    "Reading",
    "all_cells",
    "build_report",
    "cell_groups",
    "cell_overrides",
    "check",
    "claims",
    "hardware_rows",
    "load_expected",
    "load_profile",
    "markdown",
    "paper_dir",
    "profile_label",
    "profile_names",
    "reading_name",
    "reading_named",
    "reading_overrides",
    "remove_figures",
    "run_cells",
    "run_replacing_logs",
    "table_rows",
    "write_generated_section",
    "write_outputs",
    "write_profile_section",
]
