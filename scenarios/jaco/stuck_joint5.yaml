# The Jaco of jaco/healthy (same reference, same FSMC) with joint_5, the second wrist
# joint, stuck from t = 2 s: its motor keeps applying the torque of the period before
# onset (about -1.1 N·m, little more than the joint's 1 N·m friction loss), whatever the
# controller commands. Run under another law with --set controller.kind=smc (or pd);
# every law runs with its default gains.
name: stuck_joint5
description: "Kinova Jaco: joint_5 (wrist) stuck at its last torque from 2 s, sinusoids about home"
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
  - {joint: joint_5, kind: stuck, start: 2.0}
disturbance: {kind: none}
metrics: {steady_state_from: 1.0}
