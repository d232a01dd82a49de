"""Scenario files: one YAML document describes one run, validated strictly.

`load_scenario` reads a file (or takes a mapping), applies ``--set`` style
overrides, validates every key with pydantic and returns a `Scenario` with every
default filled in. Any mistake raises `UserError` naming the file, the key path
and the line, e.g. ``cgf.yaml:7: controller.alpha: must be in (0, 1), got 1.5``.

Only ``yaml.safe_load``-level YAML is accepted (no Python object tags), with one
YAML 1.2 rule: ``1e-3`` is a float (`YamlLoader`).
"""

from __future__ import annotations

import difflib
import hashlib
import math
import re
import sys
import unicodedata
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args, get_origin

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    ModelWrapValidatorHandler,
    PrivateAttr,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from fsmc_mj.core.arm import (
    BUILTINS,
    ArmFacts,
    Builtin,
    default_model_path,
    file_facts,
    file_joints,
    file_ranges,
)
from fsmc_mj.core.conditions import parse as parse_condition
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.fractional import Derivative, Method
from fsmc_mj.core.model import PAPER, GravityConvention
from fsmc_mj.core.references import first_outside, make_reference, read_csv
from fsmc_mj.core.yamlfiles import apply_override, dotted, has_part, parse_yaml, read_text

# --------------------------------------------------------------------------- types


def _too_big(x: Any) -> bool:
    # A YAML integer can exceed any float; math.isfinite would raise OverflowError on it.
    return isinstance(x, int) and abs(x) > sys.float_info.max


def _finite(x: Any) -> Any:
    # bool is an int in Python; a YAML `true` in a number field is a mistake.
    if isinstance(x, bool):
        raise ValueError(f"must be a number, got {x!r}")
    if _too_big(x):  # not repr'd: it may have more digits than str() converts
        raise ValueError("must be finite, got an integer beyond the float range")
    if isinstance(x, int | float) and not math.isfinite(x):
        raise ValueError(f"must be finite, got {x!r}")
    return x


def plant_joints(info: ValidationInfo) -> tuple[str, ...]:
    """The plant's joint names a validation is for: ``context["joints"]``
    (`joint_context`), or the default plant's without a context."""
    joints = (info.context or {}).get("joints")
    if joints is not None:
        return joints
    return file_joints(default_model_path())


def joint_context(joints: Iterable[str],
                  ranges: Iterable[tuple[float, float] | None] | None = None) -> dict[str, Any]:
    """The pydantic validation context of a plant with the joints ``joints``: per-joint
    values get their length, fault joints their names, conditions their names;
    ``ranges`` (per joint, None for an unlimited one) bound ``initial.q`` and the
    reference."""
    return {"joints": tuple(joints), "ranges": None if ranges is None else tuple(ranges)}


def has_joints(joints: tuple[str, ...]) -> str:
    """``the plant has 3 joints (joint1, joint2, joint3)``, for messages."""
    return f"the plant has {len(joints)} joints ({', '.join(joints)})"


def _per_joint(x: Any, info: ValidationInfo) -> Any:
    """Per-joint values: a scalar applies to every joint, a list gives each (one per
    joint of the plant, in its MJCF's order)."""
    joints = plant_joints(info)
    if isinstance(x, list | tuple):
        if len(x) != len(joints):
            raise ValueError(f"{len(x)} values given, {has_joints(joints)}")
        return tuple(x)
    if isinstance(x, int | float) and not isinstance(x, bool):
        return (x,) * len(joints)
    raise ValueError(f"must be a number or a list of {len(joints)} numbers (one per joint: "
                     f"{', '.join(joints)}), got {x!r}")


class AtKey(ValueError):
    """A validator's mistake at ``keys`` below the key path it validates (a model
    validator that checks one of the section's keys); `validation_error` places it."""

    def __init__(self, keys: tuple[str, ...], message: str) -> None:
        super().__init__(message)
        self.keys = keys


Real = Annotated[float, BeforeValidator(_finite)]
#: One value per joint of the plant.
JointValues = Annotated[tuple[Real, ...], BeforeValidator(_per_joint)]
#: A `JointValues` key whose default (a scalar) is validated too, to get n values.
PerJoint = Annotated[JointValues, Field(validate_default=True)]


class Strict(BaseModel):
    """Base of every scenario section: unknown keys and type coercion are errors."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, populate_by_name=True)


def _positive_each(v: tuple[float, ...]) -> tuple[float, ...]:
    if min(v) <= 0:
        raise ValueError(f"must be > 0 for each joint, got {list(v)}")
    return v


def _nonneg_each(v: tuple[float, ...]) -> tuple[float, ...]:
    if min(v) < 0:
        raise ValueError(f"must be >= 0 for each joint, got {list(v)}")
    return v


# ------------------------------------------------------------------ initial state


class Initial(Strict):
    """Initial plant state; ``from_reference: true`` starts on the reference.

    ``q`` must lie inside the range of each limited joint (with the plant's joint
    ranges in the validation context, `joint_context`).
    """

    q: PerJoint = 0.0
    qdot: PerJoint = 0.0
    from_reference: bool = False

    @model_validator(mode="after")
    def _inside_ranges(self, info: ValidationInfo) -> Initial:
        ranges = (info.context or {}).get("ranges")
        if ranges is None or self.from_reference:
            return self
        for name, q, bounds, unit in zip(plant_joints(info), self.q, ranges, _units(info),
                                         strict=True):
            if bounds is not None and not bounds[0] <= q <= bounds[1]:
                raise AtKey(("q",), f"joint {name!r} starts at {q:.6g} {unit}, outside its "
                            f"range [{bounds[0]:.6g}, {bounds[1]:.6g}] {unit}")
        return self


def _units(info: ValidationInfo) -> tuple[str, ...]:
    """The unit of each plant joint's position in the validation context (rad when the
    context has no arm: a hinge)."""
    arm = (info.context or {}).get("arm")
    return arm.units if arm is not None else ("rad",) * len(plant_joints(info))


# --------------------------------------------------------------------- references


class PaperSinusoid(Strict):
    """The paper's references (section 4.2): q1d = cos(π t), q2d = sin(π t)."""

    kind: Literal["paper_sinusoid"]


class StepReference(Strict):
    """A step from ``initial`` to ``final`` at time ``at`` (s)."""

    kind: Literal["step"]
    initial: PerJoint = 0.0
    final: PerJoint = 1.0
    at: Real = Field(default=0.0, ge=0.0)


class SinusoidReference(Strict):
    """q_d = offset + amplitude·sin(2π·frequency·t + phase); frequency in Hz."""

    kind: Literal["sinusoid"]
    amplitude: PerJoint = 1.0
    frequency: PerJoint = 0.5
    phase: PerJoint = 0.0
    offset: PerJoint = 0.0


class ConstantReference(Strict):
    """A constant set point."""

    kind: Literal["constant"]
    value: PerJoint = 0.0


class MinJerkReference(Strict):
    """Minimum-jerk segments through joint-space ``waypoints`` (each per joint) reached
    at ``times`` (s, strictly increasing, the first ≥ 0): `fsmc_mj.core.references.MinJerk`."""

    kind: Literal["min_jerk"]
    waypoints: list[JointValues] = Field(min_length=2)
    times: list[Real] = Field(min_length=2)

    @model_validator(mode="after")
    def _one_time_each(self) -> MinJerkReference:
        if len(self.times) != len(self.waypoints):
            raise AtKey(("times",), f"{len(self.times)} times for {len(self.waypoints)} "
                        "waypoints: give one time per waypoint")
        if self.times[0] < 0:
            raise AtKey(("times", 0), f"must be >= 0, got {self.times[0]}")
        for i in range(1, len(self.times)):
            if self.times[i] <= self.times[i - 1]:
                raise AtKey(("times", i), f"must be after times.{i - 1} "
                            f"({self.times[i - 1]}), got {self.times[i]}: times must increase")
        return self


class CsvReference(Strict):
    """A table of q_d against t, interpolated by a cubic spline
    (`fsmc_mj.core.references.Tabulated`, `fsmc_mj.core.references.read_csv`).

    ``file``: the CSV file, relative to the scenario file. ``sha256``: its content's
    SHA-256 in hex (64 digits, either case); filled in when not given (the resolved
    scenario records which table it ran), refused when given and the file's content
    differs.
    """

    kind: Literal["csv"]
    file: str
    sha256: str | None = None
    _table: tuple[Any, Any] = PrivateAttr()

    @field_validator("sha256")
    @classmethod
    def _hex_digest(cls, v: str | None) -> str | None:
        if v is not None and not re.fullmatch(r"[0-9a-fA-F]{64}", v):
            raise ValueError(f"not a SHA-256 hex digest (64 hex digits), got {v!r}")
        return v

    @model_validator(mode="wrap")
    @classmethod
    def _read(cls, data: Any, handler: ModelWrapValidatorHandler[CsvReference],
              info: ValidationInfo) -> CsvReference:
        cfg = handler(data)
        try:
            path = beside(cfg.file, (info.context or {}).get("source"))
            content = path.read_bytes()
        except FileNotFoundError:
            raise AtKey(("file",), f"no such CSV file {str(path)!r}") from None
        except (OSError, ValueError) as exc:  # a folder, a NUL byte, no permission
            raise AtKey(("file",), f"cannot read the CSV file: {exc}") from None
        digest = hashlib.sha256(content).hexdigest()
        if cfg.sha256 is not None and cfg.sha256.lower() != digest:
            raise AtKey(("sha256",), f"{path} has SHA-256 {digest}: it is not the file "
                        "this scenario names")
        try:
            table = read_csv(content, path, plant_joints(info))
        except ValueError as exc:
            raise AtKey(("file",), str(exc)) from None
        cfg = cfg.model_copy(update={"sha256": digest})
        cfg._table = table
        return cfg

    @property
    def table(self) -> tuple[Any, Any]:
        """The file's times (m,) and values (m, n), joints in the plant's order."""
        return self._table


