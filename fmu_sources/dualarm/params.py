"""Parameter sets of the robot, its reference, the disturbances and the controllers.

Each set is a frozen, keyword-only dataclass whose defaults are the reconstructed values of the
specification (docs/model.md, section 5). Every field carries its symbol, unit and meaning in
``field(metadata=...)``; that metadata is also the FMI variable description, so the text lives
once. Vectors are tuples of four floats ordered arm 1 (joints 1, 2) then arm 2 (joints 3, 4).

``to_flat`` / ``from_flat`` are the one mapping between a parameter set and the flat FMI names
(``m[1]`` ... ``m[4]``, 1-based). Nested sets (the controllers' nominal robot model) are flattened
without a prefix, so a controller's nominal link mass is ``m[1]`` as in the plant.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Iterator, NamedTuple

from .errors import ParameterError

PI = math.pi


def _p(doc: str, unit: str = "1", check: str = "finite", choices: tuple = (),
       flat: str | None = None) -> Any:
    """Field metadata: description, unit, validity rule, the choices of an enumeration, and
    the flat FMI name when it differs from the field name (``lam`` -> ``lambda``)."""
    return {"doc": doc, "unit": unit, "check": check, "choices": choices, "flat": flat}


def _vec(default: tuple, doc: str, unit: str = "1", check: str = "finite",
         flat: str | None = None) -> Any:
    return field(default=tuple(float(v) for v in default), metadata=_p(doc, unit, check,
                                                                        flat=flat))


def _num(default: float, doc: str, unit: str = "1", check: str = "finite") -> Any:
    return field(default=default, metadata=_p(doc, unit, check))


_CHECKS = {
    "finite": (lambda v: math.isfinite(v), "a finite number"),
    "positive": (lambda v: math.isfinite(v) and v > 0.0, "finite and > 0"),
    "nonnegative": (lambda v: math.isfinite(v) and v >= 0.0, "finite and >= 0"),
    "count": (lambda v: v >= 1, "an integer >= 1"),
    "bound": (lambda v: v > 0.0 and not math.isnan(v), "> 0 (inf: no bound)"),
}


def _validate_fields(obj: Any) -> None:
    """Apply each field's ``check`` rule; raise ParameterError naming field and value."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        check = f.metadata.get("check")
        choices = f.metadata.get("choices")
        if dataclasses.is_dataclass(value) or check is None:
            continue
        if choices:
            if value not in choices:
                raise ParameterError(f"{f.name}={value!r} is invalid: expected one of {choices}")
            continue
        if isinstance(value, bool):
            continue
        values = value if isinstance(value, tuple) else (value,)
        if isinstance(value, tuple) and len(value) != 4:
            raise ParameterError(f"{f.name} must have 4 entries, got {len(value)}")
        ok, what = _CHECKS[check]
        flat = f.metadata.get("flat") or f.name
        for i, v in enumerate(values):
            name = f"{flat}[{i + 1}]" if isinstance(value, tuple) else flat
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParameterError(f"{name}={v!r} is invalid: expected a number")
            if not ok(v):
                raise ParameterError(f"{name}={v!r} is invalid: must be {what}")


@dataclass(frozen=True, kw_only=True)
class RobotParams:
    """The dual-arm robot and its load (spec sections 1-3 and 5)."""

    m: tuple = _vec((1.0,) * 4, "link mass m_i", "kg", "positive")
    l: tuple = _vec((0.5,) * 4, "link length l_i", "m", "positive")
    k: tuple = _vec((0.25,) * 4, "distance joint to centre of mass k_i", "m", "nonnegative")
    I: tuple = _vec((1.0 * 0.5**2 / 12.0,) * 4, "link inertia about its centre of mass I_i",
                    "kg m2", "nonnegative")
    b: tuple = _vec((0.2,) * 4, "viscous joint friction b_i", "N m s/rad", "nonnegative")
    mu: float = _num(0.4, "grasp friction coefficient mu", "1", "positive")
    d1: float = _num(0.20, "load length d1 (distance between the hands)", "m", "positive")
    d2: float = _num(0.30, "distance between the arm bases d2", "m", "nonnegative")
    g: float = _num(9.8, "gravitational acceleration g (along z)", "m/s2", "nonnegative")
    t_grasp: float = _num(2.0, "grasp time t_g: load forces act from here on", "s",
                          "nonnegative")
    load_mass: float = _num(0.5, "nominal load mass m", "kg", "nonnegative")
    q0: tuple = _vec((PI / 6, PI / 2, PI, -2 * PI / 3), "initial joint angle q(0)", "rad")
    qd0: tuple = _vec((0.0,) * 4, "initial joint speed qd(0)", "rad/s")
    max_joint_speed: float = _num(50.0, "joint speed beyond which the run is reported as "
                                  "diverged", "rad/s", "positive")
    paper_literal: bool = field(default=False, metadata=_p(
        "paper-literal dynamics: m12 = m21 = 0, Coriolis without the factor 2, friction "
        "counted twice (off: the corrected model)"))

    def __post_init__(self) -> None:
        _validate_fields(self)
        for i in range(4):
            if self.k[i] > self.l[i]:
                raise ParameterError(
                    f"k[{i + 1}]={self.k[i]!r} is invalid: the centre of mass must lie on the "
                    f"link (k <= l[{i + 1}]={self.l[i]!r})")
        reach = sum(self.l)
        if abs(self.d2 - self.d1) >= reach:
            raise ParameterError(
                f"d2={self.d2!r} is invalid: with d1={self.d1!r} the hands cannot both reach "
                f"the load (|d2 - d1| must be < l1 + l2 + l3 + l4 = {reach!r})")


