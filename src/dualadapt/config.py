"""Scenario files: TOML, validated against a schema, turned into a :class:`Scenario`.

A scenario file states everything a run needs; :func:`resolve` fills every default, so the
resolved document (``dualadapt show``) re-runs to the same numbers.  Layout (every key below is
allowed, no other)::

    name = "paper"
    t_final = 20.0                 # s
    dt = 0.001                     # s, RK4 step; t_final / dt a whole number
    divergence_bound = 1e6         # |state| above this stops a run as diverged

    [robot]                        # the true arm (the plant)
    model = "two_link"
    coriolis_form = "christoffel"  # or "printed" (the paper's non-skew matrix, reproduction only)
    params = {alpha = 6.7333, beta = 3.4, eps = 3.0, eta = 0.0}   # or [robot.physical]
    e1 = -0.58333                  # known gravity constant
    e2 = 9.81                      # g
    # [robot.physical]: m1, l1, lc1, I1, me, lce, Ie, delta_e, g (instead of params, e1, e2)

    [friction]                     # in the plant only; scalars apply to every joint
    model = "viscous_coulomb"      # or "stribeck", "none"
    viscous = 0.5
    coulomb = 0.2
    # static, stribeck_velocity    (stribeck)

    [reference]
    kind = "sinusoid"              # amplitude, frequency, phase, offset (scalar or per joint)
    # kind = "sum_of_sines"        # amplitudes, frequencies, phases: one list per joint; offset
    # kind = "quintic"             # q0, q1, t0, t1

    [initial]
    q = [0.5, 0.5]
    dq = [0.0, 0.0]

    [[controllers]]
    name = "dual"
    kind = "dual"                  # dual, slotine_li, fuzzy, ctc
    model_scale = 0.7              # the controller's model: model_scale * the true params,
    # model_params = {...}         # or stated outright
    gains = {lam = 5.0, kd = 50.0, gamma = 2.0, fuzzy_rate = 20.0, w = 0.5, phi = 0.05, kp = 25.0, kv = 10.0}
    fuzzy = {centres = [-0.5236, -0.2618, 0.0, 0.2618, 0.5236], width = 0.1309}

Gains are a scalar (``k I``), one value per joint or a full matrix (``gamma``: per parameter).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .controllers import CONTROLLERS, DEFAULT_GAINS, Gains, Safeguards
from .friction import NoFriction, Stribeck, ViscousCoulomb
from .fuzzy import PAPER_CENTRES, PAPER_WIDTH, FuzzyBasis
from .models import TwoLinkArm
from .models.two_link import PAPER_PHYSICAL
from .scenario import Scenario
from .plant_parts import Actuator, PlantEvent
from .sensors import Sensor
from .simulate import Plant
from .trajectories import Quintic, Sinusoid, SumOfSines

__all__ = ["ScenarioError", "SCENARIOS", "PANDA_DOCUMENT", "load_scenario", "load_document", "validate", "resolve", "build", "dumps",
           "apply_set", "PAPER_DOCUMENT"]


class ScenarioError(ValueError):
    """A scenario file or an override is invalid; the message names each key and what is allowed."""


Number = float
Gain = Union[float, list[float], list[list[float]]]
PerJoint = Union[float, list[float]]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def _finite(v):
    arr = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError("must be finite")
    return v


class Physical(_Strict):
    m1: float
    l1: float
    lc1: float
    I1: float
    me: float
    lce: float
    Ie: float
    delta_e: float = 0.0
    g: float = 9.81


class Params(_Strict):
    alpha: float
    beta: float
    eps: float
    eta: float = 0.0


class Robot(_Strict):
    #: "two_link": the paper's analytic arm; "example_robot": a robot of example-robot-data
    #: (``name``); "urdf": a URDF file (``path``).  The last two need the robots extra.
    model: Literal["two_link", "example_robot", "urdf"] = "two_link"
    coriolis_form: Literal["christoffel", "printed"] | None = None
    params: Params | None = None
    physical: Physical | None = None
    e1: float | None = None
    e2: float | None = None
    name: str | None = None
    path: str | None = None
    locked_joints: list[str] | None = None
    gravity: list[float] | None = None


class Perturbation(_Strict):
    """A physically consistent wrong model of a URDF robot (PinocchioModel.perturbed)."""

    spread: Annotated[float, Field(ge=0, lt=1)]
    seed: Annotated[int, Field(ge=0)] = 0


class FrictionSpec(_Strict):
    model: Literal["viscous_coulomb", "stribeck", "none"] = "viscous_coulomb"
    viscous: PerJoint | None = None
    coulomb: PerJoint | None = None
    static: PerJoint | None = None
    stribeck_velocity: PerJoint | None = None


class Reference(_Strict):
    kind: Literal["sinusoid", "sum_of_sines", "quintic"] = "sinusoid"
    amplitude: PerJoint | None = None
    frequency: PerJoint | None = None
    phase: PerJoint | None = None
    offset: PerJoint | None = None
    amplitudes: list[list[float]] | None = None
    frequencies: list[list[float]] | None = None
    phases: list[list[float]] | None = None
    q0: list[float] | None = None
    q1: list[float] | None = None
    t0: float | None = None
    t1: float | None = None


class Initial(_Strict):
    q: list[float]
    dq: list[float] | None = None


class GainsSpec(_Strict):
    """The gains of a controller; defaults are the project's (controllers.DEFAULT_GAINS)."""

    lam: Gain = DEFAULT_GAINS.lam
    kd: Gain = DEFAULT_GAINS.kd
    gamma: Gain = DEFAULT_GAINS.gamma
    fuzzy_rate: PerJoint = DEFAULT_GAINS.fuzzy_rate
    w: Gain = DEFAULT_GAINS.w
    phi: PerJoint = DEFAULT_GAINS.phi
    kp: Gain = DEFAULT_GAINS.kp
    kv: Gain = DEFAULT_GAINS.kv


