# The Jaco of jaco/healthy (same reference, same FSMC) with a 50 % gain loss on joint_2,
# the shoulder, from t = 2 s: its motor applies ρ·u with ρ = 0.5. joint_2 lifts the whole
# arm, so the loss takes half its gravity torque. Run under another law with
# --set controller.kind=smc (or pd); every law runs with its default gains.
name: gain50_joint2
description: "Kinova Jaco: 50 % gain loss on joint_2 (shoulder) from 2 s, sinusoids about home"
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
  - {joint: joint_2, kind: gain, value: 0.5, start: 2.0}
disturbance: {kind: none}
metrics: {steady_state_from: 1.0}