@dataclass(frozen=True, kw_only=True)
class TrajectoryParams:
    """The reference: approach then semicircular carry (spec section 4)."""

    l: tuple = _vec((0.5,) * 4, "link length l_i used by the inverse kinematics", "m",
                    "positive")
    d1: float = _num(0.20, "load length d1", "m", "positive")
    d2: float = _num(0.30, "distance between the arm bases d2", "m", "nonnegative")
    x0: float = _num(0.20, "circle centre (obstacle) x0", "m")
    y0: float = _num(0.70, "circle centre (obstacle) y0", "m")
    r_m: float = _num(0.30, "circle radius r_m", "m", "positive")
    phi: float = _num(PI / 6, "angular speed of the carry phi", "rad/s", "positive")
    t_grasp: float = _num(2.0, "grasp time t_g: end of the approach, start of the carry", "s",
                          "positive")
    approach_rate: float = _num(10.0, "approach exponent a in exp(-a t^2)", "1/s2",
                                "positive")
    q0: tuple = _vec((PI / 6, PI / 2, PI, -2 * PI / 3), "robot's initial joint angle q(0)",
                     "rad")
    dq_offset: tuple = _vec((0.1, 0.1, 0.0, -0.1),
                            "offset: the reference starts at the hands of q(0) + dq_offset",
                            "rad")
    time_scaling: str = field(default="constant", metadata=_p(
        "carry time scaling: constant phi (velocity jump at t_g, the paper's) or quintic "
        "(smooth start and stop over the same duration)", choices=("constant", "quintic")))

    def __post_init__(self) -> None:
        _validate_fields(self)

    @property
    def t_end(self) -> float:
        """End of the carry, t_g + pi / phi [s]."""
        return self.t_grasp + PI / self.phi


@dataclass(frozen=True, kw_only=True)
class DisturbanceParams:
    """Joint disturbances and the load-mass schedule (spec section 6).

    Joint i receives ``amplitude_i sin(omega_i t + phase_i) + step_i 1(t >= step_time_i)``
    plus optional seeded band-limited noise, only in scenario 2.
    """

    scenario: int = field(default=2, metadata=_p(
        "1 = no disturbance, constant load mass; 2 = disturbances and load-mass step",
        choices=(1, 2)))
    amplitude: tuple = _vec((2.0, 1.5, 2.0, 1.5), "sinusoid amplitude A_i", "N m")
    omega: tuple = _vec((3.0, 3.0, 3.0, 2.0), "sinusoid angular frequency w_i", "rad/s")
    phase: tuple = _vec((0.0, PI / 2, PI / 3, PI / 2), "sinusoid phase p_i", "rad")
    step: tuple = _vec((1.0, 0.0, 1.0, 0.0), "step height S_i", "N m")
    step_time: tuple = _vec((3.0, 0.0, 5.0, 0.0), "step time T_i", "s")
    noise_std: float = _num(0.0, "standard deviation of the band-limited noise", "N m",
                            "nonnegative")
    noise_bandwidth: float = _num(5.0, "upper frequency of the noise", "Hz", "positive")
    noise_seed: int = field(default=0, metadata=_p("seed of the noise (reproducible)"))
    load_mass_initial: float = _num(0.5, "load mass before the step", "kg", "nonnegative")
    load_mass_final: float = _num(1.0, "load mass after the step (scenario 2)", "kg",
                                  "nonnegative")
    mass_step_time: float = _num(4.0, "time of the load-mass step (scenario 2)", "s")

    def __post_init__(self) -> None:
        _validate_fields(self)
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, int) \
                or self.noise_seed < 0:
            raise ParameterError(f"noise_seed={self.noise_seed!r} is invalid: must be an "
                                 "integer >= 0")


