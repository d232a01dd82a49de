# Paper Fig. 6 analog (hardware extreme): actuators deliver 80 % of the commanded torque (rho = 0.8), paper sinusoid references.
# Run under another law with: --set controller.kind=smc (or pd).
name: hw_gain_80
description: "Fig. 6 analog: output torque 80 % (rho = 0.8) on both joints"
duration: 10.0
timestep: 0.001
integrator: rk4
initial: {q: [1.0, 0.0], qdot: [0.0, 0.0]}
reference: {kind: paper_sinusoid}
controller: {kind: fsmc}
faults:
  - {joint: joint1, kind: gain, value: 0.8, start: 0.0}
  - {joint: joint2, kind: gain, value: 0.8, start: 0.0}
disturbance: {kind: none}
metrics: {steady_state_from: 3.0, band: 0.05}