ReferenceConfig = Annotated[
    PaperSinusoid | StepReference | SinusoidReference | ConstantReference | MinJerkReference
    | CsvReference,
    Field(discriminator="kind"),
]

# -------------------------------------------------------------------- controllers


class NominalModel(Strict):
    """``kind: paper`` (the default): the controller's own eq. (8) coefficients
    (default: the paper's; `fsmc_mj.core.dynamics.PaperDynamics`)."""

    # Left out of the resolved scenario, which is then what it was before the key
    # existed: the sweeps' scenario hashes of every paper-kind run stay valid.
    kind: Literal["paper"] = Field(default="paper", exclude=True)
    # The paper's values live once, in fsmc_mj.core.model.PAPER.
    v: Real = PAPER.v
    q01: Real = PAPER.q01
    q02: Real = PAPER.q02
    gc1: Real = PAPER.gc1
    gc2: Real = PAPER.gc2
    g: Real = PAPER.g
    #: Sign convention of the gravity term the model assumes (`fsmc_mj.core.model.ModelParams`).
    gravity: GravityConvention = "eq7"


class MujocoNominalModel(Strict):
    """``kind: mujoco``: the controller's own MuJoCo model (`fsmc_mj.core.dynamics.MujocoDynamics`).

    ``mjcf``: the file, relative to the scenario file (default: the plant's own,
    ``plant.model``, without its ``plant:`` variants). ``mass_scale``, ``length_scale``
    and ``gravity`` (``template``, ``off``) edit it as the same ``plant:`` keys edit the
    plant.
    """

    kind: Literal["mujoco"]
    mjcf: str | None = None
    mass_scale: PerJoint = 1.0
    length_scale: PerJoint = 1.0
    gravity: GravityConvention = "eq7"

    _positive = field_validator("mass_scale", "length_scale")(_positive_each)

    @model_validator(mode="after")
    def _carried(self, info: ValidationInfo) -> MujocoNominalModel:
        # The plant's own MJCF (no ``mjcf``) is in the context: its scales are checked
        # as the plant's are. Another file is checked when the model is built.
        arm = (info.context or {}).get("arm")
        if self.mjcf is not None or arm is None:
            return self
        edits = PlantConfig.model_validate(
            {"mass_scale": self.mass_scale, "length_scale": self.length_scale},
            context=joint_context(arm.joints))
        refusal = edits.refusal(arm)
        if refusal is not None:
            raise AtKey((refusal[0],), refusal[1])
        return self


def _model_kind(value: Any) -> str:
    """The ``kind`` of a ``controller.model`` section; ``paper`` when not given."""
    return value.get("kind", "paper") if isinstance(value, dict) else value.kind


ControllerModel = Annotated[
    Annotated[NominalModel, Tag("paper")] | Annotated[MujocoNominalModel, Tag("mujoco")],
    Discriminator(_model_kind),
]


class SmcConfig(Strict):
    """Conventional SMC, eq. (9)–(10): s = ė + λe, switching gain k (paper: 1, 1)."""

    kind: Literal["smc"]
    lambda_: PerJoint = Field(default=1.0, alias="lambda")
    k: PerJoint = 1.0
    model: ControllerModel = NominalModel()

    _positive = field_validator("lambda_", "k")(_positive_each)


def _alpha_range(v: float) -> float:
    if not 0.0 < v < 1.0:
        raise ValueError(f"must be in (0, 1), got {v}")
    return v


def _plain_options(v: Any) -> Any:
    """A fractional operator's ``options``: names to numbers or lists of numbers."""
    if not isinstance(v, dict):
        raise ValueError(f"must be a mapping, got {v!r}")
    for key, value in v.items():
        if not isinstance(key, str):
            raise ValueError(f"option names must be strings, got {key!r}")
        items = value if isinstance(value, list) else [value]
        for item in items:
            if isinstance(item, bool) or not isinstance(item, int | float):
                raise ValueError(f"option {key!r} must be a number or a list of numbers")
            if _too_big(item) or not math.isfinite(item):
                raise ValueError(f"option {key!r} must be finite, got {item!r}")
    return v


class FractionalConfig(Strict):
    """How D^α e and D^(1+α) e are computed (see docs/fractional.md).

    ``derivative``: ``caputo`` computes D^(1+α) e as the Caputo derivative of
    order 1 + α; ``difference`` differentiates the D^α e output by a backward
    difference, which makes ṡ = −K s − ε tanh(s/φ) hold exactly even when
    ė(0) ≠ 0 (at the price of a t^(−α) torque spike at the start).
    ``options`` are passed to the operator (e.g. ``tol`` for soe, ``memory``
    for gl_short, ``band``/``order`` for oustaloup).
    """

    method: Method = "soe"
    derivative: Derivative = "caputo"
    options: dict[str, Any] = Field(default_factory=dict)

    _options = field_validator("options", mode="before")(_plain_options)


class FsmcConfig(Strict):
    """Fractional-order SMC, eq. (11)–(16), law derived consistently (docs/reproduction.md).

    s = ė + C e + D^α e;  τ = M[q̈_d + C ė + D^(1+α) e + K s + ε tanh(s/φ)] + B q̇ + G.
    Paper: C = 20 I, K = 5 I. α, ε and φ are not given by the paper: the defaults
    (α = 0.5, ε = 1 as the SMC's k, φ = 1 as the printed tanh(S2)) are ours.
    """

    kind: Literal["fsmc"]
    alpha: Real = 0.5
    C: PerJoint = 20.0
    K: PerJoint = 5.0
    epsilon: PerJoint = 1.0
    phi: PerJoint = 1.0
    fractional: FractionalConfig = FractionalConfig()
    model: ControllerModel = NominalModel()

    _alpha = field_validator("alpha")(_alpha_range)
    _positive = field_validator("C", "phi")(_positive_each)
    _nonneg = field_validator("K", "epsilon")(_nonneg_each)


class PdConfig(Strict):
    """Computed-torque PD baseline: τ = M[q̈_d + K_d ė + K_p e] + B q̇ + G.

    Defaults put both closed-loop poles at −20 rad/s (critically damped,
    the bandwidth of the FSMC's C = 20).
    """

    kind: Literal["pd"]
    kp: PerJoint = 400.0
    kd: PerJoint = 40.0
    model: ControllerModel = NominalModel()

    _nonneg = field_validator("kp", "kd")(_nonneg_each)


class TemplateSmcConfig(Strict):
    """The textbook template's bound-based SMC (`fsmc_mj.core.controllers.template`).

    s = ė + C e;  τ = M0 (q̈_d + C ė) + B0 (q̇_d + C e) + G0 + Γ sign(s), with the
    nominal model ``nominal_scale`` × ``model`` (template: 0.8) and
    Γ = |ΔM| |q̈_d + C ė| + |ΔB| |q̇_d + C e| + |ΔG| + ``eta`` computed from the
    model error against ``true_model`` (default: eq. 8 with the paper's values).
    """

    kind: Literal["template_smc"]
    C: PerJoint = 20.0
    eta: PerJoint = 0.1
    nominal_scale: Real = Field(default=0.8, gt=0.0)
    model: ControllerModel = NominalModel()
    true_model: ControllerModel = NominalModel()

    _positive = field_validator("C")(_positive_each)
    _nonneg = field_validator("eta")(_nonneg_each)

    @model_validator(mode="after")
    def _one_convention(self) -> TemplateSmcConfig:
        for key in ("model", "true_model"):
            if isinstance(getattr(self, key), MujocoNominalModel):
                # B0 v_r with v_r != q̇ needs B itself; MuJoCo's bias force is only B q̇.
                raise ValueError(f"{key}.kind mujoco: the template laws need the Coriolis "
                                 "matrix B(q, q̇) itself, which a MuJoCo model does not give; "
                                 "use kind paper")
        if self.true_model.gravity != self.model.gravity:
            raise ValueError(f"true_model.gravity ({self.true_model.gravity}) must equal "
                             f"model.gravity ({self.model.gravity}): Γ compares the two models")
        return self


class TemplateFsmcConfig(TemplateSmcConfig):
    """The template's law with the paper's fractional terms, K and tanh (eq. 11, 13).

    s = ė + C e + D^α e;  τ = M0 (q̈_d + C ė + D^(1+α) e) + B0 (q̇_d + C e + D^α e) + G0
    + K s + Γ tanh(s/φ).
    """

    kind: Literal["template_fsmc"]  # type: ignore[assignment]
    alpha: Real = 0.5
    K: PerJoint = 5.0
    phi: PerJoint = 1.0
    fractional: FractionalConfig = FractionalConfig()

    _alpha = field_validator("alpha")(_alpha_range)
    _phi = field_validator("phi")(_positive_each)
    _k = field_validator("K")(_nonneg_each)


class SuperTwistingConfig(Strict):
    """Super-twisting SMC (Levant 1993): s = ė + λe, v̇ = k2 sign(s);
    τ = M[q̈_d + λė + k1 |s|^½ sign(s) + v] + B q̇ + G (docs/controllers.md)."""

    kind: Literal["super_twisting"]
    lambda_: PerJoint = Field(default=20.0, alias="lambda")
    k1: PerJoint = 30.0
    k2: PerJoint = 300.0
    model: ControllerModel = NominalModel()

    _positive = field_validator("lambda_", "k1", "k2")(_positive_each)


