"""The scenario's keys: frozen, typed sections, each key declared once (:func:`fadi_mj.keys.key`).

A scenario file is a TOML table of these sections; the keys a system adds (the arm's
``system.set``, its MuJoCo plant's ``plant.mount``) are declared by its domain
(:mod:`fadi_mj.domains`) and checked here with the rest. :func:`check` turns a raw table
into a :class:`ScenarioSpec` (types checked, defaults filled, one line naming the key for
anything wrong); range rules between values live where the values are used (the core's
constructors, the domains), not here.

Why stdlib dataclasses rather than pydantic or msgspec: the checker needs one-line messages
that name the TOML key (``controller.k[1]: must be > 0``), keys a domain adds at run time,
and no compiled dependency in the control path; field metadata carries unit and meaning for
the README's table, and a hundred lines of checking do the rest.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..core.adi import ANTIWINDUPS, APPLIED, CONTROLLER_DISCRETIZATIONS, COUPLINGS, READINGS
from ..core.ftdo import DISCRETIZATIONS
from ..keys import (
    CONTROLLERS,
    DEFAULT_DIVERGENCE_BOUND,
    EXPRESSIONS,
    KERNELS,
    REQUIRED,
    ControlTiming,
    declared,
    default_of,
    key,
)


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the key and what is wrong."""




@dataclass(frozen=True, kw_only=True)
class _Section:
    """A section with the keys its system's domain adds (``options``), read as attributes."""

    def __getattr__(self, name: str) -> Any:
        opts = self.__dict__.get("options")
        if opts is not None and name in {f.name for f in dataclasses.fields(opts)}:
            return getattr(opts, name)
        raise AttributeError(f"{type(self).__name__} has no key {name!r}")


@dataclass(frozen=True, kw_only=True)
class SystemSection(_Section):
    kind: str = key("str", REQUIRED, "-",
                    "The system: `numerical` (eq. 46), `arm` (eq. 51), `two_link` (the two-link "
                    "arm of docs/MIMO.md), `serial_arm` (any serial chain of hinges given as MJCF "
                    "with a motor table; docs/ARMS.md), `expressions` (its f_i given in this "
                    "table) or "
                    "`module:function` (a Python function returning a PureFeedbackSystem; "
                    "runs only with --trust-code).")
    constants: Mapping[str, Any] = key(
        "table", {}, "SI", "Overrides of the system's constants, by name (`fadi-mj show "
        "SCENARIO` lists those it uses, each with its unit; expressions: the names its f_i "
        "read, and M); a Python system receives the whole table.")
    options: Any = None


@dataclass(frozen=True, kw_only=True)
class PlantSection(_Section):
    kind: str = key("str", "analytic", "-",
                    "`analytic` (RK4 on the f_i) or `mujoco` (the arm or the two-link arm on "
                    "MuJoCo).")
    dt: float = key("float", REQUIRED, "s", "Step of the plant, observers and controller.")
    constants: Mapping[str, Any] = key(
        "table", {}, "SI", "Overrides of the plant's true constants only (model mismatch); "
        "same names as system.constants.")
    options: Any = None


@dataclass(frozen=True, kw_only=True)
class ReferenceSection:
    y: str | tuple[str, ...] = key(
        "expr_t|list[expr_t]", REQUIRED, "unit of x1",
        "Reference y_r(t); a list of one per output for a multi-input system (the first state "
        "of each chain).")
    dy: str | tuple[str, ...] = key(
        "expr_t|list[expr_t]", "", "unit of x1 / s",
        "dy_r/dt (a list as reference.y); empty: the analytic derivative of reference.y.")


@dataclass(frozen=True, kw_only=True)
class DisturbanceSection:
    d: tuple[str, ...] = key("list[expr]", REQUIRED, "unit of dx_i/dt",
                             "True lumped disturbances d_1..d_n, expressions of t and x1..xn.")