#: The gains each controller kind uses (others are rejected, and left out of resolved documents).
GAINS_USED = {
    "dual": ("lam", "kd", "gamma", "fuzzy_rate", "w", "phi"),
    "slotine_li": ("lam", "kd", "gamma"),
    "fuzzy": ("lam", "kd", "fuzzy_rate", "w", "phi"),
    "ctc": ("kp", "kv"),
}


class FuzzySpec(_Strict):
    centres: list[float] = Field(default_factory=lambda: list(PAPER_CENTRES))
    width: PerJoint = PAPER_WIDTH


class Bounds(_Strict):
    alpha: float = -math.inf
    beta: float = -math.inf
    eps: float = -math.inf
    eta: float = -math.inf


class UpperBounds(_Strict):
    alpha: float = math.inf
    beta: float = math.inf
    eps: float = math.inf
    eta: float = math.inf


class SafeguardSpec(_Strict):
    sigma: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    dead_zone: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    lower: Bounds | None = None
    upper: UpperBounds | None = None
    fuzzy_sigma: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    fuzzy_dead_zone: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0


class ModelConstants(_Strict):
    """The known constants of the controller's two-link model (default: the robot's)."""

    e1: float
    e2: float


class ControllerSpec(_Strict):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]+$", max_length=64)]
    kind: Literal["dual", "slotine_li", "fuzzy", "ctc"]
    model_scale: float | None = None
    model_params: Params | None = None
    model_constants: ModelConstants | None = None
    model_perturbation: Perturbation | None = None
    gains: GainsSpec = Field(default_factory=GainsSpec)
    fuzzy: FuzzySpec | None = None
    anti_windup: bool = False
    safeguards: SafeguardSpec | None = None


class ControlSpec(_Strict):
    period: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    delay: bool = False


class SensorSpec(_Strict):
    q_noise: PerJoint = 0.0
    dq_noise: PerJoint = 0.0
    seed: Annotated[int, Field(ge=0)] = 0
    velocity: Literal["measured", "filtered_difference"] = "measured"
    filter_time_constant: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.005


class ActuatorSpec(_Strict):
    limit: PerJoint


class EventSpec(_Strict):
    t: Annotated[float, Field(ge=0)]
    label: str = ""
    params: Params | None = None
    physical: Physical | None = None
    friction: FrictionSpec | None = None


class MonteCarloSpec(_Strict):
    #: perturbations ``KEY=DIST:SPREAD[:rel|abs]`` used by `dualadapt montecarlo` (see montecarlo.py)
    perturb: list[str] = Field(default_factory=list)