class TerminalSmcConfig(Strict):
    """Nonsingular fast terminal SMC (Yang & Yang 2011):
    s = e + k1 |e|^γ1 sign(e) + k2 |ė|^γ2 sign(ė), 1 < γ2 < 2, γ1 > γ2, reaching law
    κ s + η sign(s) (docs/controllers.md)."""

    kind: Literal["terminal_smc"]
    gamma1: Real = 1.5
    gamma2: Real = 1.2
    k1: PerJoint = 1.0
    k2: PerJoint = 0.05
    kappa: PerJoint = 300.0
    eta: PerJoint = 0.1
    model: ControllerModel = NominalModel()

    _positive = field_validator("k2")(_positive_each)
    _nonneg = field_validator("k1", "kappa", "eta")(_nonneg_each)

    @field_validator("gamma2")
    @classmethod
    def _gamma2_range(cls, v: float) -> float:
        if not 1.0 < v < 2.0:
            raise ValueError(f"must be in (1, 2), got {v}")
        return v

    @model_validator(mode="after")
    def _gamma1_above_gamma2(self) -> TerminalSmcConfig:
        if not self.gamma1 > self.gamma2:
            raise AtKey(("gamma1",), f"must be greater than gamma2 ({self.gamma2}), "
                        f"got {self.gamma1}")
        return self


class AdaptiveSmcConfig(Strict):
    """Adaptive-gain SMC (Plestan et al. 2010): s = ė + λe,
    k̂' = γ |s| sign(|s| − ε) with k0 ≤ k̂ ≤ k_max, τ = M[q̈_d + λė + k̂ sat(s/φ)] + B q̇ + G
    (docs/controllers.md)."""

    kind: Literal["adaptive_smc"]
    lambda_: PerJoint = Field(default=20.0, alias="lambda")
    k0: PerJoint = 5.0
    k_max: PerJoint = 500.0
    gamma: PerJoint = 200.0
    epsilon: PerJoint = 0.005
    phi: PerJoint = 0.05
    model: ControllerModel = NominalModel()

    _positive = field_validator("lambda_", "phi")(_positive_each)
    _nonneg = field_validator("k0", "gamma", "epsilon")(_nonneg_each)

    @model_validator(mode="after")
    def _ceiling_above_start(self) -> AdaptiveSmcConfig:
        if any(high < low for low, high in zip(self.k0, self.k_max, strict=True)):
            raise AtKey(("k_max",), f"must be >= k0 ({list(self.k0)}) for each joint, "
                        f"got {list(self.k_max)}")
        return self


def _order_range(v: float) -> float:
    if not 0.0 < v <= 1.0:
        raise ValueError(f"must be in (0, 1], got {v}")
    return v


class FractionalOperator(Strict):
    """The operator of a PI^λD^μ's fractional terms (docs/fractional.md): ``method`` and
    its ``options``, as an FSMC's ``fractional:``."""

    method: Method = "soe"
    options: dict[str, Any] = Field(default_factory=dict)

    _options = field_validator("options", mode="before")(_plain_options)


class FopidConfig(Strict):
    """Fractional-order PID PI^λD^μ (Podlubny 1999) in computed-torque form:
    τ = M[q̈_d + K_p e + K_i D^(−λ) e + K_d D^μ e] + B q̇ + G, orders 0 < λ, μ ≤ 1
    (λ = μ = 1: the integer PID).

    Defaults: the PD's K_p = 400, K_d = 40 with K_i = 400 and λ = μ = 0.9.
    """

    kind: Literal["fopid"]
    lambda_: Real = Field(default=0.9, alias="lambda")
    mu: Real = 0.9
    kp: PerJoint = 400.0
    ki: PerJoint = 400.0
    kd: PerJoint = 40.0
    fractional: FractionalOperator = FractionalOperator()
    model: ControllerModel = NominalModel()

    _orders = field_validator("lambda_", "mu")(_order_range)
    _nonneg = field_validator("kp", "ki", "kd")(_nonneg_each)


class NdobSmcConfig(Strict):
    """SMC with a nonlinear disturbance observer (Chen et al. 2000, Mohammadi et al.
    2013): s = ė + C e; τ = M[q̈_d + C ė + K s + ε tanh(s/φ)] + B q̇ + G − d̂, with d̂
    the observer's estimate of the lumped joint torque disturbance (gain ``observer``,
    N·m·s/rad; joint i's time constant about M_ii/c_i).

    Defaults: the FSMC's C = 20, K = 5, ε = 1, φ = 1; observer gain 1000 (time
    constants 5–40 ms on the paper's arm).
    """

    kind: Literal["ndob_smc"]
    C: PerJoint = 20.0
    K: PerJoint = 5.0
    epsilon: PerJoint = 1.0
    phi: PerJoint = 1.0
    observer: PerJoint = 1000.0
    model: ControllerModel = NominalModel()

    _positive = field_validator("C", "phi", "observer")(_positive_each)
    _nonneg = field_validator("K", "epsilon")(_nonneg_each)


ControllerConfig = Annotated[
    SmcConfig | FsmcConfig | PdConfig | TemplateSmcConfig | TemplateFsmcConfig
    | SuperTwistingConfig | TerminalSmcConfig | AdaptiveSmcConfig | FopidConfig
    | NdobSmcConfig,
    Field(discriminator="kind"),
]

# ------------------------------------------------------------------------- faults

def _interval(x: Any) -> Any:
    if isinstance(x, list | tuple) and len(x) == 2:
        return tuple(x)
    raise ValueError(f"must be a list [t0, t1], got {x!r}")


Interval = Annotated[tuple[Real, Real], BeforeValidator(_interval)]


def _probability(v: float) -> float:
    if not 0.0 < v <= 1.0:
        raise ValueError(f"must be in (0, 1], got {v}")
    return v


#: A probability or a fraction of a period: in (0, 1].
Probability = Annotated[Real, AfterValidator(_probability)]


