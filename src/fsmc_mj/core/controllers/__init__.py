"""Controllers: SMC (eq. 10), FSMC (eq. 11–16), computed-torque PD, the textbook
template's bound-based laws (`template`), the sliding-mode baselines (super-twisting,
nonsingular fast terminal and adaptive-gain SMC), the fractional-order PID (`fopid`), SMC
with a nonlinear disturbance observer (`ndob_smc`), and the interface.

`make_controller` builds one from a scenario's ``controller:`` section; a user's
own controller subclasses `Controller`.
"""

from __future__ import annotations

from pathlib import Path

from fsmc_mj.core import scenario as sc
from fsmc_mj.core.controllers.adaptive_smc import AdaptiveSMC
from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.controllers.fopid import FractionalPID
from fsmc_mj.core.controllers.fsmc import FSMC
from fsmc_mj.core.controllers.ndob_smc import NdobSMC
from fsmc_mj.core.controllers.pd import PD
from fsmc_mj.core.controllers.smc import SMC
from fsmc_mj.core.controllers.super_twisting import SuperTwisting
from fsmc_mj.core.controllers.template import TemplateFSMC, TemplateSMC
from fsmc_mj.core.controllers.terminal_smc import TerminalSMC
from fsmc_mj.core.dynamics import nominal_model

__all__ = ["FSMC", "PD", "SMC", "AdaptiveSMC", "Command", "Controller", "FractionalPID",
           "NdobSMC", "SuperTwisting", "TemplateFSMC", "TemplateSMC", "TerminalSMC",
           "make_controller"]


def make_controller(cfg: sc.ControllerConfig, period: float, mjcf: Path | None = None
                    ) -> Controller:
    """The controller for a scenario's ``controller:`` section.

    ``mjcf`` is the file of a ``controller.model.kind: mujoco`` nominal model
    (`fsmc_mj.core.scenario.Scenario.nominal_mjcf`; `fsmc_mj.core.dynamics.nominal_model`).
    """
    model = nominal_model(cfg.model, mjcf)
    match cfg:
        case sc.SmcConfig():
            return SMC(period, lam=cfg.lambda_, k=cfg.k, model=model)
        case sc.FsmcConfig():
            return FSMC(
                period,
                alpha=cfg.alpha,
                C=cfg.C,
                K=cfg.K,
                epsilon=cfg.epsilon,
                phi=cfg.phi,
                method=cfg.fractional.method,
                derivative=cfg.fractional.derivative,
                options=cfg.fractional.options,
                model=model,
            )
        case sc.PdConfig():
            return PD(period, kp=cfg.kp, kd=cfg.kd, model=model)
        case sc.TemplateFsmcConfig():
            return TemplateFSMC(
                period, alpha=cfg.alpha, C=cfg.C, K=cfg.K, eta=cfg.eta, phi=cfg.phi,
                method=cfg.fractional.method, derivative=cfg.fractional.derivative,
                options=cfg.fractional.options, nominal_scale=cfg.nominal_scale,
                model=model, true_model=nominal_model(cfg.true_model),
            )
        case sc.TemplateSmcConfig():
            return TemplateSMC(period, C=cfg.C, eta=cfg.eta, nominal_scale=cfg.nominal_scale,
                               model=model, true_model=nominal_model(cfg.true_model))
        case sc.SuperTwistingConfig():
            return SuperTwisting(period, lam=cfg.lambda_, k1=cfg.k1, k2=cfg.k2, model=model)
        case sc.TerminalSmcConfig():
            return TerminalSMC(period, gamma1=cfg.gamma1, gamma2=cfg.gamma2, k1=cfg.k1,
                               k2=cfg.k2, kappa=cfg.kappa, eta=cfg.eta, model=model)
        case sc.AdaptiveSmcConfig():
            return AdaptiveSMC(period, lam=cfg.lambda_, k0=cfg.k0, k_max=cfg.k_max,
                               gamma=cfg.gamma, epsilon=cfg.epsilon, phi=cfg.phi, model=model)
        case sc.FopidConfig():
            return FractionalPID(period, lam=cfg.lambda_, mu=cfg.mu, kp=cfg.kp, ki=cfg.ki,
                                 kd=cfg.kd, method=cfg.fractional.method,
                                 options=cfg.fractional.options, model=model)
        case sc.NdobSmcConfig():
            return NdobSMC(period, C=cfg.C, K=cfg.K, epsilon=cfg.epsilon, phi=cfg.phi,
                           observer=cfg.observer, model=model)
    raise TypeError(f"unknown controller config {cfg!r}")
