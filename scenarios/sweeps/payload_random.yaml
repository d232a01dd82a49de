# FSMC robustness to an unknown tip payload and joint friction (model mismatch: the
# controller's nominal model knows neither): 40 random draws, seeded.
#   fsmc-mj sweep scenarios/sweeps/payload_random.yaml --plot --metric joint1.rmse
description: "FSMC over random payloads and joint friction (model mismatch)"
base: examples/payload_mismatch
overrides:
  duration: 2.0
  metrics.steady_state_from: 1.0
axes:
  - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 10.0}
  - {key: plant.joint_friction, distribution: loguniform, low: 0.01, high: 5.0}
samples: 40
seed: 7