@dataclass(frozen=True, kw_only=True)
class NoiseSection:
    n: tuple[str, ...] = key(
        "list[expr]", [], "unit of x_i",
        "Measurement noise n_1..n_n added to each measured state, expressions of t and the "
        "states that may draw `randn()` (standard normal) and `rand()` (uniform [0, 1)); "
        "empty: none.")
    seed: int = key("int", 0, "-",
                    "Seed of the random draws in noise.n (Python's Mersenne Twister, on both "
                    "paths), >= 0: the same seed gives bit-identical runs, and distinct seeds "
                    "distinct draws.")


@dataclass(frozen=True, kw_only=True)
class InitialSection:
    x: tuple[float, ...] = key("list[float]", REQUIRED, "SI", "True initial state x(0).")
    u: float | tuple[float, ...] = key("float|list[float]", 0.0, "unit of u",
                                       "Initial control u(0); one per input, or one for all.")
    alpha: tuple[float, ...] = key("list[float]", [], "SI",
                                   "Initial virtual controls alpha_1..alpha_{n-1}; empty: "
                                   "zeros.")
    omega: float | tuple[float, ...] = key(
        "float|list[float]", 0.0, "unit of dx_n/dt",
        "Initial compensator state omega(0); one per input, or one for all.")
    z: tuple[tuple[float, ...], ...] = key(
        "list[list[float]]", [], "SI", "Initial observer states per channel (r_i + 1 each); "
        "empty: z_0 = measured x_i(0), z_j = 0.")


@dataclass(frozen=True, kw_only=True)
class ControllerSection(ControlTiming):
    kind: str = key("str", "fadi", "-", "`fadi` (FTDOs + modified ADI + omega) or `abb`, "
                    "whose keys follow; or a baseline, `ladrc`, `pid` or `sta` "
                    "(docs/BASELINES.md), whose own keys are listed with it.",
                    choices=CONTROLLERS)
    k: tuple[float, ...] = key("list[float]", REQUIRED, "1/s", "Feedback gains k_1..k_n.")
    eps: float = key("float", REQUIRED, "s (normalized)", "Fast time scale eps (eq. 16).")
    eps1: float = key("float", REQUIRED, "s (normalized)",
                      "Compensator time scale eps1 (eq. 30); must exceed eps (condition 31).")
    reading: str = key("str", "measured", "-",
                       "Slot of fh_i in Q_i: `measured` (xh_{i+1}) or `virtual` (alpha_i).",
                       choices=READINGS)
    omega: bool = key("bool", True, "-",
                      "FADI: run the saturation compensator omega (eqs. 28-32); false fixes "
                      "omega = 0 (not in the paper).")
    antiwindup: str = key("str", "none", "-",
                          "FADI, not in the paper: anti-windup of u. `none` (the paper), "
                          "`clamp` (u's step projected onto [-M, M]) or `backcalc` (du/dt -= "
                          "(u - sat u)/tracking_time).", choices=ANTIWINDUPS)
    tracking_time: float = key("float", 0.001, "s",
                               "Tracking time constant T_t of `backcalc` anti-windup; > "
                               "the controller's step/2 (plant.dt, or 1/controller.rate) "
                               "with the `euler` discretization.")
    discretization: str = key("str", "euler", "-",
                              "Of the fast states alpha_i, u, omega: `euler` (explicit, needs "
                              "dt well below eps/|df/ds|) or `implicit` (implicit Euler, "
                              "Newton where the state sits in f's slot; not in the paper).",
                              choices=CONTROLLER_DISCRETIZATIONS)
    applied: str = key("str", "sampled", "-",
                       "Which u the plant holds over the step from t_k (sat u for FADI, u "
                       "itself for ABB): `sampled` (u(t_k), the fast state at the sample, a "
                       "step behind its update: the paper's loop) or `updated` (u after the "
                       "controller's step at t_k, what "
                       "implicit Euler holds over the step; with `implicit` it holds example "
                       "1 at 20x the step; docs/ALGORITHM.md; not in the paper).",
                       choices=APPLIED)
    coupling: str = key("str", "none", "-",
                        "Multi-input systems: `none` (each chain its own control directions "
                        "sigma_k; the coupling is left to the observers) or `jacobian` (the "
                        "fast states of a level move along the polar factor of the slot "
                        "Jacobian; docs/MIMO.md; not in the paper).", choices=COUPLINGS)