_SWITCHING = ("sign", "tanh", "sat")


@dataclass(frozen=True, kw_only=True)
class SlidingModeParams:
    """The parameters of the sliding-mode law both controllers share (``sliding_mode``).

    The base of ``BsmcParams`` and ``FnnBsmcParams``; its fields come first in both, in this
    order (and so do their flat FMI names). The nominal robot model is declared by each
    controller, because it comes last in both.
    """

    c1_nominal: float = _num(10.0, "virtual-control gain c1", "1/s", "positive")
    c2_nominal: float = _num(3.0, "switching gain c2", "N m", "nonnegative")
    lam: tuple = _vec((5.0,) * 4, "sliding-surface weight lambda_i", "N m s/rad", "positive",
                      flat="lambda")
    sigma: float = _num(1e-3, "regulariser sigma of s z1'z2 / (s's + sigma)", "N2 m2 s2",
                        "positive")
    switching: str = field(default="sign", metadata=_p(
        "switching function: sign (the paper's), tanh(s/eps) or sat(s/eps)",
        choices=_SWITCHING))
    boundary_layer: float = _num(0.01, "boundary-layer width eps of tanh/sat", "N m s",
                                 "positive")
    mdot_term: bool = field(default=True, metadata=_p(
        "include the M-dot z2 term of s-dot (off: the paper-literal eq. 21)"))
    tau_max: float = _num(math.inf, "torque bound: each joint torque is saturated to "
                          "+-tau_max (inf: no bound)", "N m", "bound")
    tau_limit: float = _num(1e6, "torque limit: a joint torque beyond +-tau_limit before the "
                            "bound fails the step, the loop having diverged (inf: no limit)",
                            "N m", "bound")

    def __post_init__(self) -> None:
        _validate_fields(self)


def _redoc(name: str, doc: str) -> Any:
    """The ``SlidingModeParams`` field ``name`` with another description (same default, unit
    and check); a redeclared field keeps its place in the field order."""
    f = SlidingModeParams.__dataclass_fields__[name]
    return field(default=f.default, metadata={**f.metadata, "doc": doc})


@dataclass(frozen=True, kw_only=True)
class BsmcParams(SlidingModeParams):
    """Backstepping sliding-mode controller, eq. (21) with the M-dot term (spec section 7)."""

    robot: RobotParams = field(default_factory=RobotParams, metadata=_p(
        "nominal robot model", check=None))


@dataclass(frozen=True, kw_only=True)
class FnnBsmcParams(SlidingModeParams):
    """FNN-BSMC, eq. (26): RBF estimate of K, sigma-modified adaptation (30), fuzzy gains."""

    c1_nominal: float = _redoc("c1_nominal", "c1 when the fuzzy modifier is off")
    c2_nominal: float = _redoc("c2_nominal", "c2 when the fuzzy modifier is off")
    mdot_term: bool = _redoc("mdot_term",
                             "include the M-dot z2 term of s-dot (off: the paper-literal eq. 26)")
    gamma: float = _num(100.0, "adaptation gain Gamma", "1", "positive")
    delta: float = _num(0.01, "sigma-modification leakage delta", "1/s", "nonnegative")
    eta: float = _num(3.0, "RBF width eta (on the normalised input)", "1", "positive")
    n_neurons: int = field(default=25, metadata=_p("number of RBF neurons l", check="count"))
    z_centre: tuple = _vec((0.484931, 1.729668, 2.259689, -1.584474), "RBF input centre z_c "
                           "for q: mid-range of q_ref over [0, 8] s, default reference", "rad")
    z_scale: tuple = field(default=(1.0, 1.5, 10.0), metadata=_p(
        "RBF input scale for (q, qd, qdd_ref)", "rad, rad/s, rad/s2", check=None))
    fuzzy: bool = field(default=True, metadata=_p(
        "tune c1, c2 online with the Mamdani modifier (off: c1_nominal, c2_nominal)"))
    fuzzy_time_constant: float = _num(0.02, "low-pass time constant of the fuzzy outputs",
                                      "s", "nonnegative")
    e_range: float = _num(0.1, "fuzzy input universe of e = q1 - q1_ref: [-e_range, e_range]",
                          "rad", "positive")
    ed_range: float = _num(1.0, "fuzzy input universe of de/dt: [-ed_range, ed_range]",
                           "rad/s", "positive")
    c1_min: float = _num(5.0, "lower end of the fuzzy c1 universe", "1/s", "positive")
    c1_max: float = _num(20.0, "upper end of the fuzzy c1 universe", "1/s", "positive")
    c2_min: float = _num(1.0, "lower end of the fuzzy c2 universe", "N m", "nonnegative")
    c2_max: float = _num(8.0, "upper end of the fuzzy c2 universe", "N m", "positive")
    robot: RobotParams = field(default_factory=RobotParams, metadata=_p(
        "nominal robot model (M in s and in the law)", check=None))

    def __post_init__(self) -> None:
        _validate_fields(self)
        if len(self.z_scale) != 3 or not all(math.isfinite(v) and v > 0 for v in self.z_scale):
            raise ParameterError(f"z_scale={self.z_scale!r} is invalid: expected 3 values > 0")
        if self.c1_min >= self.c1_max:
            raise ParameterError(f"c1_min={self.c1_min!r} is invalid: must be < c1_max="
                                 f"{self.c1_max!r}")
        if self.c2_min >= self.c2_max:
            raise ParameterError(f"c2_min={self.c2_min!r} is invalid: must be < c2_max="
                                 f"{self.c2_max!r}")