class ScenarioSpec(_Strict):
    name: str = "custom"
    t_final: Annotated[float, Field(gt=0)] = 20.0
    dt: Annotated[float, Field(gt=0)] = 1e-3
    divergence_bound: Annotated[float, Field(gt=0)] = 1e6
    robot: Robot
    friction: FrictionSpec = Field(default_factory=FrictionSpec)
    reference: Reference = Field(default_factory=Reference)
    initial: Initial
    control: ControlSpec | None = None
    sensor: SensorSpec | None = None
    actuator: ActuatorSpec | None = None
    events: list[EventSpec] = Field(default_factory=list)
    controllers: list[ControllerSpec] = Field(min_length=1)
    montecarlo: MonteCarloSpec | None = None

    @field_validator("t_final", "dt", "divergence_bound")
    @classmethod
    def _is_finite(cls, v):
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v


# -- the paper, as a document ------------------------------------------------------------------
def _paper_controller(name):
    return {"name": name, "kind": name, "model_scale": 0.7}


PAPER_DOCUMENT: dict = {
    "name": "paper",
    "t_final": 20.0,
    "dt": 1e-3,
    # the physical values of section VI (TwoLinkArm.paper() builds from the same numbers)
    "robot": {"model": "two_link", "physical": dict(PAPER_PHYSICAL)},
    "friction": {"model": "viscous_coulomb", "viscous": 0.5, "coulomb": 0.2},
    "reference": {"kind": "sinusoid", "amplitude": 1.0, "frequency": 1.0, "phase": 0.0, "offset": 0.0},
    "initial": {"q": [0.5, 0.5], "dq": [0.0, 0.0]},
    "controllers": [_paper_controller(n) for n in ("dual", "slotine_li", "fuzzy", "ctc")],
    # `dualadapt montecarlo paper`: the end body's mass and inertia +-20 % and its centre of mass
    # +-5 % (normal: a payload), link 1's inertia +-10 %, friction +-30 % (uniform), the start
    # +-0.1 rad; every controller keeps the 0.7 model of the nominal arm
    "montecarlo": {"perturb": [
        "robot.physical.me=normal:0.2:rel", "robot.physical.Ie=normal:0.2:rel", "robot.physical.lce=normal:0.05:rel",
        "robot.physical.I1=normal:0.1:rel", "friction.viscous=uniform:0.3:rel", "friction.coulomb=uniform:0.3:rel",
        "initial.q=uniform:0.1:abs",
    ]},
}


# -- validation ----------------------------------------------------------------------------------
def _loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _schema_error(exc: ValidationError, source: str) -> ScenarioError:
    lines = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and ("[" in p or p in (
            "float", "list[float]", "list[list[float]]", "function-after[_is_finite(), float]"))))
        key = _loc(loc) or "(top level)"
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "missing (required)"
        else:
            msg = err["msg"]
        given = err.get("input")
        shown = "" if err["type"] == "missing" or isinstance(given, dict) else f" (got {given!r})"
        lines.append(f"{key}: {msg}{shown}")
    # several union branches report the same key: keep the first message per key
    seen, unique = set(), []
    for line in lines:
        k = line.split(":", 1)[0]
        if k not in seen:
            seen.add(k)
            unique.append(line)
    return ScenarioError(f"{source}: invalid scenario\n  " + "\n  ".join(unique))


def validate(doc: dict, source: str = "scenario") -> ScenarioSpec:
    """The document checked against the schema (raises :class:`ScenarioError`)."""
    if not isinstance(doc, dict):
        raise ScenarioError(f"{source}: a scenario is a table of keys, got {type(doc).__name__}")
    try:
        return ScenarioSpec.model_validate(doc)
    except ValidationError as exc:
        raise _schema_error(exc, source) from None