@dataclass(frozen=True, kw_only=True)
class SensorsSection:
    encoder: bool = key("bool", False, "-",
                        "An encoder on every position state (unit rad, each chain's first): "
                        "the controller reads whole counts (floor), at its samples.")
    encoder_counts: int = key("int", 65536, "1/rev",
                              "Counts per revolution, quadrature included (>= 1).")
    encoder_mount: str = key("str", "link", "-",
                             "`link` (on the joint) or `motor` (on the motor's shaft, "
                             "gear_ratio turns per link turn: gear_ratio times finer at the "
                             "link).", choices=("link", "motor"))
    gear_ratio: float = key("float", 1.0, "-",
                            "Motor turns per link turn, for `encoder_mount = \"motor\"` (the "
                            "shipped arms are direct drives: 1).")
    velocity: bool = key("bool", False, "-",
                         "Replace every rate state (unit rad/s, each chain's second) by the "
                         "difference of its position reading over a sample, through a "
                         "first-order filter: no drive measures velocity.")
    velocity_cutoff: float = key("float", 200.0, "Hz",
                                 "The velocity filter's cutoff (0: raw differences).")
    current: bool = key("bool", False, "-",
                        "A current sensor on every current state (unit A): noise, then an "
                        "ADC's rounding and range.")
    current_noise: float = key("float", 0.0, "A/sqrt(Hz)",
                               "Noise density (white over the sample rate's Nyquist band: "
                               "sigma = density sqrt(rate/2)).")
    current_bits: int = key("int", 12, "-", "The current ADC's resolution (>= 1 bit).")
    current_range: float = key("float", 10.0, "A",
                               "The current ADC's range +-current_range (> 0).")
    seed: int = key("int", 0, "-", "Seed of the current sensor's noise (>= 0).")


@dataclass(frozen=True, kw_only=True)
class ActuatorSection:
    pwm: bool = key("bool", False, "-",
                    "Quantize the applied voltage to the PWM's resolution (after the "
                    "saturation, which stays the controller's).")
    pwm_bits: int = key("int", 12, "-",
                        "PWM resolution over +-supply: a step of 2 supply / 2^bits (>= 1 bit).")
    supply: float = key("float", 0.0, "V",
                        "The bridge's supply voltage; 0: the input's limit M (the shipped "
                        "arms: 10 V).")
    dead_time: float = key("float", 0.0, "s",
                           "The bridge's dead time: a voltage error 2 supply dead_time "
                           "pwm_frequency against the sign of the motor's current (systems "
                           "with a current state; 0: none).")
    pwm_frequency: float = key("float", 20000.0, "Hz", "The bridge's switching frequency.")


@dataclass(frozen=True, kw_only=True)
class ObserverSection:
    L: tuple[float, ...] = key("list[float]", REQUIRED, "unit of d_i / s^r_i",
                               "Bounds L_i on |d_i^(r_i)| per channel.")
    c: tuple[tuple[float, ...], ...] = key(
        "list[list[float]]", REQUIRED, "-",
        "Coefficients c^i_0..c^i_{r_i} per channel (lambda = c L^(1/(r-j+1))).")
    discretization: str = key("str", "implicit", "-",
                              "`implicit` (backward Euler after Seeber 2024, the known f_i "
                              "integrated by the trapezoid rule over the step: no chattering, "
                              "no O(dt) bias; docs/ALGORITHM.md), `euler` (z += dt dz, the "
                              "paper's reading) or `taylor` (Livne & Levant 2014 terms; "
                              "restores Levant's O(dt^(r-j+1)) for f_i = 0 only).",
                              choices=DISCRETIZATIONS)


