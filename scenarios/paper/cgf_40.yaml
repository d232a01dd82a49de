# Paper Table 1 / Fig. 3: constant gain fault CGF 40 % on both actuators (read as a loss: rho = 1 - CGF = 0.6; see docs/reproduction.md).
# Run under another law with: --set controller.kind=smc (or pd).
name: cgf_40
description: "Table 1 / Fig. 3: CGF 40 % (rho = 0.6) on both joints, paper sinusoid references"
duration: 10.0
timestep: 0.001
integrator: rk4
initial: {q: [1.0, 0.0], qdot: [0.0, 0.0]}
reference: {kind: paper_sinusoid}
controller: {kind: fsmc}
faults:
  - {joint: joint1, kind: gain, value: 0.6, start: 0.0}
  - {joint: joint2, kind: gain, value: 0.6, start: 0.0}
disturbance: {kind: none}
metrics: {steady_state_from: 3.0, band: 0.05}
