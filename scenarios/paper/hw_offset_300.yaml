# Paper Fig. 7 analog (hardware extreme): constant deviation fault 300 N·m on both actuators, paper sinusoid references.
# Run under another law with: --set controller.kind=smc (or pd).
name: hw_offset_300
description: "Fig. 7 analog: offset 300 N·m on both joints"
duration: 10.0
timestep: 0.001
integrator: rk4
initial: {q: [1.0, 0.0], qdot: [0.0, 0.0]}
reference: {kind: paper_sinusoid}
controller: {kind: fsmc}
faults:
  - {joint: joint1, kind: offset, value: 300.0, start: 0.0}
  - {joint: joint2, kind: offset, value: 300.0, start: 0.0}
disturbance: {kind: none}
metrics: {steady_state_from: 3.0, band: 0.05}