def _wrap(key: str, fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except ScenarioError:
        raise
    except (ValueError, TypeError, OverflowError) as exc:
        raise ScenarioError(f"{key}: {exc}") from None


def _per_joint(key, v, n, default=None):
    if v is None:
        v = default
    arr = np.asarray(v, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ScenarioError(f"{key}: needs one value or {n} (one per joint), got {arr.tolist()}")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{key}: must be finite, got {arr.tolist()}")
    return arr


def _robot(spec: Robot):
    if spec.model != "two_link":
        given = [k for k in ("params", "physical", "e1", "e2", "coriolis_form") if getattr(spec, k) is not None]
        if given:
            raise ScenarioError(f"robot: {given} apply to model 'two_link' only; a URDF robot's parameters come from its file")
        try:
            from .models.pinocchio_model import PinocchioModel
        except ImportError as exc:  # pragma: no cover - the module itself imports nothing heavy
            raise ScenarioError(f"robot: {exc}") from None
        locked = tuple(spec.locked_joints or ())
        try:
            if spec.model == "example_robot":
                if not spec.name or spec.path:
                    raise ScenarioError("robot: model 'example_robot' needs name (e.g. \"panda\") and no path")
                return PinocchioModel.from_example_robot(spec.name, locked_joints=locked, gravity=spec.gravity)
            if not spec.path or spec.name:
                raise ScenarioError("robot: model 'urdf' needs path (a URDF file) and no name")
            return PinocchioModel.from_urdf(spec.path, locked_joints=locked, gravity=spec.gravity)
        except ScenarioError:
            raise
        except ImportError as exc:
            raise ScenarioError(f"robot: {exc}") from None
        except (ValueError, OSError, RuntimeError) as exc:
            raise ScenarioError(f"robot: {exc}") from None
    for k in ("name", "path", "locked_joints", "gravity"):
        if getattr(spec, k) is not None:
            raise ScenarioError(f"robot.{k}: applies to URDF robots, not to model 'two_link'")
    form = spec.coriolis_form or "christoffel"
    if (spec.params is None) == (spec.physical is None):
        raise ScenarioError("robot: give exactly one of robot.params or robot.physical")
    if spec.physical is not None:
        if spec.e1 is not None or spec.e2 is not None:
            raise ScenarioError("robot: e1 and e2 follow from robot.physical; remove them")
        return _wrap("robot.physical", TwoLinkArm.from_physical, **spec.physical.model_dump(),
                     coriolis_form=form)
    kw = spec.params.model_dump()
    if spec.e1 is not None:
        kw["e1"] = spec.e1
    if spec.e2 is not None:
        kw["e2"] = spec.e2
    return _wrap("robot.params", TwoLinkArm, **kw, coriolis_form=form)


def _friction(spec: FrictionSpec, n: int):
    used = {k for k, v in spec.model_dump().items() if v is not None and k != "model"}
    allowed = {"none": set(), "viscous_coulomb": {"viscous", "coulomb"},
               "stribeck": {"viscous", "coulomb", "static", "stribeck_velocity"}}[spec.model]
    if used - allowed:
        raise ScenarioError(f"friction: {sorted(used - allowed)} not used by model {spec.model!r}; "
                            f"it takes {sorted(allowed) or 'no coefficients'}")
    if spec.model == "none":
        return NoFriction(n)
    get = lambda k, d: _per_joint(f"friction.{k}", getattr(spec, k), n, d)  # noqa: E731
    if spec.model == "viscous_coulomb":
        return _wrap("friction", ViscousCoulomb, viscous=get("viscous", 0.0), coulomb=get("coulomb", 0.0), n=n)
    missing = [k for k in ("static", "stribeck_velocity") if getattr(spec, k) is None]
    if missing:
        raise ScenarioError(f"friction: model 'stribeck' needs {missing}")
    return _wrap("friction", Stribeck, coulomb=get("coulomb", 0.0), static=get("static", 0.0),
                 stribeck_velocity=get("stribeck_velocity", 1.0), viscous=get("viscous", 0.0))


def _reference(spec: Reference, n: int):
    fields = {k for k, v in spec.model_dump().items() if v is not None and k != "kind"}
    allowed = {"sinusoid": {"amplitude", "frequency", "phase", "offset"},
               "sum_of_sines": {"amplitudes", "frequencies", "phases", "offset"},
               "quintic": {"q0", "q1", "t0", "t1"}}[spec.kind]
    if fields - allowed:
        raise ScenarioError(f"reference: {sorted(fields - allowed)} not used by kind {spec.kind!r}; "
                            f"it takes {sorted(allowed)}")
    if spec.kind == "sinusoid":
        return _wrap("reference", Sinusoid, n, amplitude=_per_joint("reference.amplitude", spec.amplitude, n, 1.0),
                     frequency=_per_joint("reference.frequency", spec.frequency, n, 1.0),
                     phase=_per_joint("reference.phase", spec.phase, n, 0.0),
                     offset=_per_joint("reference.offset", spec.offset, n, 0.0))
    if spec.kind == "sum_of_sines":
        if spec.amplitudes is None or spec.frequencies is None:
            raise ScenarioError("reference: kind 'sum_of_sines' needs amplitudes and frequencies (one list per joint)")
        return _wrap("reference", SumOfSines, spec.amplitudes, spec.frequencies, spec.phases,
                     None if spec.offset is None else _per_joint("reference.offset", spec.offset, n))
    if spec.q0 is None or spec.q1 is None or spec.t1 is None:
        raise ScenarioError("reference: kind 'quintic' needs q0, q1 and t1")
    return _wrap("reference", Quintic, spec.q0, spec.q1, spec.t1, 0.0 if spec.t0 is None else spec.t0)


def _controller(spec: ControllerSpec, arm, index: int):
    key = f"controllers[{index}] ({spec.name})"
    chosen = [k for k in ("model_scale", "model_params", "model_perturbation") if getattr(spec, k) is not None]
    if len(chosen) > 1:
        raise ScenarioError(f"{key}: give one of model_scale, model_params, model_perturbation, not {chosen}")
    two_link = isinstance(arm, TwoLinkArm)
    if two_link and spec.model_perturbation is not None:
        raise ScenarioError(f"{key}.model_perturbation: for URDF robots; the two-link arm takes model_scale or model_params")
    if not two_link and (spec.model_params is not None or spec.model_constants is not None):
        raise ScenarioError(f"{key}: model_params and model_constants are two-link parameters; a URDF robot's "
                            f"controller model takes model_scale or model_perturbation")
    if spec.model_perturbation is not None:
        pert = spec.model_perturbation
        nominal = _wrap(f"{key}.model_perturbation", arm.perturbed, pert.spread, pert.seed)
        return _finish_controller(spec, arm, nominal, key)
    if spec.model_constants is not None:
        c = spec.model_constants
        arm = _wrap(f"{key}.model_constants", dataclasses.replace, arm, e1=c.e1, e2=c.e2)
    if spec.model_params is not None:
        nominal = _wrap(f"{key}.model_params", arm.with_params,
                        [getattr(spec.model_params, k) for k in arm.param_names])
    else:
        scale = 1.0 if spec.model_scale is None else spec.model_scale
        if not (math.isfinite(scale) and scale > 0):
            raise ScenarioError(f"{key}.model_scale: must be a finite number > 0 (got {scale!r})")
        nominal = _wrap(f"{key}.model_scale", arm.with_params, scale * arm.params)
    return _finish_controller(spec, arm, nominal, key)


def _finish_controller(spec: ControllerSpec, arm, nominal, key: str):
    given = set(spec.gains.model_fields_set)
    unused = given - set(GAINS_USED[spec.kind])
    if unused:
        raise ScenarioError(f"{key}.gains: {sorted(unused)} not used by kind {spec.kind!r}; "
                            f"it takes {list(GAINS_USED[spec.kind])}")
    gains = Gains(**spec.gains.model_dump())
    kwargs = {}
    sg = spec.safeguards
    if sg is not None or spec.anti_windup:
        sg = sg or SafeguardSpec()
        bounds = None
        if sg.lower is not None or sg.upper is not None:
            lo, hi = sg.lower or Bounds(), sg.upper or UpperBounds()
            bounds = ([getattr(lo, k) for k in arm.param_names], [getattr(hi, k) for k in arm.param_names])
        kwargs["safeguards"] = Safeguards(sigma=sg.sigma, dead_zone=sg.dead_zone, bounds=bounds,
                                          fuzzy_sigma=sg.fuzzy_sigma, fuzzy_dead_zone=sg.fuzzy_dead_zone,
                                          anti_windup=spec.anti_windup)
    if spec.kind in ("dual", "fuzzy"):
        f = spec.fuzzy or FuzzySpec()
        kwargs["basis"] = _wrap(f"{key}.fuzzy", FuzzyBasis.uniform, arm.n_joints, f.centres, f.width)
    elif spec.fuzzy is not None:
        raise ScenarioError(f"{key}.fuzzy: controller kind {spec.kind!r} has no fuzzy term")
    return _wrap(key, CONTROLLERS[spec.kind], nominal, gains, name=spec.name, **kwargs)


def build(spec: ScenarioSpec) -> Scenario:
    """The :class:`Scenario` a validated document describes (raises :class:`ScenarioError`)."""
    arm = _robot(spec.robot)
    n = arm.n_joints
    friction = _friction(spec.friction, n)
    actuator = None
    if spec.actuator is not None:
        actuator = Actuator(_per_joint("actuator.limit", spec.actuator.limit, n))
        _wrap("actuator.limit", actuator.limits, n)
    events = []
    for i, ev in enumerate(spec.events):
        key = f"events[{i}]"
        if not isinstance(arm, TwoLinkArm) and (ev.params is not None or ev.physical is not None):
            raise ScenarioError(f"{key}: parameter events are for the two-link arm; on a URDF robot only friction "
                                f"events are supported")
        if ev.params is not None and ev.physical is not None:
            raise ScenarioError(f"{key}: give params or physical, not both")
        params = None
        if ev.params is not None:
            params = [getattr(ev.params, k) for k in arm.param_names]
        elif ev.physical is not None:
            changed = _wrap(f"{key}.physical", TwoLinkArm.from_physical, **ev.physical.model_dump())
            if not (math.isclose(changed.e1, arm.e1, rel_tol=1e-12, abs_tol=1e-12)
                    and math.isclose(changed.e2, arm.e2, rel_tol=1e-12, abs_tol=1e-12)):
                raise ScenarioError(
                    f"{key}.physical: an event may change the parameters alpha, beta, eps, eta (a payload: "
                    f"me, lce, Ie, delta_e), not the known constants: m1, l1, lc1, I1 and g give e1 = "
                    f"{changed.e1:.6g}, e2 = {changed.e2:.6g} against the robot's {arm.e1:.6g}, {arm.e2:.6g}")
            params = changed.params
        fr = None if ev.friction is None else _friction(ev.friction, n)
        events.append(_wrap(key, PlantEvent, t=ev.t, params=params, friction=fr, label=ev.label))
    plant = _wrap("events", Plant, arm, friction, actuator, tuple(events))
    sensor = None
    if spec.sensor is not None:
        if spec.control is None:
            raise ScenarioError("sensor: needs a sampled-data loop ([control] period)")
        sensor = _wrap("sensor", Sensor, q_noise=_per_joint("sensor.q_noise", spec.sensor.q_noise, n),
                       dq_noise=_per_joint("sensor.dq_noise", spec.sensor.dq_noise, n), seed=spec.sensor.seed,
                       velocity=spec.sensor.velocity, filter_time_constant=spec.sensor.filter_time_constant)
    if spec.control is not None:
        steps = spec.control.period / spec.dt
        samples = spec.t_final / spec.control.period
        if abs(steps - round(steps)) > 1e-9 * steps or round(steps) < 1:
            raise ScenarioError(f"control.period: must be a whole number of dt = {spec.dt:g} (got {spec.control.period!r})")
        if abs(samples - round(samples)) > 1e-9 * samples:
            raise ScenarioError(f"control.period: t_final = {spec.t_final:g} must be a whole number of periods "
                                f"(got {spec.control.period!r})")
    ref = _reference(spec.reference, n)
    if ref.n_joints != n:
        raise ScenarioError(f"reference: has {ref.n_joints} joints, the robot {n}")
    q0 = _per_joint("initial.q", spec.initial.q, n)
    dq0 = _per_joint("initial.dq", spec.initial.dq, n, 0.0)
    names = [c.name for c in spec.controllers]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ScenarioError(f"controllers: names must be unique, repeated {dup}")
    controllers = tuple(_controller(c, arm, i) for i, c in enumerate(spec.controllers))
    return _wrap("scenario", Scenario, name=spec.name, plant=plant, reference=ref, controllers=controllers,
                 q0=q0, dq0=dq0, t_final=spec.t_final, dt=spec.dt,
                 notes=(f"divergence bound {spec.divergence_bound:g}",), divergence_bound=spec.divergence_bound,
                 control_period=None if spec.control is None else spec.control.period,
                 delay=False if spec.control is None else spec.control.delay, sensor=sensor)


def resolve(spec: ScenarioSpec) -> dict:
    """The document with every default filled in (what ``dualadapt show`` prints)."""
    doc = spec.model_dump(exclude_none=True)
    if spec.robot.model == "two_link":
        doc["robot"].setdefault("coriolis_form", "christoffel")
    for c, cs in zip(doc["controllers"], spec.controllers):
        c["gains"] = {k: v for k, v in c["gains"].items() if k in GAINS_USED[cs.kind]}
        if cs.kind in ("dual", "fuzzy") and "fuzzy" not in c:
            c["fuzzy"] = FuzzySpec().model_dump()
        if cs.model_scale is None and cs.model_params is None and cs.model_perturbation is None:
            c["model_scale"] = 1.0
    return doc


def dumps(doc: dict) -> str:
    """TOML text of a document."""
    import tomli_w

    return tomli_w.dumps(doc)


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def apply_set(doc: dict, assignment: str) -> dict:
    """``doc`` with ``key=value`` applied; ``key`` is dotted, and a controller is addressed by
    name (``controllers.dual.gains.kd=80``) or index (``controllers.0.gains.kd=80``).  ``value``
    is a TOML value (``5``, ``[1, 2]``, ``"printed"``; a bare word is a string)."""
    import copy

    if "=" not in assignment:
        raise ScenarioError(f"--set {assignment!r}: expected KEY=VALUE, e.g. controllers.dual.gains.kd=80")
    key, text = assignment.split("=", 1)
    key = key.strip()
    parts = [p for p in key.split(".") if p]
    if not parts:
        raise ScenarioError(f"--set {assignment!r}: empty key")
    out = copy.deepcopy(doc)
    node: Any = out
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            idx = next((j for j, c in enumerate(node) if isinstance(c, dict) and c.get("name") == part), None)
            if idx is None and part.isdigit() and int(part) < len(node):
                idx = int(part)
            if idx is None:
                names = [c.get("name") for c in node if isinstance(c, dict)]
                raise ScenarioError(f"--set {key}: no controller {part!r}; the scenario has {names}")
            node = node[idx]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {key}: {'.'.join(parts[:i])} is a value, not a table")
            node = node.setdefault(part, {})
    if not isinstance(node, dict):
        raise ScenarioError(f"--set {key}: {'.'.join(parts[:-1])} is not a table")
    node[parts[-1]] = _parse_value(text.strip())
    return out


def _realistic_document() -> dict:
    import copy

    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["name"] = "paper-realistic"
    doc["dt"] = 5e-4
    doc["control"] = {"period": 1e-3, "delay": False}
    doc["sensor"] = {"q_noise": 1e-4, "dq_noise": 1e-3, "seed": 0, "velocity": "measured"}
    doc["actuator"] = {"limit": 100.0}
    # link 2 (the end body) picks up a payload: its mass 3 -> 4.5 kg (+50 %), inertia 0.4 -> 0.6
    doc["events"] = [{"t": 10.0, "label": "payload: link 2 mass +50 %",
                      "physical": {"m1": 1.0, "l1": 1.0, "lc1": 0.5, "I1": 1.0 / 12.0, "me": 4.5, "lce": 1.0,
                                   "Ie": 0.6, "delta_e": 0.0, "g": 9.81}}]
    doc["controllers"] = [
        {"name": "dual", "kind": "dual", "model_scale": 0.7, "anti_windup": True},
        {"name": "dual_no_aw", "kind": "dual", "model_scale": 0.7},
        {"name": "slotine_li", "kind": "slotine_li", "model_scale": 0.7, "anti_windup": True},
        {"name": "fuzzy", "kind": "fuzzy", "model_scale": 0.7, "anti_windup": True},
        {"name": "ctc", "kind": "ctc", "model_scale": 0.7},
    ]
    return doc


_PANDA_Q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]

#: The dual adaptive controller on the 7-joint Franka Panda (fingers locked), tracking two sines
#: (0.15 rad at 0.6 and 1.7 rad/s) on every joint around a comfortable pose, against computed
#: torque, both from the same physically consistent wrong model: every body's mass, centre of mass
#: and inertia off by up to 20 % (uniform, seed 1).  Gains: Lambda = 10 I (error bandwidth
#: 10 rad/s), and K_D = 2 Lambda diag(D^(q0)), i.e. the same closed-loop pole of the sliding
#: variable (D s' = -K_D s) on every joint: the Panda's inertias span 2.2 (joint 2) to 0.007
#: kg m^2 (joint 7), and one K_D for all joints either leaves the shoulder soft or makes the wrist
#: pole ~ -4000 rad/s, which RK4 at 1 ms cannot integrate (it diverges in 5 ms).  Gamma = 0.01
#: (70 parameters of very different scales), 1/lambda = 2, W = 0.1, phi = 0.05, fuzzy sets
#: centred on -1..1 rad/s.  Computed torque: Kp = 100 I, Kv = 20 I (the same bandwidth).
PANDA_DOCUMENT: dict = {
    "name": "panda",
    "t_final": 20.0,
    "dt": 1e-3,
    "robot": {"model": "example_robot", "name": "panda",
              "locked_joints": ["panda_finger_joint1", "panda_finger_joint2"]},
    "friction": {"model": "viscous_coulomb", "viscous": 0.5, "coulomb": 0.3},
    "reference": {"kind": "sum_of_sines", "amplitudes": [[0.15, 0.15]] * 7, "frequencies": [[0.6, 1.7]] * 7,
                  "phases": [[0.0, 0.0]] * 7, "offset": _PANDA_Q0},
    "initial": {"q": _PANDA_Q0, "dq": [0.15 * 0.6 + 0.15 * 1.7] * 7},
    "controllers": [
        {"name": "dual", "kind": "dual", "model_perturbation": {"spread": 0.2, "seed": 1},
         "gains": {"lam": 10.0, "kd": [20.0, 43.7, 27.9, 20.7, 0.846, 1.21, 0.14], "gamma": 0.01,
                   "fuzzy_rate": 2.0, "w": 0.1, "phi": 0.05},
         "fuzzy": {"centres": [-1.0, -2.0 / 3.0, -1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0], "width": 1.0 / 6.0}},
        {"name": "ctc", "kind": "ctc", "model_perturbation": {"spread": 0.2, "seed": 1},
         "gains": {"kp": 100.0, "kv": 20.0}},
    ],
}


#: Built-in scenarios: name -> (one-line summary, document).
SCENARIOS: dict[str, tuple[str, dict]] = {
    "paper": ("the paper's two-link arm, sin t tracking, 20 s: dual adaptive vs Slotine-Li, "
              "fuzzy-only and computed torque, all from a 0.7-scaled model", PAPER_DOCUMENT),
    "paper-realistic": ("the paper's study with a 1 kHz digital controller, sensor noise, 100 N m torque limits "
                        "and a +50 % payload on link 2 at t = 10 s; anti-windup on, and off for dual_no_aw",
                        _realistic_document()),
    "panda": ("the 7-joint Franka Panda (Pinocchio; needs the robots extra): dual adaptive vs computed torque "
              "from a 20 %-wrong model, sum-of-sines tracking, 20 s", PANDA_DOCUMENT),
}


def load_document(source: str) -> tuple[dict, str]:
    """A built-in scenario's document by name, or a TOML file's; returns (document, label)."""
    import copy

    if source in SCENARIOS:
        return copy.deepcopy(SCENARIOS[source][1]), source
    path = Path(source)
    if not path.exists():
        raise ScenarioError(f"{source}: neither a built-in scenario ({', '.join(SCENARIOS)}) nor a file")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        robot = doc.get("robot") if isinstance(doc, dict) else None
        if isinstance(robot, dict) and isinstance(robot.get("path"), str) and not Path(robot["path"]).is_absolute():
            # a URDF path is relative to the scenario file, and stored absolute when resolved
            robot["path"] = str((path.parent / robot["path"]).resolve())
        return doc, str(path)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def load_scenario(source: str, sets=()) -> tuple[Scenario, dict]:
    """(Scenario, resolved document) from a built-in name or a TOML file, with ``--set``
    assignments applied before validation."""
    doc, label = load_document(source)
    for s in sets:
        doc = apply_set(doc, s)
    spec = validate(doc, label)
    return build(spec), resolve(spec)