# --- the one mapping to and from flat FMI names -------------------------------------------


class FlatVariable(NamedTuple):
    """One scalar FMI parameter: its flat name, its Python type and its description."""

    name: str          # e.g. "m[1]"
    kind: type         # float, int, bool or str
    default: Any
    description: str   # "link mass m_i [kg]"
    choices: tuple     # for enumerations (FMI Integer index into choices); else ()


def flat_variables(params: Any) -> Iterator[FlatVariable]:
    """Yield the flat FMI parameters of a parameter set, nested sets included."""
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            yield from flat_variables(value)
            continue
        meta = f.metadata
        name = meta.get("flat") or f.name
        unit = meta.get("unit", "1")
        desc = f"{meta.get('doc', f.name)} [{unit}]"
        choices = meta.get("choices") or ()
        if choices and isinstance(choices[0], str):
            desc = f"{meta['doc']} (" + ", ".join(
                f"{i} = {c}" for i, c in enumerate(choices)) + ")"
            yield FlatVariable(name, int, choices.index(value), desc, choices)
        elif isinstance(value, tuple):
            for i, v in enumerate(value):
                yield FlatVariable(f"{name}[{i + 1}]", float, v, desc, ())
        else:
            yield FlatVariable(name, type(value), value, desc, choices)


def to_flat(params: Any) -> dict:
    """Return ``{flat name: value}`` of a parameter set (enumerations as their index)."""
    return {v.name: v.default for v in flat_variables(params)}


def from_flat(cls: type, flat: dict) -> Any:
    """Build a parameter set of type ``cls`` from flat FMI values (missing names keep defaults).

    Raises ParameterError for an unknown name, a bad enumeration index, or any value the
    dataclass rejects.
    """
    used: set = set()
    obj = _from_flat(cls, flat, used)
    unknown = sorted(set(flat) - used)
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r} for {cls.__name__}")
    return obj


def _from_flat(cls: type, flat: dict, used: set) -> Any:
    kwargs = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default):
            kwargs[f.name] = _from_flat(type(default), flat, used)
            continue
        choices = f.metadata.get("choices") or ()
        name = f.metadata.get("flat") or f.name
        if isinstance(default, tuple):
            values = list(default)
            for i in range(len(values)):
                key = f"{name}[{i + 1}]"
                if key in flat:
                    values[i] = float(flat[key])
                    used.add(key)
            kwargs[f.name] = tuple(values)
        elif name in flat:
            value = flat[name]
            used.add(name)
            if choices and isinstance(choices[0], str):
                index = int(value)
                if not 0 <= index < len(choices):
                    raise ParameterError(
                        f"{f.name}={value!r} is invalid: expected an index 0..{len(choices) - 1}"
                        f" ({', '.join(f'{i} = {c}' for i, c in enumerate(choices))})")
                value = choices[index]
            elif isinstance(default, bool):
                value = bool(value)
            elif isinstance(default, int):
                if float(value) != int(value):
                    raise ParameterError(f"{f.name}={value!r} is invalid: expected an integer")
                value = int(value)
            else:
                value = float(value)
            kwargs[f.name] = value
    return cls(**kwargs)