@dataclass(frozen=True, kw_only=True)
class OutputSection:
    record_rate: float = key("float", 1000.0, "Hz",
                             "Sample rate of the scalar streams in recording.rrd (decimated "
                             "from 1/dt; 0: every step).")
    trajectory_rate: float = key("float", 0.0, "Hz",
                                 "Sample rate of trajectory.npz: every k-th step from t = 0, "
                                 "k = round(1/(rate dt)) (0: every step). The summary's "
                                 "metrics and the API's in-memory result use every step.")
    trajectory_compression: str = key(
        "str", "none", "-",
        "`none`: trajectory.npz stored, written once as the run goes; `deflate`: copied "
        "into a deflated archive (zlib level 1) when the run ends: measured on the default "
        "20 s run, 0.76x the size for 37x the writing time (1.9 s), so not the default; "
        "output.trajectory_rate shrinks a file far more (bench/README.md). numpy.load reads "
        "either.",
        choices=("none", "deflate"))
    kernel: str = key("str", "auto", "-",
                      "`auto`: the compiled loop (numba) where it can run, else the same "
                      "functions uncompiled; `python`: always uncompiled; `compiled`: "
                      "compiled or an error.", choices=KERNELS)
    expressions: str = key(
        "str", "inlined", "-",
        "`inlined`: the reference, disturbances and noise compiled into the loop (the "
        "fastest steps; a new expression shape compiles a new loop, 30 s on 2 cores); "
        "`apart`: compiled apart and called through their address, so a new shape starts "
        "in about a second once this loop is compiled, for 1.2-2x the analytic loop's step "
        "(measured; MuJoCo's unchanged; bench/README.md). The same numbers either way.",
        choices=EXPRESSIONS)
    video: bool = key("bool", False, "-",
                      "Also film the run's scene offscreen (mujoco.Renderer; EGL, else OSMesa) "
                      "into the recording as video and to video.mp4 (needs the `[video]` "
                      "extra, PyAV); `fadi-mj run --video` sets it. Systems with a MuJoCo "
                      "model only.")
    video_fps: float = key("float", 30.0, "Hz",
                           "Frame rate of the video: every k-th step, k = round(1/(fps dt)).")
    video_size: tuple[int, ...] = key("list[int]", [640, 480], "px",
                                      "Frame [width, height] (even numbers: H.264's chroma).")
    video_cameras: tuple[str, ...] = key(
        "list[str]", [], "-",
        "Cameras of the model to film, each its own stream and file (video_<name>.mp4 beyond "
        "the first); empty: the model's own cameras, or `tracking` (MuJoCo's tracking "
        "camera on the model's centre of mass) for a model with none.")
    divergence_bound: float = key("float", DEFAULT_DIVERGENCE_BOUND, "SI",
                                  "A state, u or observer state beyond this magnitude stops "
                                  "the run as diverged.")
    tracking_tolerance: float = key(
        "float", 0.1, "unit of x1",
        "Tolerance on the RMS output error y - y_r over [2 s, end] (`rms_error`): a sweep "
        "row's `tracking` is `held` at or below it, `lost` above it (`-` for a row that is "
        "not ok or ends before 2 s). 0.1 rad is 10 % of the arm's reference amplitude.")

    def __post_init__(self) -> None:
        if not self.video_fps > 0:
            raise ValueError(f"video_fps: must be > 0 Hz, got {self.video_fps:g}")
        size = tuple(self.video_size)
        if len(size) != 2 or any(v <= 0 or v % 2 for v in size):
            raise ValueError(f"video_size: expected [width, height], each an even number of "
                             f"pixels > 0, got {list(size)!r}")


