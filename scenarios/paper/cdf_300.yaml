# Paper Table 2 / Fig. 4: constant deviation fault CDF 300 N·m on both actuators, unit step references (the step size is not given by the paper).
# Run under another law with: --set controller.kind=smc (or pd).
name: cdf_300
description: "Table 2 / Fig. 4: CDF 300 N·m on both joints, unit step on both joints"
duration: 5.0
timestep: 0.001
integrator: rk4
initial: {q: [0.0, 0.0], qdot: [0.0, 0.0]}
reference: {kind: step, initial: [0.0, 0.0], final: [1.0, 1.0], at: 0.0}
controller: {kind: fsmc}
faults:
  - {joint: joint1, kind: offset, value: 300.0, start: 0.0}
  - {joint: joint2, kind: offset, value: 300.0, start: 0.0}
disturbance: {kind: none}
metrics: {steady_state_from: 2.0, band: 0.05}
