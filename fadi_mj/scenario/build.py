"""From a raw table to a built scenario, in one place: check, then build the objects.

:func:`check` types every key (:mod:`.schema`, with the keys the system's domain adds);
:func:`build` asks the domain for the nominal and true models and constructs the controller
once, so that every range rule is the one its constructor enforces (the core's gains and
observers, the domain's constants), its message prefixed with the scenario key.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .. import controllers, domains, expr
from ..core.adi import ADIController, AntiWindup, ControllerGains, abb_controller, fadi_controller
from ..core.ftdo import FTDOBank
from ..core.reference import Reference
from ..domains.base import Domain, Model
from ..keys import CONTROLLERS, declared
from ..usercode import untrusted
from .sampling import control_dt, make_sampling
from .schema import (
    EXTENDED,
    SECTIONS,
    ScenarioError,
    ScenarioSpec,
    check_value,
    describe,
    did_you_mean,
    fill,
)

#: Largest number of samples a run may ask for (8 GB of result arrays at ~40 columns).
MAX_SAMPLES = 25_000_000
_TOP = {f.name: f for f in declared(ScenarioSpec)}


def _elsewhere(section: str, own: Domain | None) -> dict[str, str]:
    """Keys of ``section`` that other domains declare: path -> where they apply."""
    out: dict[str, str] = {}
    for d in domains.all_domains():
        cls = getattr(d, EXTENDED[section])
        if d is own or cls is None:
            continue
        for f in declared(cls):
            out.setdefault(f"{section}.{f.name}", f"system.kind = {d.name}")
    return out


def check(raw: Mapping[str, Any], source: str = "", trusted: bool = False
          ) -> tuple[ScenarioSpec, Domain]:
    """The typed spec of a raw table (defaults filled) and its system's domain. The
    ``[controller]`` section is the ADI controller's (``controller.kind`` ``fadi`` or
    ``abb``) or the section of the kind it names (:mod:`fadi_mj.controllers`; code named
    in the scenario is imported only where ``trusted``), and ``[observer]`` belongs to FADI:
    None for another kind."""
    for k, v in raw.items():
        if isinstance(v, dict):
            if k not in SECTIONS:
                raise ScenarioError(f"{k}: unknown table{did_you_mean(k, SECTIONS)} (known: "
                                    f"{', '.join(SECTIONS)})")
        elif k in SECTIONS:
            raise ScenarioError(f"{k}: expected a table, got {describe(v)}")
        elif k not in _TOP:
            raise ScenarioError(f"{k}: unknown key{did_you_mean(k, [*_TOP, *SECTIONS])} "
                                f"(known at the top: "
                                f"{', '.join(_TOP)}, and the tables {', '.join(SECTIONS)})")
    sys_raw = raw.get("system", {})
    if "kind" not in sys_raw:
        raise ScenarioError(f"system.kind: missing (required; "
                            f"{_field_doc('system', 'kind')})")
    kind = check_value("system.kind", "str", sys_raw["kind"])
    try:
        domain = domains.get(kind)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    top = {}
    for name, f in _TOP.items():
        if name == "extends":
            continue
        top[name] = fill_one(f, raw, name)
    if top["horizon"] <= 0:
        raise ScenarioError(f"horizon: must be > 0 s, got {top['horizon']:g}")
    ctrl_raw = raw.get("controller", {})
    ckind = None
    if isinstance(ctrl_raw, dict) and "kind" in ctrl_raw:
        try:
            ckind = controllers.kind_of(check_value("controller.kind", "str",
                                                    ctrl_raw["kind"]), source, trusted)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    sections: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        table = dict(raw.get(name, {}))
        opts = None
        if ckind is not None and name in ("controller", "observer"):
            if name == "controller":
                try:
                    sections[name] = fill(ckind.section, table, "controller.")
                except ScenarioError as exc:
                    raise ScenarioError(f"{exc}; [controller] holds the keys of its kind, "
                                        f"{ckind.name!r}") from None
            elif table:
                raise ScenarioError(f"observer: the FTDOs are FADI's; controller.kind = "
                                    f"{ckind.name!r} has none (remove the [observer] table)")
            else:
                sections[name] = None
            continue
        if name in EXTENDED:
            ocls = getattr(domain, EXTENDED[name])
            onames = {f.name for f in declared(ocls)} if ocls is not None else set()
            own = {k: v for k, v in table.items() if k in onames}
            table = {k: v for k, v in table.items() if k not in onames}
            if ocls is not None:
                opts = fill(ocls, own, f"{name}.")
            sec = fill(cls, table, f"{name}.", _elsewhere(name, domain))
            sec = dataclasses.replace(sec, options=opts)
        else:
            try:
                sec = fill(cls, table, f"{name}.")
            except ScenarioError as exc:
                if name != "controller" or "unknown key" not in str(exc):
                    raise
                kind = table.get("kind", "fadi")
                raise ScenarioError(f"{exc}; [controller] holds the keys of its kind, "
                                    f"{kind!r}") from None
        sections[name] = sec
    if sections["plant"].dt <= 0:
        raise ScenarioError(f"plant.dt: must be > 0 s, got {sections['plant'].dt:g}")
    out = sections["output"]
    for name in ("record_rate", "trajectory_rate"):
        if not getattr(out, name) >= 0:
            raise ScenarioError(f"output.{name}: must be >= 0 Hz, got {getattr(out, name):g}")
    if out.divergence_bound <= 0:
        raise ScenarioError(f"output.divergence_bound: must be > 0, got "
                            f"{out.divergence_bound:g}")
    if sections["noise"].seed < 0:  # random.Random(seed) takes |seed|: -k would repeat k
        raise ScenarioError(f"noise.seed: must be >= 0 (a negative seed draws what its "
                            f"absolute value draws), got {sections['noise'].seed}")
    if not out.tracking_tolerance > 0:
        raise ScenarioError(f"output.tracking_tolerance: must be > 0 (unit of x1), got "
                            f"{out.tracking_tolerance:g}")
    return ScenarioSpec(**top, extends="", **sections), domain


def _field_doc(section: str, name: str) -> str:
    return next(f.metadata["doc"] for f in declared(SECTIONS[section]) if f.name == name)


def fill_one(f: dataclasses.Field, raw: Mapping[str, Any], path: str) -> Any:
    """One top-level key of ``raw`` (checked, or its default)."""
    from ..keys import REQUIRED, default_of

    if path in raw:
        return check_value(path, f.metadata["type"], raw[path], f.metadata["choices"])
    d = default_of(f)
    if d is REQUIRED:
        raise ScenarioError(f"{path}: missing (required; {f.metadata['doc']})")
    return d


def spec_table(spec: ScenarioSpec) -> dict[str, Any]:
    """The resolved scenario as a nested table (every key, defaults filled): what
    ``fadi-mj show`` prints and a recording keeps; loads back to the same spec."""
    out: dict[str, Any] = {"name": spec.name, "description": spec.description,
                           "horizon": spec.horizon}
    for name in SECTIONS:
        sec = getattr(spec, name)
        if sec is None:  # [observer] of a controller without FTDOs
            continue
        table = {f.name: _plain(getattr(sec, f.name)) for f in declared(type(sec))}
        opts = getattr(sec, "options", None) if name in EXTENDED else None
        if opts is not None:
            table.update({f.name: _plain(getattr(opts, f.name)) for f in declared(type(opts))})
        out[name] = table
    return out


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(e) for e in v]
    if isinstance(v, Mapping):
        return {k: _plain(e) for k, e in v.items()}
    return v


# ---------------------------------------------------------------- the built scenario ------
@dataclass(frozen=True)
class Scenario:
    """A checked and built scenario: the typed sections and the objects built from them.

    The sections read as attributes: ``sc.plant.kind``, ``sc.controller.eps``, and the keys a
    system's domain adds: ``sc.system.set``, ``sc.plant.mount`` (the arm's).

    Attributes
    ----------
    spec : ScenarioSpec
        Every key, typed and filled.
    domain : Domain
        The system's domain (:mod:`fadi_mj.domains`).
    nominal, true : Model
        The controller's model and the plant's true one (they differ under plant.constants
        or a user's MJCF).
    ref : Reference
        y_r and dy_r/dt with their expressions.
    disturbance_exprs, noise_exprs : tuple of Expression
        The parsed disturbances and noise (None: no noise).
    source : str
        The file it came from (or the built-in name).
    trusted : bool
        Whether code named in it may run (``--trust-code``).
    controller_kind : ControllerKind or None
        The kind ``controller.kind`` names where it is not ADI's (:mod:`fadi_mj.controllers`),
        resolved once, from this scenario's file.
    """

    spec: ScenarioSpec
    domain: Domain
    nominal: Model
    true: Model
    ref: Reference
    disturbance_exprs: tuple[expr.Expression, ...]
    noise_exprs: tuple[expr.Expression, ...] | None
    reference_exprs: tuple[expr.Expression, expr.Expression]
    source: str = ""
    trusted: bool = False
    controller_kind: Any = None

    # the sections
    @property
    def system(self) -> Any:
        return self.spec.system

    @property
    def plant(self) -> Any:
        return self.spec.plant

    @property
    def reference(self) -> Any:
        return self.spec.reference

    @property
    def disturbance(self) -> Any:
        return self.spec.disturbance

    @property
    def noise(self) -> Any:
        return self.spec.noise

    @property
    def initial(self) -> Any:
        return self.spec.initial

    @property
    def controller(self) -> Any:
        return self.spec.controller

    @property
    def observer(self) -> Any:
        return self.spec.observer

    @property
    def output(self) -> Any:
        return self.spec.output

    # short names
    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def description(self) -> str:
        return self.spec.description

    @property
    def n(self) -> int:
        """System order."""
        return self.nominal.system.n

    @property
    def horizon(self) -> float:
        """Simulated time [s]."""
        return self.spec.horizon

    @property
    def dt(self) -> float:
        """Step [s]."""
        return self.spec.plant.dt

    @property
    def sampling(self) -> Any:
        """The controller's rate, delay, sensors and actuator (:class:`fadi_mj.sampled.\
Sampling`; inactive by default: the controller at every physics step, exact)."""
        return make_sampling(self.spec, self.nominal.system)

    def table(self) -> dict[str, Any]:
        """The resolved scenario as a nested table (:func:`spec_table`)."""
        return spec_table(self.spec)

    def toml(self) -> str:
        """The resolved scenario as TOML (loads back to the same)."""
        from .files import to_toml

        return to_toml(self.table())

    def used(self) -> dict[str, dict[str, Any]]:
        """Every constant the models use: ``{"model": ..., "plant": ...}`` (SI)."""
        return {"model": dict(self.nominal.used), "plant": dict(self.true.used)}

    def with_overrides(self, overrides: Mapping[str, Any] | Sequence[str]) -> Scenario:
        """A new scenario: this one with ``overrides`` applied (as :func:`fadi_mj.load`'s),
        checked and built again."""
        from . import DEFAULTS
        from .files import apply_overrides

        if not overrides:
            return self
        raw = apply_overrides(self.table(), overrides, defaults=DEFAULTS)
        return build(raw, source=self.source, trusted=self.trusted)

    def make_plant(self, kind: str | None = None) -> Any:
        """The plant (``analytic``, or a kind the domain offers) at its initial state."""
        from ..plants.analytic import AnalyticPlant

        kind = kind or self.plant.kind
        if kind not in self.domain.plants:
            raise ValueError(f"plant.kind: {kind!r} is not available for system "
                             f"{self.system.kind!r} (it runs on "
                             f"{', '.join(self.domain.plants)})")
        if kind == "analytic":
            own = self.domain.analytic_plant(self)
            if own is not None:
                return own
            return AnalyticPlant(self.true.system, self.disturbance_exprs, self.initial.x,
                                 self.noise_exprs, self.domain.analytic_extras(self.true),
                                 noise_seed=self.noise.seed)
        return self.domain.make_plant(kind, self)

    def make_controller(self) -> ADIController:
        """The controller (FADI or ABB) at its initial state (without ``initial.z`` the
        observers start from the first measurement, z^i_0 = x_i + n_i at t = 0)."""
        return make_controller(self.spec, self.nominal, self.controller_kind)


def make_controller(spec: ScenarioSpec, nominal: Model, kind: Any = None) -> ADIController:
    """The controller of ``spec`` on the nominal model; a bad value raises ValueError naming
    its key (the core's message with the scenario's prefix)."""
    c, ini, obs = spec.controller, spec.initial, spec.observer
    if c.kind not in CONTROLLERS:  # a kind of its own (fadi_mj.controllers): it builds it
        if kind is None:  # a registered kind (one named as module:NAME is resolved by build)
            kind = controllers.kind_of(c.kind)
        try:
            ctrl = kind.build(spec, nominal)
            controllers.part_of(ctrl)  # the contract, checked before anything runs
        except ValueError:
            raise
        except Exception as exc:  # a user's code: one line, not a traceback
            raise ValueError(f"controller.kind: {c.kind!r} could not build its controller "
                             f"({type(exc).__name__}: {exc})") from None
        return ctrl
    n, m = nominal.system.n, nominal.system.m
    try:
        gains = ControllerGains(tuple(c.k), c.eps, c.eps1, c.reading)
        aw = AntiWindup(c.antiwindup, c.tracking_time)
        if c.discretization == "euler":
            aw.check_step(control_dt(spec))
    except ValueError as exc:
        raise ValueError(f"controller.{exc}") from None
    if c.coupling == "jacobian" and nominal.system.kernel is None:  # as the loop would say
        raise ValueError("controller.coupling: 'jacobian' needs a system given as a kernel "
                         "(a built-in domain or expressions), not a Python function")
    alpha0 = list(ini.alpha) or [0.0] * (n - m)
    u0 = ini.u if isinstance(ini.u, tuple) else (ini.u,) * m
    w0 = ini.omega if isinstance(ini.omega, tuple) else (ini.omega,) * m
    for what, v in (("u", u0), ("omega", w0)):
        if len(v) != m:
            raise ValueError(f"initial.{what}: expected {m} entries (one per input) or one "
                             f"number, got {len(v)}")
    try:
        if c.kind == "abb":
            return abb_controller(nominal.system, gains, alpha0, u0, antiwindup=aw,
                                  discretization=c.discretization, coupling=c.coupling,
                                  applied=c.applied)
    except ValueError as exc:
        raise ValueError(f"controller.{exc}") from None
    try:
        bank = FTDOBank(n, obs.c, obs.L, [list(z) for z in ini.z] or None,
                        obs.discretization, chains=nominal.system.chain_lengths)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(f"initial.z{msg[2:]}" if msg.startswith("z0") else
                         f"observer.{msg}") from None
    try:
        return fadi_controller(nominal.system, gains, bank, alpha0, u0, w0,
                               compensate_saturation=c.omega, antiwindup=aw,
                               discretization=c.discretization, coupling=c.coupling,
                               applied=c.applied)
    except ValueError as exc:
        raise ValueError(f"controller.{exc}") from None


def _need_len(key: str, v: Sequence[Any], n: int, what: str) -> None:
    if len(v) != n:
        raise ScenarioError(f"{key}: expected {n} entries ({what}), got {len(v)}")


def _derivative(e: expr.Expression, key: str) -> expr.Expression:
    """d/dt of ``e``; a failure names ``key``."""
    try:
        return e.derivative()
    except expr.ExpressionError as exc:
        raise expr.ExpressionError(f"{key}: {exc}") from None


def build(raw: Mapping[str, Any], source: str = "", trusted: bool = False) -> Scenario:
    """Check ``raw`` and build its scenario; every failure a :class:`ScenarioError` of one
    line naming the key."""
    spec, domain = check(raw, source, trusted)
    if domain.runs_code and not trusted:
        raise ScenarioError(untrusted("system.kind", spec.system.kind))
    samples = spec.horizon / spec.plant.dt
    if not samples <= MAX_SAMPLES:  # inf too (horizon=1e308, plant.dt=5e-324)
        size = (f" (~{samples * 8 * 40 / 1e9:.3g} GB of results)" if math.isfinite(samples)
                else " (more than a float can count)")
        raise ScenarioError(
            f"horizon/plant.dt: {samples:.3g} samples exceed the limit of {MAX_SAMPLES:.3g}"
            f"{size}; shorten horizon or enlarge dt")
    if round(samples) < 1:  # what the runner would take: round(horizon / dt) steps
        raise ScenarioError(
            f"horizon = {spec.horizon:g} s is shorter than one step (plant.dt = "
            f"{spec.plant.dt:g} s): the run would take 0 steps; lengthen horizon or shorten "
            f"plant.dt")
    if spec.plant.kind not in domain.plants:
        raise ScenarioError(f"plant.kind: {spec.plant.kind!r} is not available for system "
                            f"{spec.system.kind!r} (it runs on {', '.join(domain.plants)})")
    try:
        nominal, true = domain.models(spec, source)
    except (OverflowError, ZeroDivisionError) as exc:  # constants beyond floats' range
        raise ScenarioError(f"system.constants / plant.constants: these values overflow or "
                            f"divide by zero in the {spec.system.kind} model ({exc}); give "
                            f"values of the physical range") from None
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    n, m = nominal.system.n, nominal.system.m
    _need_len("initial.x", spec.initial.x, n, "x_1..x_n")
    if spec.initial.alpha:
        _need_len("initial.alpha", spec.initial.alpha, n - m,
                  "alpha_1..alpha_{n-1}" + (" of every chain" if m > 1 else ""))
    try:  # the controller checks initial.u, which the sampling's delay line then holds
        ckind = (controllers.kind_of(spec.controller.kind, source, trusted)
                 if spec.controller.kind not in CONTROLLERS else None)
        make_controller(spec, nominal, ckind)
        make_sampling(spec, nominal.system)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    try:
        ys, dys = _references(spec.reference, m)
        _need_len("disturbance.d", spec.disturbance.d, n, "d_1..d_n")
        dists = tuple(expr.parse(e, n, f"disturbance.d[{i}]")
                      for i, e in enumerate(spec.disturbance.d))
        noise = None
        if spec.noise.n:
            _need_len("noise.n", spec.noise.n, n, "n_1..n_n")
            noise = tuple(expr.parse(e, n, f"noise.n[{i}]", allow_random=True)
                          for i, e in enumerate(spec.noise.n))
    except expr.ExpressionError as exc:
        raise ScenarioError(str(exc)) from None
    if m == 1:
        y, dy = ys[0], dys[0]
        yf, dyf = y.compile(), dy.compile()
        ref = Reference(lambda t: yf(t, ()), lambda t: dyf(t, ()), y.text, (y, dy))
        return Scenario(spec, domain, nominal, true, ref, dists, noise, (y, dy), source,
                        trusted, ckind)
    yfs, dyfs = [e.compile() for e in ys], [e.compile() for e in dys]
    pairs = tuple(e for pair in zip(ys, dys, strict=True) for e in pair)
    ref = Reference(lambda t: tuple(f(t, ()) for f in yfs),
                    lambda t: tuple(f(t, ()) for f in dyfs),
                    "; ".join(e.text for e in ys), pairs)
    return Scenario(spec, domain, nominal, true, ref, dists, noise, pairs, source, trusted,
                    ckind)


def _references(sec: Any, m: int) -> tuple[list[expr.Expression], list[expr.Expression]]:
    """y_r and dy_r/dt of every output: one expression each for m = 1, a list of m each for
    a multi-input system."""
    y, dy = sec.y, sec.dy
    if m == 1:
        if isinstance(y, tuple):
            if len(y) != 1:
                raise ScenarioError(f"reference.y: the system has one output, got a list of "
                                    f"{len(y)}")
            y = y[0]
        if isinstance(dy, tuple):
            if len(dy) != 1:
                raise ScenarioError(f"reference.dy: the system has one output, got a list of "
                                    f"{len(dy)}")
            dy = dy[0]
        ye = expr.parse(y, 0, "reference.y")
        return [ye], [expr.parse(dy, 0, "reference.dy") if dy != "" else
                      _derivative(ye, "reference.y")]
    if not isinstance(y, tuple) or len(y) != m:
        raise ScenarioError(f"reference.y: expected a list of {m} expressions (one per output "
                            f"of the {m} chains), got {y!r}")
    ys = [expr.parse(e, 0, f"reference.y[{c}]") for c, e in enumerate(y)]
    if dy == "" or dy == ():
        return ys, [_derivative(e, f"reference.y[{c}]") for c, e in enumerate(ys)]
    if not isinstance(dy, tuple) or len(dy) != m:
        raise ScenarioError(f"reference.dy: expected empty or a list of {m} expressions, got "
                            f"{dy!r}")
    return ys, [expr.parse(e, 0, f"reference.dy[{c}]") for c, e in enumerate(dy)]


def default_table(spec_path: str) -> Any:
    """The default of a dotted key (for ``--set key[i]=`` on a defaulted list)."""
    from ..keys import REQUIRED, default_of

    section, _, name = spec_path.partition(".")
    if not name:
        f = _TOP.get(section)
        return None if f is None else (None if default_of(f) is REQUIRED else default_of(f))
    cls = SECTIONS.get(section)
    if cls is None:
        return None
    for f in declared(cls):
        if f.name == name:
            d = default_of(f)
            return None if d is REQUIRED else d
    for d in domains.all_domains():
        ocls = getattr(d, EXTENDED.get(section, ""), None) if section in EXTENDED else None
        for f in declared(ocls) if ocls is not None else ():
            if f.name == name:
                dv = default_of(f)
                return None if dv is REQUIRED else dv
    return None


__all__ = ["MAX_SAMPLES", "Scenario", "build", "check", "make_controller",
           "spec_table"]