class _FaultWindow(Strict):
    """When a fault is on: inside [start, end) and, if ``when`` is given, while that
    state condition holds (docs/faults.md) — from its first true period to ``end``
    with ``latch: true``."""

    joint: str
    start: Real = Field(default=0.0, ge=0.0)
    end: Real | None = None
    when: str | None = None
    latch: bool = False
    _joint_index: int = PrivateAttr()

    @model_validator(mode="after")
    def _window(self) -> _FaultWindow:
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end must be after start ({self.start}), got {self.end}")
        return self

    @model_validator(mode="after")
    def _place(self, info: ValidationInfo) -> _FaultWindow:
        self._joint_index = plant_joints(info).index(self.joint)
        return self

    @property
    def joint_index(self) -> int:
        """Where ``joint`` is in the plant's joints (those it was validated for): the
        index of its actuator and of its column in every per-joint array."""
        return self._joint_index

    @field_validator("joint")
    @classmethod
    def _plant_joint(cls, v: str, info: ValidationInfo) -> str:
        joints = plant_joints(info)
        if v not in joints:
            raise ValueError(f"must be one of the plant's joints ({', '.join(joints)}), "
                             f"got {v!r}")
        return v

    @field_validator("when")
    @classmethod
    def _condition(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is not None:
            parse_condition(v, len(plant_joints(info)))  # a ValueError naming what it expected
        return v


#: Where a gain fault's ρ enters (docs/faults.md "Fault-model readings"): ``applied``
#: the applied torque (the paper's text), ``model`` the controller's nominal model
#: (M0 = diag(ρ) M, B0, G0 likewise; the torque is applied whole), ``both``.
RhoOn = Literal["applied", "model", "both"]
#: Where T_off enters: ``applied`` T_a = ρ u + T_off (the paper's text), ``command``
#: T_a = ρ (u + T_off) (the offset joins the command before the gain).
OffsetOn = Literal["applied", "command"]


class _ModelReading(_FaultWindow):
    """A fault whose ρ may enter the controller's nominal model (``rho_on``)."""

    rho_on: RhoOn = "applied"

    @model_validator(mode="after")
    def _timed(self) -> _ModelReading:
        if self.rho_on != "applied" and self.when is not None:
            raise ValueError(f"rho_on: {self.rho_on} needs a time window; a `when` condition "
                             "is not supported")
        return self


class GainFault(_ModelReading):
    """Constant gain fault: applied = ρ·u (ρ = ``value``; 0.4 keeps 40 % of the torque)."""

    kind: Literal["gain"]
    value: Real = Field(ge=0.0)


class OffsetFault(_FaultWindow):
    """Constant deviation fault: applied = u + T_off (``value`` in N·m)."""

    kind: Literal["offset"]
    value: Real
    offset_on: OffsetOn = "applied"


class MixedFault(_ModelReading):
    """Both at once: applied = ρ·u + T_off (``offset_on: command``: ρ·(u + T_off))."""

    kind: Literal["mixed"]
    gain: Real = Field(ge=0.0)
    offset: Real
    offset_on: OffsetOn = "applied"


class FloatFault(_FaultWindow):
    """Loss of actuator (the joint floats): applied = 0, whatever the command."""

    kind: Literal["float"]


class StuckFault(_FaultWindow):
    """Lock-in-place: applied = the torque applied in the period before onset, or ``value``."""

    kind: Literal["stuck"]
    value: Real | None = None


class SaturationFault(_FaultWindow):
    """Saturation: applied = clip(actuator output, −``limit``, ``limit``), N·m."""

    kind: Literal["saturation"]
    limit: Real = Field(gt=0.0)


class _Drift(Strict):
    """The keys of a drift, of an actuator's torque or of a sensor's reading."""

    kind: Literal["drift"]
    rate: Real
    cap: Real | None = Field(default=None, gt=0.0)


class _Noise(Strict):
    """The keys of a Gaussian noise, on an actuator's torque or on a sensor's reading."""

    kind: Literal["noise"]
    std: Real = Field(ge=0.0)


class DriftFault(_Drift, _FaultWindow):
    """Incipient fault: applied = u + ``rate``·(t − start), |offset| ≤ ``cap`` (N·m/s, N·m)."""


class NoiseFault(_Noise, _FaultWindow):
    """Additive Gaussian noise: applied = u + n, n ~ N(0, ``std``²) drawn once per period."""


class _Delay(Strict):
    """The keys of a transport delay, of an actuator's command or of a sensor's reading."""

    kind: Literal["delay"]
    value: Real = Field(gt=0.0)


class DelayFault(_Delay, _FaultWindow):
    """Transport delay: applied = u(t − ``value``), the command ``value`` s earlier (0 before
    the run started)."""


class LockFault(_FaultWindow):
    """Mechanical lock (a brake or a jam): the joint is held at its true angle at onset
    until the window ends, whatever its actuator applies."""

    kind: Literal["lock"]


class FrictionFault(_FaultWindow):
    """Mechanical friction: the joint's viscous damping and its friction loss raised by
    ``damping`` (N·m·s/rad) and ``frictionloss`` (N·m) above the plant's own."""

    kind: Literal["friction"]
    damping: Real = Field(default=0.0, ge=0.0)
    frictionloss: Real = Field(default=0.0, ge=0.0)

    @model_validator(mode="after")
    def _some_friction(self) -> FrictionFault:
        if self.damping == 0.0 and self.frictionloss == 0.0:
            raise ValueError("needs damping or frictionloss > 0 (both are 0: the fault "
                             "would change nothing)")
        return self


class _Schedule(Strict):
    """The keys of an intermittent entry: ``fault`` switched on for ``duty``·``period`` at
    the start of each ``period`` (counted from ``start``), or during the given
    ``windows`` [[t0, t1], ...] (s). The wrapped fault acts on the wrapper's joint (and, for
    a sensor fault, its channel): writing them twice is optional."""

    kind: Literal["intermittent"]
    period: Real | None = Field(default=None, gt=0.0)
    duty: Probability | None = None
    windows: list[Interval] | None = None

    @model_validator(mode="before")
    @classmethod
    def _inherited(cls, data: Any) -> Any:
        inner = data.get("fault") if isinstance(data, dict) else None
        if not isinstance(inner, dict):
            return data
        given = {key: data[key] for key in ("joint", "sensor")
                 if key in data and key not in inner}
        return {**data, "fault": {**inner, **given}} if given else data

    @field_validator("windows")
    @classmethod
    def _windows_forward(cls, v: list[tuple[float, float]] | None
                         ) -> list[tuple[float, float]] | None:
        for t0, t1 in v or ():
            if t0 < 0 or t1 <= t0:
                raise ValueError(f"each window must be [t0, t1] with 0 <= t0 < t1, got {[t0, t1]}")
        return v

    @model_validator(mode="after")
    def _one_schedule(self) -> _Schedule:
        for key in ("joint", "sensor"):
            if getattr(self.fault, key, None) != getattr(self, key, None):
                raise AtKey(("fault", key), f"must be the wrapper's {key} "
                            f"({getattr(self, key)})")
        if self.windows is not None:
            if self.period is not None or self.duty is not None:
                raise ValueError("give either windows or period and duty, not both")
        elif self.period is None or self.duty is None:
            raise ValueError("needs period and duty, or windows")
        return self


class IntermittentFault(_Schedule, _FaultWindow):
    """An actuator ``fault`` switched on and off by a schedule (`_Schedule`)."""

    fault: ActuatorFaultConfig

    @model_validator(mode="before")
    @classmethod
    def _actuator_inside(cls, data: Any) -> Any:
        inner = data.get("fault") if isinstance(data, dict) else None
        if isinstance(inner, dict) and "sensor" in inner:
            raise AtKey(("fault", "sensor"), "an intermittent sensor fault takes sensor: on "
                        "the intermittent entry itself")
        return data

    @model_validator(mode="after")
    def _applied(self) -> IntermittentFault:
        if getattr(self.fault, "rho_on", "applied") != "applied":
            raise ValueError("an intermittent fault's ρ must enter the applied torque "
                             "(fault.rho_on: applied)")
        return self


ActuatorFaultConfig = Annotated[
    GainFault | OffsetFault | MixedFault | FloatFault | StuckFault | SaturationFault
    | DriftFault | NoiseFault | DelayFault | LockFault | FrictionFault | IntermittentFault,
    Field(discriminator="kind"),
]
IntermittentFault.model_rebuild()  # its `fault` field refers to the union defined after it

#: The measured channel a sensor fault corrupts: the joint angle or the joint rate.
Channel = Literal["position", "velocity"]


class SensorFault(_FaultWindow):
    """A fault of the measurement of one joint's angle or rate (``sensor``), not of its
    actuator: the controller reads the faulty value, the arm moves as it is driven.

    Its ``when`` condition is tested while the state is measured, so it may not read
    ``tau``, ``qm`` or ``qdotm`` (the command and the reading do not exist yet)."""

    sensor: Channel

    @field_validator("when")
    @classmethod
    def _no_command(cls, v: str | None, info: ValidationInfo) -> str | None:
        later = ("tau", "qm", "qdotm")
        if v is not None and any(c.name.rstrip("0123456789") in later for c in
                                 parse_condition(v, len(plant_joints(info))).comparisons):
            raise ValueError("a sensor fault is tested while the state is measured, before "
                             "the reading and the command: its condition may read q, qdot, "
                             "e and t")
        return v


class BiasSensorFault(SensorFault):
    """Offset reading: x̂ = x + ``value`` (rad or rad/s)."""

    kind: Literal["bias"]
    value: Real


class ScaleSensorFault(SensorFault):
    """Wrong scale: x̂ = ``value``·x."""

    kind: Literal["scale"]
    value: Real


class NoiseSensorFault(_Noise, SensorFault):
    """Noisy reading: x̂ = x + n, n ~ N(0, ``std``²) drawn once per period."""


class DriftSensorFault(_Drift, SensorFault):
    """Drifting reading: x̂ = x + ``rate``·(t − start), the offset within ±``cap``."""


class StuckSensorFault(SensorFault):
    """Frozen reading: x̂ holds the reading of the period before onset."""

    kind: Literal["stuck"]


class DropoutSensorFault(SensorFault):
    """Lost samples: each period's sample is lost with ``probability`` (default 1: no new
    sample while active), and x̂ holds the last reading."""

    kind: Literal["dropout"]
    probability: Probability = 1.0


class QuantizationSensorFault(SensorFault):
    """An encoder of ``counts`` per revolution: x̂ = Δ·round(x/Δ), Δ = 2π/``counts`` rad,
    to the nearest count (ties to the even one). Of the angle only."""

    kind: Literal["quantization"]
    counts: int = Field(gt=0)

    @model_validator(mode="after")
    def _angle(self) -> QuantizationSensorFault:
        if self.sensor != "position":
            raise AtKey(("sensor",), f"quantization counts an encoder's angle: it needs "
                        f"sensor: position, got {self.sensor!r}")
        return self


class DelaySensorFault(_Delay, SensorFault):
    """Latency: x̂ = x(t − ``value``), the reading taken ``value`` s earlier (the first
    reading before the run had lasted ``value``)."""


class SpikesSensorFault(SensorFault):
    """Outliers: each period, with ``probability``, x̂ = x ± ``magnitude`` (either sign
    equally likely)."""

    kind: Literal["spikes"]
    probability: Probability
    magnitude: Real = Field(gt=0.0)


class IntermittentSensorFault(_Schedule, SensorFault):
    """A sensor ``fault`` of the same channel switched on and off by a schedule
    (`_Schedule`)."""

    fault: SensorFaultConfig


SensorFaultConfig = Annotated[
    BiasSensorFault | ScaleSensorFault | NoiseSensorFault | DriftSensorFault
    | StuckSensorFault | DropoutSensorFault | QuantizationSensorFault | DelaySensorFault
    | SpikesSensorFault | IntermittentSensorFault,
    Field(discriminator="kind"),
]
IntermittentSensorFault.model_rebuild()  # its `fault` refers to the union defined after it


def _fault_family(value: Any) -> str:
    # An entry with a ``sensor`` key is a sensor fault; its kinds share names (noise,
    # drift, stuck) with actuator kinds, so ``kind`` alone cannot tell them apart.
    if isinstance(value, dict):
        return "sensor" if "sensor" in value else "actuator"
    return "sensor" if isinstance(value, SensorFault) else "actuator"


FaultConfig = Annotated[
    Annotated[ActuatorFaultConfig, Tag("actuator")]
    | Annotated[SensorFaultConfig, Tag("sensor")],
    Discriminator(_fault_family),
]

# -------------------------------------------------------------------- disturbance


class NoDisturbance(Strict):
    """ω = 0."""

    kind: Literal["none"]
    # The length of ω, which no key of this kind gives: the plant's joint count.
    _joints: int = PrivateAttr()

    @model_validator(mode="after")
    def _sized(self, info: ValidationInfo) -> NoDisturbance:
        self._joints = len(plant_joints(info))
        return self

    @property
    def joints(self) -> int:
        """Number of joints ω is for (the plant's)."""
        return self._joints


class ConstantDisturbance(Strict):
    """ω = value (N·m per joint)."""

    kind: Literal["constant"]
    value: PerJoint


class SinusoidDisturbance(Strict):
    """ω = offset + amplitude·sin(2π·frequency·t + phase); frequency in Hz."""

    kind: Literal["sinusoid"]
    amplitude: PerJoint
    frequency: PerJoint = 1.0
    phase: PerJoint = 0.0
    offset: PerJoint = 0.0


class StepDisturbance(Strict):
    """ω = 0 before ``at`` (s), ``value`` (N·m per joint) from then on."""

    kind: Literal["step"]
    value: PerJoint
    at: Real = Field(default=0.0, ge=0.0)


class ImpulseDisturbance(Strict):
    """ω = ``value`` (N·m per joint) for ``duration`` s from ``at``, 0 otherwise
    (default duration: one control period)."""

    kind: Literal["impulse"]
    value: PerJoint
    at: Real = Field(ge=0.0)
    duration: Real | None = Field(default=None, gt=0.0)


class NoiseDisturbance(Strict):
    """ω ~ N(mean, std²) per joint, one draw per control period, from a generator
    seeded by the scenario's ``seed`` (identical for identical seeds)."""

    kind: Literal["noise"]
    std: PerJoint
    mean: PerJoint = 0.0

    _nonneg = field_validator("std")(_nonneg_each)


DisturbanceConfig = Annotated[
    NoDisturbance | ConstantDisturbance | SinusoidDisturbance | StepDisturbance
    | ImpulseDisturbance | NoiseDisturbance,
    Field(discriminator="kind"),
]

# ------------------------------------------------------------------- the scenario


def builtin_default(builtin: Any, key: str) -> Any:
    """The default ``key`` (``torque_limit``, ``home``) of the plant named ``builtin``
    (`fsmc_mj.core.arm.Builtin`); None when it has none or ``builtin`` names no plant."""
    plant = BUILTINS.get(builtin) if isinstance(builtin, str) else None
    value = None if plant is None else getattr(plant, key)
    return None if value is None else list(value)


def unknown_builtin(name: Any) -> str:
    """The message for a ``plant.builtin`` that names no plant."""
    return f"unknown builtin plant {name!r} (expected one of {', '.join(BUILTINS)})"


#: Name of the body a ``plant.payload_mass`` adds (`fsmc_mj.core.plant.build_model`).
PAYLOAD_BODY = "payload"
#: The message for a ``plant:`` section that gives both ``builtin`` and ``model``.
BUILTIN_AND_MODEL = "builtin and model exclude each other: give one (the plant by name or its MJCF)"


class PlantConfig(Strict):
    """The simulated arm: an MJCF file and the variants built from it (docs/model.md).

    ``builtin`` names a plant (`fsmc_mj.core.arm.BUILTINS`: ``two_link``, the paper's
    arm, or ``jaco``); ``model`` is an MJCF path relative to the scenario file. They
    exclude each other; with neither the plant is ``two_link`` (models/two_link.xml).
    ``payload_mass``: a point mass at the site ``payload_site``, kg (default site: the
    builtin plant's, ``tip`` on the paper's arm and an MJCF file, ``wristsite`` on the
    Jaco).
    ``mass_scale``, ``length_scale``: per-link factors on mass and inertia, and on
    the link's geometry (I ∝ s²). ``joint_damping`` (N·m·s/rad) and
    ``joint_friction`` (N·m, dry friction): added to the MJCF's own.
    ``torque_limit``: saturation of each applied torque, N·m (null: none).
    ``gravity``: ``eq7`` the file's gravity (eq. 7 as printed), ``template`` the
    gravity direction reversed, which gives the textbook template's
    q̈ = M⁻¹(τ − B q̇ + w), ``off`` no gravity. At the defaults the plant is the MJCF file unchanged.
    """

    # Left out of the resolved scenario when not given: a scenario of the paper's arm
    # resolves as it always has.
    builtin: str | None = Field(default=None, exclude_if=lambda v: v is None)
    model: str | None = None
    payload_mass: Real = Field(default=0.0, ge=0.0)
    payload_site: str | None = Field(default=None, exclude_if=lambda v: v is None)
    mass_scale: PerJoint = 1.0
    length_scale: PerJoint = 1.0
    joint_damping: PerJoint = 0.0
    joint_friction: PerJoint = 0.0
    torque_limit: JointValues | None = None
    gravity: GravityConvention = "eq7"

    _positive = field_validator("mass_scale", "length_scale")(_positive_each)
    _nonneg = field_validator("joint_damping", "joint_friction")(_nonneg_each)

    @field_validator("torque_limit")
    @classmethod
    def _limit_positive(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        return None if v is None else _positive_each(v)

    @model_validator(mode="before")
    @classmethod
    def _builtin_limits(cls, data: Any) -> Any:
        # A plant by name brings its torque limits, unless the section sets its own
        # (null: none).
        if not isinstance(data, dict) or "torque_limit" in data:
            return data
        limit = builtin_default(data.get("builtin"), "torque_limit")
        return data if limit is None else {**data, "torque_limit": limit}

    @field_validator("builtin")
    @classmethod
    def _known_builtin(cls, v: str | None) -> str | None:
        if v is not None and v not in BUILTINS:
            raise ValueError(unknown_builtin(v))
        return v

    @model_validator(mode="after")
    def _one_source(self) -> PlantConfig:
        if self.builtin is not None and self.model is not None:
            raise AtKey(("builtin",), BUILTIN_AND_MODEL)
        return self

    @model_validator(mode="after")
    def _carried(self, info: ValidationInfo) -> PlantConfig:
        # With the plant's MJCF in the context (`load_scenario`).
        arm = (info.context or {}).get("arm")
        refusal = None if arm is None else self.refusal(arm)
        if refusal is not None:
            raise AtKey((refusal[0],), refusal[1])
        return self

    def refusal(self, arm: ArmFacts) -> tuple[str, str] | None:
        """Why the plant ``arm`` (`fsmc_mj.core.arm.file_facts`) cannot carry this
        variant: the key to blame and the message, or None if it can."""
        scaled = [key for key, given in (("payload_mass", self.payload_mass > 0),
                                         ("mass_scale", set(self.mass_scale) != {1.0}),
                                         ("length_scale", set(self.length_scale) != {1.0}))
                  if given]
        if scaled and arm.inertia_from_geom:  # the compiler would drop the scaled inertia
            return scaled[0], ("payload and scales need explicit inertia: the plant's MJCF "
                               "sets compiler inertiafromgeom='true'")
        for name, meshed, scale in zip(arm.joints, arm.meshed, self.length_scale, strict=True):
            if meshed and scale != 1.0:
                # A mesh is an asset other links may share; scaling it here would not
                # follow the link, and leaving it would misplace it.
                return "length_scale", (f"the link of {name!r} is drawn by meshes, which a "
                                        "length scale cannot resize (use 1 for it)")
        if self.payload_mass == 0 and self.payload_site is None:
            return None
        site = self.site_of_payload
        key = "payload_site" if self.payload_site is not None else "payload_mass"
        on_links = ", ".join(name for name, moved in arm.sites if moved) or "none"
        moved = dict(arm.sites).get(site)
        if moved is None and self.payload_site is not None:
            return key, (f"the MJCF has no site named {site!r} (its sites on links: "
                         f"{on_links})")
        if moved is None:
            return key, (f"payload_mass needs a site named {site!r} (where it is welded; "
                         f"plant.payload_site picks another: the MJCF's sites on links are "
                         f"{on_links})")
        if not moved:
            return key, (f"site {site!r} is fixed to the world, on no link: a payload there "
                         f"would load no joint (the MJCF's sites on links are {on_links})")
        if self.payload_mass > 0 and PAYLOAD_BODY in arm.bodies:
            return "payload_mass", (f"payload_mass adds a body {PAYLOAD_BODY!r}, but the "
                                    "MJCF has one")
        return None

    @property
    def named(self) -> Builtin:
        """The plant by name (`fsmc_mj.core.arm.BUILTINS`): ``builtin``, else ``two_link``,
        whose defaults also serve an MJCF file (``model``)."""
        return BUILTINS[self.builtin or "two_link"]

    @property
    def site_of_payload(self) -> str:
        """The site a payload is welded to: ``payload_site``, else the named plant's."""
        return self.payload_site if self.payload_site is not None else self.named.payload_site


class MetricsConfig(Strict):
    """How runs are measured (docs/metrics.md).

    ``steady_state_from``: start of the steady-state window, s (null: the second half
    of the run); ``band``: the settling band as a fraction of the step size;
    ``chatter_cutoff``: frequency above which torque power counts as chattering, Hz;
    ``boundary_layer``: |s| below which the Lyapunov monitor ignores V̇ > 0.
    """

    steady_state_from: Real | None = Field(default=None, ge=0.0)
    band: Real = Field(default=0.05, gt=0.0, lt=1.0)
    chatter_cutoff: Real = Field(default=20.0, gt=0.0)
    boundary_layer: Real = Field(default=0.01, ge=0.0)


class Divergence(Strict):
    """A run whose joint speed exceeds ``max_velocity`` (rad/s), or whose state or
    torque turns non-finite, ends with status ``diverged``."""

    max_velocity: Real = Field(default=1000.0, gt=0.0)


#: Where the controller's joint rates come from (`fsmc_mj.core.sensing`).
VelocitySource = Literal["sensor", "difference", "filtered"]


class Sensing(Strict):
    """How the joint rates are measured (`fsmc_mj.core.sensing.VelocityEstimate`).

    ``velocity: sensor``: a rate sensor reads q̇ (through the ``sensor: velocity``
    faults); ``difference``: the backward difference of the measured angles;
    ``filtered``: a first-order low-pass of that difference with cutoff ``cutoff``, Hz
    (required for ``filtered``, refused otherwise).
    """

    velocity: VelocitySource = "sensor"
    cutoff: Real | None = Field(default=None, gt=0.0)

    @model_validator(mode="after")
    def _cutoff_of_the_filter(self) -> Sensing:
        if self.velocity == "filtered" and self.cutoff is None:
            raise AtKey(("cutoff",), "velocity: filtered needs a cutoff, Hz")
        if self.velocity != "filtered" and self.cutoff is not None:
            raise AtKey(("cutoff",), f"a cutoff belongs to velocity: filtered, and velocity "
                        f"is {self.velocity!r}")
        return self


#: The observer gain of a ``diagnosis:`` section that gives none: the momentum
#: observer's k (1/s: a residual filter of 20 ms), the NDOB's c (N·m·s/rad: joint i's
#: time constant about M_ii/c, 5–40 ms on the paper's arm).
DIAGNOSIS_GAIN = {"momentum": 50.0, "ndob": 1000.0}
#: Each detector's parameters and their defaults when not given: the threshold's level
#: h0 (N·m) and slope c; the CUSUM's drift ν (N·m) and level h (N·m·s).
DETECTOR_KEYS = {"threshold": {"threshold": 5.0, "slope": 0.0},
                 "cusum": {"drift": 2.0, "level": 0.05}}


class EstimatorConfig(Strict):
    """The RLS estimate of ρ and T_off (`fsmc_mj.core.diagnosis.EffectivenessEstimator`):
    ``forgetting`` λ in (0, 1] (a window of about T/(1 − λ) seconds), ``excitation`` the
    least forgetting-weighted variance of the filtered command, (N·m)², that separates ρ
    from T_off."""

    forgetting: Real = Field(default=0.999, gt=0.0, le=1.0)
    excitation: Real = Field(default=1.0, ge=0.0)


class DiagnosisConfig(Strict):
    """Fault diagnosis around the controller (`fsmc_mj.core.diagnosed.Diagnosed`,
    docs/diagnosis.md).

    ``observer``: the residual generator, ``momentum`` or ``ndob`` (required); ``gain``
    its gain per joint (default `DIAGNOSIS_GAIN`); ``detector``: ``threshold`` (keys
    ``threshold``, ``slope``) or ``cusum`` (keys ``drift``, ``level``), each key per joint
    with the defaults of `DETECTOR_KEYS`; ``estimator``: `EstimatorConfig`; ``active``:
    compensate the estimated fault (active FTC). ``window`` (s): the time after a fault's
    onset in which its alarm counts as a detection; ``settle`` (s): the time after the
    onset from which its estimates are scored (docs/diagnosis.md "Scores").
    """

    observer: Literal["momentum", "ndob"]
    gain: JointValues  # filled from `DIAGNOSIS_GAIN` when not given (`_defaults`)
    detector: Literal["threshold", "cusum"] = "threshold"
    # Only the chosen detector's keys are set (`_detector_keys`); the others are left out.
    threshold: JointValues | None = Field(default=None, exclude_if=lambda v: v is None)
    slope: JointValues | None = Field(default=None, exclude_if=lambda v: v is None)
    drift: JointValues | None = Field(default=None, exclude_if=lambda v: v is None)
    level: JointValues | None = Field(default=None, exclude_if=lambda v: v is None)
    estimator: EstimatorConfig = EstimatorConfig()
    active: bool = False
    window: Real = Field(default=1.0, gt=0.0)
    settle: Real = Field(default=2.0, ge=0.0)

    @model_validator(mode="before")
    @classmethod
    def _defaults(cls, data: Any) -> Any:
        # The gain's and the detector's defaults depend on the observer and detector.
        if not isinstance(data, dict):
            return data
        data = dict(data)
        observer, detector = data.get("observer"), data.get("detector", "threshold")
        if "gain" not in data and observer in DIAGNOSIS_GAIN:
            data["gain"] = DIAGNOSIS_GAIN[observer]
        if detector in DETECTOR_KEYS:
            for other, keys in DETECTOR_KEYS.items():
                for key in keys:
                    if other != detector and key in data:
                        raise AtKey((key,), f"belongs to detector: {other}, and the detector "
                                    f"is {detector!r}")
            for key, default in DETECTOR_KEYS[detector].items():
                data.setdefault(key, default)
        return data

    _positive = field_validator("gain")(_positive_each)

    @field_validator("threshold", "slope", "drift", "level")
    @classmethod
    def _nonneg(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        return v if v is None else _nonneg_each(v)


#: A scenario name: it becomes part of log file names. At most 200 characters: the log
#: file adds 46 and a file name holds 255.
NAME_PATTERN = r"^[A-Za-z0-9_.\-]+$"
NAME_MAX = 200


#: MuJoCo's integrators a scenario may name (`fsmc_mj.core.plant.INTEGRATORS`).
Integrator = Literal["rk4", "euler", "implicitfast"]


class ScenarioSpec(Strict):
    """The validated content of a scenario file, every default filled in."""

    name: str = Field(min_length=1, max_length=NAME_MAX, pattern=NAME_PATTERN)
    description: str = ""
    duration: Real = Field(gt=0.0)
    timestep: Real = Field(default=0.001, gt=0.0)
    control_period: Real | None = Field(default=None, gt=0.0)
    integrator: Integrator = "rk4"
    seed: int = Field(default=0, ge=0)
    # The defaults of sections with per-joint values are validated for the plant's joints.
    initial: Initial = Field(default_factory=dict, validate_default=True)
    reference: ReferenceConfig = Field(default_factory=lambda: {"kind": "paper_sinusoid"},
                                 validate_default=True)
    controller: ControllerConfig = Field(default_factory=lambda: {"kind": "fsmc"},
                                   validate_default=True)
    faults: list[FaultConfig] = Field(default_factory=list)
    disturbance: DisturbanceConfig = Field(default_factory=lambda: {"kind": "none"},
                                     validate_default=True)
    plant: PlantConfig = Field(default_factory=dict, validate_default=True)
    metrics: MetricsConfig = MetricsConfig()
    divergence: Divergence = Divergence()
    # Left out of `Scenario.resolved` at its default: a scenario without the section
    # resolves (and hashes, `fsmc_mj.sweep`) as one that states the exact rate sensor.
    sensing: Sensing = Field(default=Sensing(), exclude_if=lambda v: v == Sensing())
    # Left out of `Scenario.resolved` when absent: a scenario without it resolves (and
    # hashes, and logs) as before the key existed.
    diagnosis: DiagnosisConfig | None = Field(default=None, exclude_if=lambda v: v is None)

    @model_validator(mode="before")
    @classmethod
    def _builtin_home(cls, data: Any) -> Any:
        # A plant by name starts at its home pose unless ``initial.q`` is given.
        if not isinstance(data, dict):
            return data
        plant, initial = data.get("plant"), data.get("initial", {})
        home = builtin_default(plant.get("builtin"), "home") if isinstance(plant, dict) else None
        if home is None or not isinstance(initial, dict) or "q" in initial:
            return data
        return {**data, "initial": {**initial, "q": home}}

    @field_validator("duration")
    @classmethod
    def _not_huge(cls, v: float) -> float:
        if v > 1e6:
            raise ValueError(f"must be at most 1e6 s, got {v}")
        return v

    @field_validator("control_period")
    @classmethod
    def _whole_multiple(cls, v: float | None, info: ValidationInfo) -> float | None:
        step = info.data.get("timestep")
        if v is None or step is None:
            return v
        ratio = v / step
        # An infinite ratio (1e300 / 1e-308) would make round() raise OverflowError.
        if not math.isfinite(ratio) or ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"must be a whole multiple of timestep ({step}), got {v}")
        return v

    @field_validator("metrics")
    @classmethod
    def _window_inside_run(cls, v: MetricsConfig, info: ValidationInfo) -> MetricsConfig:
        duration = info.data.get("duration")
        if duration is not None and v.steady_state_from is not None and (
            v.steady_state_from >= duration
        ):
            raise ValueError(
                f"steady_state_from ({v.steady_state_from}) must be before the end of the run "
                f"({duration})"
            )
        return v

    @model_validator(mode="after")
    def _two_joint_sections(self, info: ValidationInfo) -> ScenarioSpec:
        # The paper's reference and eq. (8) (the nominal model of `kind: paper`, the
        # template laws' M, B, G and their bound) describe its two-joint arm only.
        joints = plant_joints(info)
        if len(joints) == 2:
            return self
        if isinstance(self.reference, PaperSinusoid):
            raise AtKey(("reference", "kind"), f"paper_sinusoid is the paper's two-joint "
                        f"reference, {has_joints(joints)}: use sinusoid, step, constant, "
                        "min_jerk or csv")
        if isinstance(self.controller, TemplateSmcConfig):
            raise AtKey(("controller", "kind"), f"{self.controller.kind} needs eq. (8) of the "
                        f"paper's two-joint arm, {has_joints(joints)}: use smc, fsmc, pd, "
                        "super_twisting, terminal_smc or adaptive_smc")
        if isinstance(self.controller.model, NominalModel):
            raise AtKey(("controller", "model", "kind"), f"paper (eq. 8) is the paper's "
                        f"two-joint arm, {has_joints(joints)}: use kind mujoco")
        return self

    @model_validator(mode="after")
    def _velocity_faults_need_the_rate_sensor(self) -> ScenarioSpec:
        if self.sensing.velocity == "sensor":
            return self
        for i, fault in enumerate(self.faults):
            if isinstance(fault, SensorFault) and fault.sensor == "velocity":
                raise AtKey(("faults", i, "sensor"), f"a velocity sensor fault needs "
                            f"sensing.velocity: sensor, and it is {self.sensing.velocity!r}: "
                            f"the rates are estimated from the angles, which the position "
                            f"faults corrupt")
        return self

    @model_validator(mode="after")
    def _stable_observer(self) -> ScenarioSpec:
        # The momentum observer's discrete filter is stable for k T < 2 only.
        cfg = self.diagnosis
        if cfg is not None and cfg.observer == "momentum" and max(cfg.gain) * self.period >= 2:
            raise AtKey(("diagnosis", "gain"), f"must be below 2 / control period = "
                        f"{2 / self.period:g} 1/s for the momentum observer, got {list(cfg.gain)}")
        return self

    @model_validator(mode="after")
    def _samples(self) -> ScenarioSpec:
        period = self.period
        if self.duration < period:
            raise ValueError(f"duration ({self.duration}) is shorter than one control period")
        if self.duration / period > 1e8:
            raise ValueError(f"duration / control_period is {self.duration / period:.3g} samples")
        return self

    @model_validator(mode="after")
    def _reference_inside_ranges(self, info: ValidationInfo) -> ScenarioSpec:
        # Sampled where the run samples it, with the plant's joint ranges in the context:
        # finite on every joint, inside the range of every limited one.
        ranges = (info.context or {}).get("ranges")
        if ranges is not None:
            outside = first_outside(make_reference(self.reference), self.period,
                                    self.n_samples, plant_joints(info), ranges,
                                    _units(info))
            if outside is not None:
                # A table's values are its file's: a `--set reference.file=...` is blamed.
                table = isinstance(self.reference, CsvReference)
                raise AtKey(("reference", "file") if table else ("reference",), outside)
        return self

    @property
    def period(self) -> float:
        """Control period, s (the physics step when not given)."""
        return self.control_period if self.control_period is not None else self.timestep

    @property
    def n_samples(self) -> int:
        """Number of control periods in the run."""
        return max(1, round(self.duration / self.period))


def beside(given: str, source: Path | None) -> Path:
    """A path written in the scenario file ``source``: relative to that file."""
    path = Path(given)
    if not path.is_absolute() and source is not None:
        path = source.parent / path
    return path.resolve()


class Scenario(ScenarioSpec):
    """A validated scenario plus where it came from.

    Attributes beyond the YAML keys: ``source_path`` (the file, or None),
    ``source_text`` (the file as given), ``plant_path`` (resolved MJCF path).
    """

    _source_path: Path | None = PrivateAttr(default=None)
    _source_text: str | None = PrivateAttr(default=None)

    @property
    def source_path(self) -> Path | None:
        return self._source_path

    @property
    def source_text(self) -> str | None:
        return self._source_text

    @property
    def steady_state_from(self) -> float:
        """Start of the steady-state window, s (default: half the duration)."""
        given = self.metrics.steady_state_from
        return given if given is not None else self.duration / 2

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.period / self.timestep)

    @property
    def plant_path(self) -> Path:
        if self.plant.model is None:
            return self.plant.named.mjcf()
        return beside(self.plant.model, self._source_path)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The plant's joints, from its MJCF (`fsmc_mj.core.arm.file_joints`): their count
        is the length of every per-joint array of a run."""
        return file_joints(self.plant_path)

    @property
    def joint_ranges(self) -> tuple[tuple[float, float] | None, ...]:
        """The range of each of `joint_names`, None for an unlimited joint
        (`fsmc_mj.core.arm.file_ranges`)."""
        return file_ranges(self.plant_path)

    @property
    def measured_apart(self) -> bool:
        """Whether what the controller measures may differ from the true state: a sensor
        fault, or rates estimated from the angles (``sensing.velocity`` other than
        ``sensor``). Logs and metrics then carry the measured state beside the true."""
        return (any(isinstance(f, SensorFault) for f in self.faults)
                or self.sensing.velocity != "sensor")

    @property
    def nominal_mjcf(self) -> Path | None:
        """The MJCF of a ``controller.model.kind: mujoco`` nominal model (relative to the
        scenario file; default `plant_path`), None for ``kind: paper``."""
        model = self.controller.model
        if not isinstance(model, MujocoNominalModel):
            return None
        return self.plant_path if model.mjcf is None else beside(model.mjcf, self._source_path)

    def resolved(self) -> dict[str, Any]:
        """Every key with its value (defaults filled), as plain data."""
        return self.model_dump(mode="json", by_alias=True)

    def resolved_yaml(self) -> str:
        return yaml.safe_dump(self.resolved(), sort_keys=False)


# --------------------------------------------------------------------- loading

def _field_names(model: type[BaseModel], out: set[str],
                 seen: set[type[BaseModel]] | None = None) -> set[str]:
    seen = set() if seen is None else seen
    if model in seen:  # IntermittentFault holds a Fault: the models are recursive
        return out
    seen.add(model)
    for name, info in model.model_fields.items():
        out.add(info.alias or name)
        for arg in _model_args(info.annotation):
            _field_names(arg, out, seen)
    return out


def _model_args(tp: Any) -> Iterable[type[BaseModel]]:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        yield tp
    for arg in getattr(tp, "__args__", ()) or ():
        yield from _model_args(arg)


KNOWN_KEYS: frozenset[str] = frozenset(_field_names(ScenarioSpec, set()))
#: A configuration class (`validated`).
M = TypeVar("M", bound=BaseModel)


#: The kind of the one union whose ``kind`` may be left out (``controller.model``).
_IMPLIED_KIND = NominalModel.model_fields["kind"].default


def _clean_loc(loc: tuple[Any, ...], data: Any) -> tuple[Any, ...]:
    """Drop pydantic's union tags from ``loc``: keep only steps into the raw data."""
    out: list[Any] = []
    node = data
    for step, part in enumerate(loc):
        if (step >= 2 and loc[step - 2] == "faults" and isinstance(loc[step - 1], int)
                and isinstance(node, dict) and part == _fault_family(node)):
            continue  # the family (actuator or sensor) of a ``faults:`` entry
        if has_part(node, part):
            node = node[part]
        elif isinstance(node, dict) and part == node.get("kind", _IMPLIED_KIND):
            continue  # the discriminated-union member pydantic descended into
        else:
            out.append(part)  # a missing key (or a value inside a non-container)
            break
        out.append(part)
    return tuple(out)


def _describe(err: dict[str, Any]) -> str:
    """A one-line message for one pydantic error."""
    kind = err["type"]
    ctx = err.get("ctx", {}) or {}
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "missing required key"
    if kind == "string_pattern_mismatch" and ctx.get("pattern") == NAME_PATTERN:
        return (f"must be letters, digits, '_', '.' and '-' only (it names files), "
                f"got {err.get('input')!r}")
    if kind == "union_tag_invalid":
        expected = ctx.get("expected_tags", "")
        return f"unknown kind {ctx.get('tag')!r} (expected one of {expected})"
    if kind == "union_tag_not_found":
        return "missing key 'kind'"
    msg = str(err["msg"]).removeprefix("Value error, ")
    msg = msg.replace("Input should be", "must be").replace("Input should", "must")
    msg = msg.replace("String should", "must").replace("List should", "must")
    value = err.get("input")
    if "got" not in msg and isinstance(value, int | float | str | bool) and value is not None:
        msg = f"{msg}, got {value!r}"
    return msg


def error_at(message: str, file: str, index: dict, loc: tuple[Any, ...]) -> UserError:
    """A `UserError` at key path ``loc``, on the line of its deepest part the file has
    (``index`` from `parse_yaml`)."""
    line = next((index[loc[:n]] for n in range(len(loc), -1, -1) if loc[:n] in index), None)
    return UserError(message, file=file, key=dotted(loc) or None, line=line)


def _models(tp: Any) -> list[type[BaseModel]]:
    """The section classes a field annotation admits (every member of a union)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    return [m for arg in getattr(tp, "__args__", ()) or () for m in _models(arg)]


def _kind_of(model: type[BaseModel]) -> str | None:
    """The ``kind`` a discriminated-union member stands for, if it is one."""
    field = model.model_fields.get("kind")
    args = getattr(field.annotation, "__args__", ()) if field is not None else ()
    return args[0] if len(args) == 1 and isinstance(args[0], str) else None


def _keys(model: type[BaseModel]) -> set[str]:
    return {info.alias or name for name, info in model.model_fields.items()}


def _pick(members: list[type[BaseModel]], node: Any) -> type[BaseModel] | None:
    """The member describing ``node``: the only one, or the one its ``kind`` names."""
    if len(members) == 1:
        return members[0]
    kind = node.get("kind") if isinstance(node, dict) else None
    # A sensor fault shares kind names with actuator faults: its ``sensor`` key decides.
    sensor = isinstance(node, dict) and "sensor" in node
    return next((m for m in members if (_kind_of(m) == kind
                                        and sensor == ("sensor" in m.model_fields))
                 or (kind is None and not m.model_fields["kind"].is_required())), None)


def _sections_at(root: type[BaseModel], path: tuple[Any, ...], data: Any
                 ) -> list[type[BaseModel]]:
    """The classes that may describe the mapping at ``path`` of ``data``: the one that
    does first, then the other members of the discriminated union it belongs to (empty
    when ``path`` leads nowhere the schema knows)."""
    annotation: Any = root
    node = data
    for part in path:
        while get_origin(annotation) is Annotated:
            annotation = get_args(annotation)[0]
        if isinstance(part, int):
            if get_origin(annotation) is not list:
                return []
            annotation = get_args(annotation)[0]
        else:
            model = _pick(_models(annotation), node)
            field = next((f for n, f in model.model_fields.items() if (f.alias or n) == part),
                         None) if model is not None else None
            if field is None:
                return []
            annotation = field.annotation
        node = node[part] if has_part(node, part) else None
    members = _models(annotation)
    chosen = _pick(members, node)
    if chosen is None:
        return []
    # Of a ``faults:`` entry, the kinds of its own family (actuator or sensor).
    family = "sensor" in chosen.model_fields
    return [chosen, *(m for m in members if m is not chosen
                      and ("sensor" in m.model_fields) == family)]


def _unknown_key(key: Any, loc: tuple[Any, ...], data: Any, root: type[BaseModel] | None,
                 known_keys: Iterable[str]) -> str:
    """Why ``key`` is not allowed at ``loc``: another kind's key, or a likely typo."""
    sections = _sections_at(root, loc[:-1], data) if root is not None else []
    if sections:
        own = sections[0]
        kind = _kind_of(own)
        owners = [k for m in sections[1:] if key in _keys(m) and (k := _kind_of(m))]
        if kind is not None and owners:
            kinds = " or ".join(repr(k) for k in owners)
            where = dotted((*loc[:-1], "kind"))
            return f"unknown key: {key!r} is a key of kind {kinds}, and {where} is {kind!r}"
        known_keys = _keys(own)
    close = difflib.get_close_matches(str(key), sorted(known_keys), n=1)
    return "unknown key" + (f" (did you mean {close[0]!r}?)" if close else "")


def validation_error(exc: ValidationError, data: Any, index: dict, file: str,
                     known_keys: Iterable[str], root: type[BaseModel] | None = None,
                     arguments: Mapping[tuple[Any, ...], str] | None = None) -> UserError:
    """The first error of a pydantic validation of ``data`` (parsed from ``file``) as one
    line. An unknown key is explained from the section class of ``root`` it is in (a key
    of another kind, or the closest of that section's keys; else of ``known_keys``).
    ``arguments`` maps the key paths that ``KEY=VALUE`` overrides set to those overrides:
    an error inside one of them is blamed on it (`OverrideError`), not on the file."""
    err = exc.errors(include_url=False)[0]
    loc = _clean_loc(tuple(err["loc"]), data)
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, AtKey):
        loc = (*loc, *cause.keys)
    message = _describe(err)
    if err["type"] == "union_tag_invalid":
        loc = (*loc, "kind")
    if err["type"] == "extra_forbidden" and loc:
        message = _unknown_key(loc[-1], loc, data, root, known_keys)
    # An argument is to blame when the error is inside what it set, or in a section that
    # only it created (`--set faults.0.kind=gain` where the file has no `faults:`).
    given = [text for path, text in (arguments or {}).items()
             if loc[: len(path)] == path or (loc and path[: len(loc)] == loc
                                              and loc not in index)]
    if given:
        return OverrideError(message, key=dotted(loc) or None, overrides=(given[-1],))
    return error_at(message, file, index, loc)


