# dm_control's Kinova Jaco (plant.builtin: jaco: torque motors limited to 30.5 N·m on
# joints 1-3 and 6.8 N·m on joints 4-6) tracking a sinusoid on every joint about its home
# pose (0, 3π/4, π/2, 0, 0, 0), starting on the reference. Amplitudes and frequencies keep
# every joint's reference speed (amplitude·2π·frequency) below the real arm's limits,
# 36°/s (0.628 rad/s) on joints 1-3 and 48°/s (0.838 rad/s) on joints 4-6: at most 27, 22,
# 23, 36, 32 and 36°/s. joint_6 turns a link of 1e-9 kg: its motion is its armature alone.
# The nominal model is the Jaco's own MJCF (controller.model.kind: mujoco; eq. 8 is the
# two-link arm's). Every law runs with its default gains:
#   --set controller.kind=smc    (lambda 1, k 1)
#   --set controller.kind=pd     (kp 400, kd 40)
# The FSMC's error (4e-3 rad) is what the joints' unmodelled friction loss leaves;
# --set controller.K=20 lowers it to 1.2e-3 rad.
name: healthy
description: "Kinova Jaco (dm_control) tracking sinusoids about its home pose, no fault"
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
faults: []
disturbance: {kind: none}
metrics: {steady_state_from: 1.0}
