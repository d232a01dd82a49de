# Model mismatch: a 5 kg point mass at the tip (plant.payload_mass) that the controller's
# nominal model (controller.model: the paper's eq. 8, for the arm without it) knows nothing
# about. The true eq. (8) coefficients of this plant are in docs/model.md (plant variants);
# give them to the controller to see the mismatch vanish:
#   fsmc-mj run scenarios/examples/payload_mismatch.yaml \
#     --set 'controller.model={v: 18.3, q01: 24.2925, q02: 17.5, gc1: 20, gc2: 17.5}'
# Under the other laws: --set controller.kind=pd (or smc).
name: payload_mismatch
description: "5 kg payload at the tip, unknown to the FSMC's nominal model; paper sinusoid references"
duration: 10.0
timestep: 0.001
integrator: rk4
initial: {q: [1.0, 0.0], qdot: [0.0, 0.0]}
reference: {kind: paper_sinusoid}
controller: {kind: fsmc}
plant: {payload_mass: 5.0}
faults: []
disturbance: {kind: none}
metrics: {steady_state_from: 3.0, band: 0.05}
