# The paper's reported values (Appl. Sci. 2022, 12, 11908, Tables 1 and 2) and the
# tolerance each cell of the calibrated profile must meet in `fsmc-mj paper --check`.
#
# A cell passes when ours / paper lies in [1 / tolerance, tolerance].
# `exceptions` names every cell held to a looser tolerance, with the reason; a
# tolerance is never loosened anywhere else.
metric:
  table1: max_steady_error   # "Maximum errors (rad) at steady state"
  table2: band_entry_time    # "the time that errors first go beyond this [5 %] line" (s)
tolerance: 1.5
table1:
  CGF60: {SMC: {joint1: 0.073, joint2: 0.074}, FSMC: {joint1: 0.007, joint2: 0.015}}
  CGF40: {SMC: {joint1: 0.031, joint2: 0.033}, FSMC: {joint1: 0.002, joint2: 0.006}}
  CGF20: {SMC: {joint1: 0.017, joint2: 0.018}, FSMC: {joint1: 0.001, joint2: 0.001}}
table2:
  CDF50: {SMC: {joint1: 0.11, joint2: 0.12}, FSMC: {joint1: 0.04, joint2: 0.04}}
  CDF100: {SMC: {joint1: 0.11, joint2: 0.12}, FSMC: {joint1: 0.04, joint2: 0.04}}
  CDF200: {SMC: {joint1: 0.11, joint2: 0.12}, FSMC: {joint1: 0.03, joint2: 0.04}}
  CDF300: {SMC: {joint1: 0.11, joint2: 0.12}, FSMC: {joint1: 0.03, joint2: 0.04}}
exceptions: []
