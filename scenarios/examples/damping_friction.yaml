# Unmodelled joint losses: viscous damping (plant.joint_damping, N·m·s/rad) and dry
# friction (plant.joint_friction, N·m, MuJoCo's frictionloss) in both joints, which the
# controller's nominal model (eq. 8) does not contain: the sliding-mode terms must absorb them.
# Compare with the loss-free plant: --set plant.joint_damping=0 --set plant.joint_friction=0
name: damping_friction
description: "Joint damping [5, 2] N·m·s/rad and friction [10, 5] N·m unknown to the FSMC; paper sinusoid references"
duration: 10.0
timestep: 0.001
integrator: rk4
initial: {q: [1.0, 0.0], qdot: [0.0, 0.0]}
reference: {kind: paper_sinusoid}
controller: {kind: fsmc}
plant: {joint_damping: [5.0, 2.0], joint_friction: [10.0, 5.0]}
faults: []
disturbance: {kind: none}
metrics: {steady_state_from: 3.0, band: 0.05}
