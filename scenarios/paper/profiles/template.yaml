# The `template` reading of the paper (docs/reproduction.md "The template profile"):
# the paper's plant (eq. 8), references and C = 20 are those of the two-link example
# "SMC based on the model's upper bound" of J. Liu's textbook *Sliding Mode Control
# Design and MATLAB Simulation* (docs/paper-origin.md). This profile runs
# the paper's experiments with that example's details. Hand-written, not fitted:
# every value below is stated by the paper or by the example, except the FSMC's α and φ
# (see `sources`).
# `fsmc-mj paper --profile template` reads it.
name: template
description: the paper read through the textbook example its model comes from (bound-based SMC,
  the same law with the paper's fractional terms as FSMC, the example's gravity sign, initial
  state and 0.8-scaled nominal model); every value stated by the paper or the example, except
  α and φ, which neither gives (0.5 and 1, as in the literal profile)
overrides:
  all:
    plant.gravity: template
    controller.model.gravity: template
  sinusoid:
    initial.q: [0.6, 0.5]
    initial.qdot: [0.3, 0.5]
  smc:
    controller.kind: template_smc
    controller.true_model.gravity: template
  fsmc:
    controller.kind: template_fsmc
    controller.true_model.gravity: template
sources:
  plant.gravity: "textbook example: the plant is integrated as q̈ = M⁻¹(τ − B q̇ + w), w the printed G, i.e. the opposite sign to eq. (7)"
  controller.model.gravity: "the controllers compensate the gravity of the plant they run on (the example's −w0); PD likewise"
  initial.q, initial.qdot: "textbook example: [q1, q̇1, q2, q̇2] = [0.6, 0.3, 0.5, 0.5] (sinusoid runs; the step runs start at rest on the step's initial value, as in the literal profile)"
  controller.kind (SMC): "textbook example: τ = M0(q̈_d + C ė) + B0(q̇_d + C e) − w0 + Γ sign(s), s = ė + C e, with the paper's C = 20 (eq. 11) in place of the SMC's printed λ = 1"
  controller.kind (FSMC): "eq. (13) decoded by the example: the same law with the fractional surface s = ė + C e + D^α e (eq. 11), D^(1+α) e and D^α e added to the reference acceleration and velocity, K s (K = 5, eq. 16) and Γ tanh(s) (eq. 13)"
  controller.nominal_scale: "textbook example: M0 = 0.8 M, B0 = 0.8 B, w0 = 0.8 w (the template kinds' default)"
  controller.eta: "textbook example: the 0.1 added to Γ (the template kinds' default)"
  controller.true_model: "the model Γ's bound ΔM = M0 − M is taken against: eq. (8) with the paper's values (the template kinds' default), never read from MuJoCo"
  controller.alpha, controller.phi: "not given by the paper or the example: 0.5 and 1 as in the literal profile"
