"""The template reading: the bound-based laws, the gravity-sign plant and the profile."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fsmc_mj import load_scenario, paper, simulate
from fsmc_mj.cli import main
from fsmc_mj.core.controllers import TemplateFSMC, TemplateSMC, make_controller
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.model import PAPER, ModelParams, coriolis_matrix, gravity, mass_matrix
from fsmc_mj.core.plant import build_model, check_convention, model_check
from fsmc_mj.core.references import ReferenceSample, make_reference
from tests.conftest import SCENARIOS, base_scenario

TEMPLATE = ModelParams(gravity="template")
#: The template profile's plant, model and initial state, fault-free.
TEMPLATE_RUN = {
    "plant": {"gravity": "template"},
    "initial": {"q": [0.6, 0.5], "qdot": [0.3, 0.5]},
    "controller": {"kind": "template_smc", "model": {"gravity": "template"},
                   "true_model": {"gravity": "template"}},
}


def test_template_gravity_plant_matches_minus_g_of_eq8():
    for convention in ("eq7", "template"):
        assert check_convention(convention, states=200, seed=2).worst < 1e-9
    # Each plant fails against the other convention: the check can fail.
    flipped = build_model(load_scenario(base_scenario(plant={"gravity": "template"})))
    assert model_check(flipped, PAPER, states=20).gravity > 100
    assert flipped.opt.gravity[2] == pytest.approx(9.8)
    q = np.array([0.3, -0.4])
    assert np.allclose(gravity(q, TEMPLATE), -gravity(q, PAPER), rtol=0, atol=0)
    with pytest.raises(UserError, match="unknown convention"):
        check_convention("up")


def test_actuator_gain_scales_rows_of_every_term():
    q, qd = np.array([0.2, 0.7]), np.array([1.0, -2.0])
    scaled = dataclasses.replace(PAPER, actuator_gain=(0.5, 2.0))
    rows = np.array([[0.5], [2.0]])
    assert np.allclose(mass_matrix(q, scaled), rows * mass_matrix(q))
    assert np.allclose(coriolis_matrix(q, qd, scaled), rows * coriolis_matrix(q, qd))
    assert np.allclose(gravity(q, scaled), rows[:, 0] * gravity(q))
    # A batch of two states is not mistaken for a matrix.
    batch = np.stack([q, -q])
    assert np.allclose(gravity(batch, scaled), gravity(batch) * [0.5, 2.0])
    with pytest.raises(ValueError, match="gravity must be one of"):
        ModelParams(gravity="down")


def test_template_smc_is_the_textbook_law():
    ctrl = TemplateSMC(0.001, C=(20.0, 20.0), eta=(0.1, 0.1), nominal_scale=0.8)
    q, qd = np.array([0.6, 0.5]), np.array([0.3, 0.5])
    ref = ReferenceSample(np.array([1.0, 0.0]), np.array([0.0, np.pi]), np.array([0.0, 0.0]))
    tau, s = ctrl.compute(0.0, q, qd, ref)
    e, ed = ref.q - q, ref.qdot - qd
    a_r, v_r = ref.qddot + 20 * ed, ref.qdot + 20 * e
    m, b, g = mass_matrix(q), coriolis_matrix(q, qd), gravity(q)
    gamma = (np.abs(-0.2 * m) @ np.abs(a_r) + np.abs(-0.2 * b) @ np.abs(v_r)
             + np.abs(0.2 * g) + 0.1)
    assert np.allclose(s, ed + 20 * e)
    assert np.allclose(tau, 0.8 * (m @ a_r + b @ v_r + g) + gamma * np.sign(s), rtol=1e-13)
    # With the exact model Γ is the margin η alone.
    exact = TemplateSMC(0.001, nominal_scale=1.0)
    assert np.allclose(exact.bound(q, qd, a_r, v_r), 0.1)


def test_template_fsmc_adds_the_fractional_terms_k_and_tanh():
    ref = ReferenceSample(np.array([1.0, 0.0]), np.array([0.0, np.pi]), np.array([0.0, 0.0]))
    q, qd = np.array([0.6, 0.5]), np.array([0.3, 0.5])
    fsmc = TemplateFSMC(0.001, alpha=0.5, K=(0.0, 0.0), phi=(1.0, 1.0))
    tau, s = fsmc.compute(0.0, q, qd, ref)
    smc = TemplateSMC(0.001)
    _, s_smc = smc.compute(0.0, q, qd, ref)
    # At t = 0 the Caputo terms are zero: the surfaces agree; the switch is tanh.
    assert np.allclose(s, s_smc)
    m0, b0, g0 = smc.nominal(q, qd)
    a_r, v_r = ref.qddot + 20 * (ref.qdot - qd), ref.qdot + 20 * (ref.q - q)
    gamma = smc.bound(q, qd, a_r, v_r)
    assert np.allclose(tau, m0 @ a_r + b0 @ v_r + g0 + gamma * np.tanh(s))
    later = [fsmc.compute(k * 0.001, q - 0.01 * k, qd, ref)[1] for k in range(1, 20)]
    assert not np.allclose(later[-1], s_smc)  # D^α e now contributes


def test_template_smc_meets_its_lyapunov_bound_with_the_08_model():
    """ρ = 1, M0 = 0.8 M: V = ½ sᵀ M s never grows above V(0) and falls while
    reaching; once on the surface |s_i| stays within one period's switching
    (T·(|M⁻¹|(2Γ + |B s|))_i), so ė = −C e + s bounds |e_i| by that over C_i."""
    scenario = load_scenario(base_scenario(duration=5.0, **TEMPLATE_RUN))
    run = simulate(scenario)
    assert run.status == "ok"
    ctrl = make_controller(scenario.controller, scenario.period)
    reference = make_reference(scenario.reference)
    m = mass_matrix(run.q, TEMPLATE)
    lyapunov = 0.5 * np.einsum("ki,kij,kj->k", run.s, m, run.s)
    band = np.empty_like(run.s)
    for k, t in enumerate(run.t):
        ref = reference(t)
        gamma = ctrl.bound(run.q[k], run.qdot[k], ref.qddot + 20 * run.edot[k],
                           ref.qdot + 20 * run.e[k])
        b = coriolis_matrix(run.q[k], run.qdot[k], TEMPLATE)
        band[k] = scenario.period * (np.abs(np.linalg.inv(m[k])) @ (2 * gamma
                                                                   + np.abs(b @ run.s[k])))
    width = band.max(axis=0)
    reached = int(np.argmax(np.all(np.abs(run.s) < width, axis=1)))
    assert reached > 0 and run.t[reached] < 1.0
    assert lyapunov.max() <= lyapunov[0] * (1 + 1e-12)
    assert np.all(np.diff(lyapunov[: reached + 1]) < 0)
    assert np.all(np.abs(run.s[reached:]) <= width)
    steady = run.t >= 3.0
    assert np.all(np.abs(run.e[steady]).max(axis=0) <= width / 20.0)


@pytest.mark.parametrize(("controller", "message"), [
    ({"kind": "template_smc", "nominal_scale": 0}, "controller.nominal_scale: must be greater"),
    ({"kind": "template_smc", "model": {"gravity": "template"}},
     "true_model.gravity (eq7) must equal model.gravity (template)"),
    ({"kind": "template_fsmc", "alpha": 1.5}, "controller.alpha: must be in (0, 1)"),
    ({"kind": "template_smc", "eta": -1}, "controller.eta: must be >= 0"),
])
def test_bad_template_options_are_one_line_errors(controller, message):
    with pytest.raises(UserError) as info:
        load_scenario(base_scenario(controller=controller))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_template_profile_overrides_are_sourced_and_applied():
    profile = paper.load_profile("template")
    assert profile.reading == paper.Reading()
    sinusoid = load_scenario(SCENARIOS / "paper" / "cgf_60.yaml",
                             paper.cell_overrides(paper.Cell("table1", "CGF60", "fsmc"), profile))
    assert sinusoid.controller.kind == "template_fsmc"
    assert sinusoid.initial.q == (0.6, 0.5) and sinusoid.initial.qdot == (0.3, 0.5)
    assert sinusoid.plant.gravity == "template" and sinusoid.controller.model.gravity == "template"
    step = load_scenario(SCENARIOS / "paper" / "cdf_50.yaml",
                         paper.cell_overrides(paper.Cell("table2", "CDF50", "pd"), profile))
    assert step.controller.kind == "pd" and step.initial.q == (0.0, 0.0)
    assert step.controller.model.gravity == "template"
    assert all(len(v) > 20 for v in profile.sources.values())


def test_template_profile_runs_headless_and_writes_its_report(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["paper", "--profile", "template", "--no-figures", "--workers", "2",
              "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert info.value.code == 0, err
    assert "profile template" in out and "Table 2" in out
    report = (tmp_path / "report.md").read_text()
    assert "profile `template`" in report and "Fault-model reading: `paper_text`" in report
    assert "| CGF60 | SMC | joint1 | 0.073 |" in report


def test_unknown_reading_on_the_command_line_is_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["paper", "--profile", "template", "--reading", "nope"])
    _, err = capsys.readouterr()
    assert info.value.code == 2 and "unknown reading 'nope'" in err
    assert err.count("\n") == 1