@dataclass(frozen=True, kw_only=True)
class ScenarioSpec:
    """A checked scenario: every key typed and filled (no objects yet; see
    :mod:`fadi_mj.scenario.build`)."""

    name: str = key("str", "", "-", "Identifier (defaults to the file name).")
    description: str = key("str", "", "-", "One line shown by `fadi-mj list`.")
    extends: str = key("str", "", "-",
                       "Scenario (name or path) whose values this file overrides.")
    horizon: float = key("float", REQUIRED, "s", "Simulated time.")
    system: SystemSection = None  # type: ignore[assignment]
    plant: PlantSection = None  # type: ignore[assignment]
    reference: ReferenceSection = None  # type: ignore[assignment]
    disturbance: DisturbanceSection = None  # type: ignore[assignment]
    noise: NoiseSection = None  # type: ignore[assignment]
    initial: InitialSection = None  # type: ignore[assignment]
    controller: ControllerSection = None  # type: ignore[assignment]
    observer: ObserverSection = None  # type: ignore[assignment]
    sensors: SensorsSection = None  # type: ignore[assignment]
    actuator: ActuatorSection = None  # type: ignore[assignment]
    output: OutputSection = None  # type: ignore[assignment]


#: The sections of a scenario, in file order.
SECTIONS: dict[str, type] = {
    "system": SystemSection, "plant": PlantSection, "reference": ReferenceSection,
    "disturbance": DisturbanceSection, "noise": NoiseSection, "initial": InitialSection,
    "controller": ControllerSection, "observer": ObserverSection, "sensors": SensorsSection,
    "actuator": ActuatorSection, "output": OutputSection}
#: Sections whose keys a system's domain extends: section -> the Domain attribute.
EXTENDED = {"system": "system_keys", "plant": "plant_keys"}


# ---------------------------------------------------------------- the checker -------------
def describe(v: Any) -> str:
    """A value as a message shows it: its kind and (shortened) text."""
    name = {bool: "a boolean", str: "a string", list: "a list", dict: "a table",
            int: "an integer", float: "a number", tuple: "a list"}.get(type(v),
                                                                       type(v).__name__)
    text = repr(v)
    return f"{name} ({text if len(text) < 40 else text[:37] + '...'})"


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(path: str, v: Any) -> float:
    if not _is_num(v):
        raise ScenarioError(f"{path}: expected a number, got {describe(v)}")
    try:
        f = float(v)
    except OverflowError:
        raise ScenarioError(f"{path}: {v} is too large for a floating-point number") from None
    if not math.isfinite(f):
        raise ScenarioError(f"{path}: must be finite, got {v!r}")
    return f


