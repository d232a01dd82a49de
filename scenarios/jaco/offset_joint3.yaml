# The Jaco of jaco/healthy (same reference, same FSMC) with a constant offset on joint_3,
# the elbow, from t = 2 s: its motor applies u + 9.15 N·m, 30 % of the joint's 30.5 N·m
# torque limit (the limit clips the sum: the controller must cancel the offset).
# Run under another law with --set controller.kind=smc (or pd); every law runs with its
# default gains.
name: offset_joint3
description: "Kinova Jaco: offset of 9.15 N·m (30 % of its limit) on joint_3 (elbow) from 2 s, sinusoids about home"
duration: 4.0
timestep: 0.001
integrator: rk4
plant: {builtin: jaco}
initial: {from_reference: true}
reference:
  kind: sinusoid
  offset: [0.0, 2.356194490192345, 1.5707963267948966, 0.0, 0.0, 0.0]
  amplitude: [0.3, 0.2, 0.25, 0.4, 0.3, 0.4]
  frequency: [0.25, 0.3, 0.25, 0.25, 0.3, 0.25]
  phase: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
controller: {kind: fsmc, model: {kind: mujoco}}
faults:
  - {joint: joint_3, kind: offset, value: 9.15, start: 2.0}
disturbance: {kind: none}
metrics: {steady_state_from: 1.0}