def validated(model: type[M], data: Any, index: dict, file: str) -> M:
    """``data`` (parsed from ``file`` by `parse_yaml`) validated as ``model``: the first
    mistake is one located `UserError` (`validation_error`). Scenario, sweep and profile
    files are all checked this way."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise validation_error(exc, data, index, file, _field_names(model, set()),
                               model) from None
    except RecursionError:
        raise UserError("nesting is too deep", file=file) from None


class OverrideError(UserError):
    """A mistake made by ``KEY=VALUE`` overrides (``--set``), named as those arguments.

    ``overrides`` are the ones to blame, as given; a caller that took them from a file of
    its own (a paper profile) can place the mistake there instead. ``names_key``: the
    message starts with ``key`` (a mistake at a key the overrides did not set).
    """

    def __init__(self, message: str, *, key: str | None, overrides: tuple[str, ...],
                 names_key: bool = False) -> None:
        super().__init__(message, key=key,
                         argument=", ".join(f"--set {text}" for text in overrides))
        self.overrides = overrides
        self.names_key = names_key


def name_from_file(path: Path) -> str:
    """The scenario name a file without ``name:`` gets: its stem, with accents dropped and
    every other character outside ``A-Z a-z 0-9 _ . -`` made ``_``
    (``my run é.yaml`` → ``my_run_e``)."""
    ascii_stem = unicodedata.normalize("NFKD", path.stem).encode("ascii", "ignore").decode()
    name = re.sub(r"[^A-Za-z0-9_.\-]+", "_", ascii_stem).strip("_")[:NAME_MAX]
    return name or "scenario"


def load_scenario(
    source: str | Path | Mapping[str, Any], overrides: Iterable[str] = ()
) -> Scenario:
    """Read, override and validate a scenario.

    Parameters
    ----------
    source : path, name or mapping
        A scenario YAML file, the name of a shipped one (``paper/cgf_40``; a path that
        exists wins, `fsmc_mj.core.shipped`), or an already-parsed mapping.
    overrides : iterable of str
        ``KEY=VALUE`` strings (``controller.alpha=0.7``, ``faults.0.value=0.4``);
        values are parsed as YAML scalars.

    Returns
    -------
    Scenario

    Raises
    ------
    UserError
        Naming the file, key path and line of the first mistake.
    """
    if isinstance(overrides, str):  # a string is an iterable of one-letter overrides
        raise UserError(f"overrides: a list of KEY=VALUE strings, got the string {overrides!r}")
    text: str | None = None
    path: Path | None = None
    if isinstance(source, Mapping):
        file = "<scenario>"
        data: Any = _deep_copy(source)
        index: dict[tuple[Any, ...], int] = {}
    else:
        from fsmc_mj.core.shipped import resolve

        path = resolve(source, "scenario")
        file = str(path)
        text = read_text(path)
        data, index = parse_yaml(text, file)
        if data is None:
            raise UserError("empty scenario file", file=file)
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise UserError(f"a scenario must be a mapping of keys, got {kind}", file=file)
    if "duration" not in data:
        # The other YAML files of fsmc-mj, given where a scenario goes.
        other = ("a sweep file: run it with `fsmc-mj sweep`" if {"axes", "base"} & data.keys()
                 else "a paper profile: use `fsmc-mj paper --profile FILE`"
                 if "overrides" in data else None)
        if other:
            raise UserError(f"not a scenario but {other}", file=file)
    if path is not None and "name" not in data:
        data["name"] = name_from_file(path)
    as_given = _deep_copy(data)
    arguments = {apply_override(data, text): text for text in overrides}
    _model_path_from_cwd(data, arguments)
    source = path.resolve() if path is not None else None
    context = _plant_context(data, source, file, index)
    try:
        scenario = Scenario.model_validate(data, context=context)
    except ValidationError as exc:
        error = validation_error(exc, data, index, file, KNOWN_KEYS, Scenario, arguments)
        if arguments and not isinstance(error, OverrideError) and _valid(as_given, source):
            # Valid as written: the overrides made the mistake, together with the file's
            # values (`--set duration=1` before a steady-state window starting at 3 s).
            where = f" ({error.file}:{error.line})" if error.line is not None else ""
            key = f"{error.key}: " if error.key else ""
            error = OverrideError(f"{key}{error.message}{where}", key=error.key,
                                  overrides=tuple(arguments.values()), names_key=bool(key))
        raise error from None
    except RecursionError:
        raise UserError("scenario nesting is too deep", file=file) from None
    scenario._source_path = source
    scenario._source_text = text
    try:
        nominal = scenario.nominal_mjcf
        nominal_missing = nominal is not None and not nominal.is_file()
    except (OSError, ValueError) as exc:
        raise UserError(f"invalid MJCF path: {exc}", file=file, key="controller.model.mjcf",
                        line=index.get(("controller", "model", "mjcf"))) from None
    if nominal_missing:
        raise UserError(f"no such MJCF file {str(nominal)!r}", file=file,
                        key="controller.model.mjcf",
                        line=index.get(("controller", "model", "mjcf")))
    return scenario


def _plant_context(data: dict[str, Any], source: Path | None, file: str, index: dict
                   ) -> dict[str, Any]:
    """The validation context (`joint_context`) of the plant ``data`` names, read before
    validating: its joints size the per-joint values, its joint ranges bound
    ``initial.q`` and the reference, ``source`` (the scenario file) places a
    reference table. A ``plant.model`` or ``plant.builtin`` that is not a string is left
    to the validation (the default plant's joints meanwhile).

    Raises
    ------
    UserError
        If the plant is named twice or by an unknown name, or its MJCF file is
        missing or does not compile.
    """
    plant = data.get("plant")
    plant = plant if isinstance(plant, dict) else {}
    given, builtin = plant.get("model"), plant.get("builtin")
    if given is not None and builtin is not None:
        raise UserError(BUILTIN_AND_MODEL, file=file, key="plant.builtin",
                        line=index.get(("plant", "builtin")))
    if isinstance(builtin, str) and builtin not in BUILTINS:
        raise UserError(unknown_builtin(builtin), file=file, key="plant.builtin",
                        line=index.get(("plant", "builtin")))
    if isinstance(given, str):
        model = _model_file(given, source, file, index)
    else:
        model = BUILTINS[builtin if isinstance(builtin, str) else "two_link"].mjcf()
    arm = file_facts(model)
    # The arm: what the plant variants need of it; the scenario file: a reference
    # table's path is relative to it.
    return {**joint_context(arm.joints, arm.ranges), "arm": arm, "source": source}


def _model_file(given: str, source: Path | None, file: str, index: dict) -> Path:
    """The existing MJCF file ``plant.model`` names (relative to ``source``)."""
    line = index.get(("plant", "model"))
    try:
        model = beside(given, source)
        missing = not model.is_file()
    except (OSError, ValueError) as exc:  # a NUL byte, a name too long for the OS
        raise UserError(f"invalid MJCF path: {exc}", file=file, key="plant.model",
                        line=line) from None
    if missing:
        raise UserError(f"no such MJCF file {str(model)!r}", file=file, key="plant.model",
                        line=line)
    return model


def _valid(data: Any, source: Path | None) -> bool:
    try:
        Scenario.model_validate(data, context=_plant_context(data, source, "", {}))
    except (ValidationError, RecursionError, UserError):
        return False
    return True


def _model_path_from_cwd(data: dict[str, Any], arguments: Mapping[tuple[Any, ...], str]
                         ) -> None:
    """A file path (an MJCF, a reference table) given by an override is relative to the
    working directory, where the user typed it, not to the scenario file (where a path
    written in the file is)."""
    for path in (("plant", "model"), ("controller", "model", "mjcf"), ("reference", "file")):
        section: Any = data
        for part in path[:-1]:
            section = section.get(part) if isinstance(section, dict) else None
        key = path[-1]
        if not isinstance(section, dict) or not isinstance(section.get(key), str):
            continue
        if any(path[:i] in arguments for i in range(1, len(path) + 1)):
            model = Path(section[key])
            if not model.is_absolute():
                section[key] = str(Path.cwd() / model)


def _deep_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_deep_copy(v) for v in value]
    return value