def did_you_mean(word: str, known: Any) -> str:
    """`` (did you mean 'x'?)`` for the known name nearest ``word`` (difflib's ratio 0.6 or
    more), else ''."""
    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_value(path: str, type_: str, v: Any, choices: tuple[str, ...] = ()) -> Any:
    """``v`` as a value of ``type_`` (:data:`fadi_mj.keys.TYPES`) at ``path``, or a
    :class:`ScenarioError` naming it."""
    def fail(expected: str) -> ScenarioError:
        return ScenarioError(f"{path}: expected {expected}, got {describe(v)}")

    if type_ == "float":
        return _number(path, v)
    if type_ == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            raise fail("an integer")
        return v
    if type_ == "bool":
        if not isinstance(v, bool):
            raise fail("true or false")
        return v
    if type_ == "str":
        if not isinstance(v, str):
            raise fail("a string")
        if choices and v not in choices:
            raise ScenarioError(f"{path}: {v!r} is not one of {', '.join(choices)}"
                                f"{did_you_mean(v, choices)}")
        return v
    if type_ in ("expr", "expr_t"):
        if not (isinstance(v, str) or _is_num(v)):
            raise fail("an expression string or a number")
        return v if isinstance(v, str) else repr(_number(path, v))
    if type_ == "table":
        if not isinstance(v, dict):
            raise fail("a table")
        out = {}
        for ck, cv in v.items():
            if isinstance(cv, str):
                out[ck] = cv
            elif _is_num(cv):
                _number(f"{path}.{ck}", cv)
                out[ck] = cv
            else:
                raise ScenarioError(f"{path}.{ck}: expected a number or string, "
                                    f"got {describe(cv)}")
        return out
    if type_ == "table[any]":
        if not isinstance(v, dict):
            raise fail("a table")
        return dict(v)
    if type_ == "expr_t|list[expr_t]":  # one per output of a multi-input system
        if isinstance(v, (list, tuple)):
            if not v:
                raise fail("an expression or a non-empty list of them")
            return check_value(path, "list[expr]", v)
        return check_value(path, "expr_t", v)
    if type_ == "float|list[float]":  # one per input of a multi-input system
        if isinstance(v, (list, tuple)):
            if not v:
                raise fail("a number or a non-empty list of numbers")
            return check_value(path, "list[float]", v)
        return _number(path, v)
    if type_ == "str|list[str]":
        if isinstance(v, str):
            return v
        if isinstance(v, list) and v and all(isinstance(e, str) for e in v):
            return tuple(v)
        raise fail("a name or a list of names")
    if not isinstance(v, (list, tuple)):
        raise fail("a list")
    if type_ == "list[float]":
        return tuple(_number(f"{path}[{i}]", e) for i, e in enumerate(v))
    if type_ == "list[int]":
        for i, e in enumerate(v):
            if not isinstance(e, int) or isinstance(e, bool):
                raise ScenarioError(f"{path}[{i}]: expected an integer, got {describe(e)}")
        return tuple(v)
    if type_ == "list[str]":
        for i, e in enumerate(v):
            if not isinstance(e, str):
                raise ScenarioError(f"{path}[{i}]: expected a string, got {describe(e)}")
        return tuple(v)
    if type_ == "list[expr]":
        out_e = []
        for i, e in enumerate(v):
            if not (isinstance(e, str) or _is_num(e)):
                raise ScenarioError(f"{path}[{i}]: expected an expression, got {describe(e)}")
            out_e.append(e if isinstance(e, str) else repr(_number(f"{path}[{i}]", e)))
        return tuple(out_e)
    if type_ == "list[list[float]]":
        rows = []
        for i, row in enumerate(v):
            if not isinstance(row, (list, tuple)):
                raise ScenarioError(f"{path}[{i}]: expected a list, got {describe(row)}")
            rows.append(tuple(_number(f"{path}[{i}][{j}]", e) for j, e in enumerate(row)))
        return tuple(rows)
    raise AssertionError(type_)  # pragma: no cover - keys.TYPES and this are kept together


def fill(cls: type, raw: Mapping[str, Any], prefix: str, known_elsewhere: Mapping[str, str]
         | None = None) -> Any:
    """An instance of section ``cls`` from ``raw`` (its table): unknown keys refused (with
    a hint where another system declares them), types checked, defaults filled; a
    ValueError of the section's own checks (``__post_init__``) names its key too."""
    fields = {f.name: f for f in declared(cls)}
    for k in raw:
        if k not in fields:
            path = f"{prefix}{k}"
            owner = (known_elsewhere or {}).get(path)
            if owner:
                raise ScenarioError(f"{path}: applies to {owner} only")
            known = ", ".join(f"{prefix}{n}" for n in fields)
            near = did_you_mean(path, [f"{prefix}{n}" for n in fields])
            raise ScenarioError(f"{path}: unknown key{near} (known here: {known})")
    values = {}
    for name, f in fields.items():
        path = f"{prefix}{name}"
        if name in raw:
            values[name] = check_value(path, f.metadata["type"], raw[name],
                                       f.metadata["choices"])
        else:
            default = default_of(f)
            if default is REQUIRED:
                raise ScenarioError(f"{path}: missing (required; {f.metadata['doc']})")
            values[name] = default
    try:
        return cls(**values)
    except ValueError as exc:
        raise ScenarioError(f"{prefix}{exc}") from None
