"""The scenario's sampled-data keys (``controller.rate``, ``controller.dt``,
``controller.delay_samples``, ``[sensors]``, ``[actuator]``) checked and turned into a
:class:`fadi_mj.sampled.Sampling` (docs/SAMPLED.md). Each bad value is a ValueError of one
line naming its key."""

from __future__ import annotations

import math
from typing import Any

from ..sampled import CurrentSensor, Encoder, Sampling, Velocity

#: How close 1/(rate dt) must be to an integer: the rate divides the plant's step rate.
DIVIDES = 1e-9
#: The longest delay line [samples] (a drive's delay is a sample or a few).
MAX_DELAY = 10_000


def control_every(spec: Any) -> int:
    """Physics steps per control sample (1: every step), from ``controller.rate`` or
    ``controller.dt``; raises ValueError naming the key where it does not divide
    ``plant.dt``'s rate or exceeds it."""
    dt = spec.plant.dt
    rate = float(getattr(spec.controller, "rate", 0.0))
    period = float(getattr(spec.controller, "dt", 0.0))
    if rate and period:
        raise ValueError(f"controller.rate and controller.dt: give one of the two (got {rate:g} "
                         f"Hz and {period:g} s)")
    if rate < 0 or not math.isfinite(rate):
        raise ValueError(f"controller.rate: must be > 0 Hz (0: every physics step), got "
                         f"{rate:g}")
    if period < 0 or not math.isfinite(period):
        raise ValueError(f"controller.dt: must be > 0 s (0: every physics step), got "
                         f"{period:g}")
    if not rate and not period:
        return 1
    key, text = (("controller.rate", f"{rate:g} Hz") if rate else
                 ("controller.dt", f"{period:g} s"))
    k = (1.0 / (rate * dt)) if rate else period / dt
    if k < 1 - DIVIDES:
        raise ValueError(f"{key}: {text} is faster than the plant's step rate {1 / dt:g} Hz "
                         f"(plant.dt = {dt:g} s); the controller cannot sample more often "
                         f"than the physics steps")
    every = round(k)
    if abs(k - every) > DIVIDES * k:
        raise ValueError(f"{key}: {text} does not divide the plant's step rate {1 / dt:g} Hz "
                         f"(plant.dt = {dt:g} s): 1/(rate dt) = {k:.6g} is not an integer")
    return int(every)


def control_dt(spec: Any) -> float:
    """The controller's sample period [s]: every * plant.dt (plant.dt by default)."""
    return control_every(spec) * spec.plant.dt


def _channels(system: Any, units: tuple[str, ...], slot: int, unit: str) -> list[int]:
    """Each chain's channel ``slot`` (0: its first) whose unit is ``unit``."""
    out = []
    for start, length in zip(system.cstart, system.chain_lengths, strict=True):
        i = start + slot
        if slot < length and units[i] == unit:
            out.append(i)
    return out


def make_sampling(spec: Any, system: Any) -> Sampling:
    """The sampled-data loop's options of ``spec`` on ``system`` (the controller's model:
    its chains, its states' units, its inputs' limits: the supply by default)."""
    units, limits = tuple(system.state_units), tuple(system.limits)
    every = control_every(spec)
    delay = int(getattr(spec.controller, "delay_samples", 0))
    if delay < 0:
        raise ValueError(f"controller.delay_samples: must be >= 0, got {delay}")
    se, ac = spec.sensors, spec.actuator
    encoders, velocities, currents = [], [], []
    if se.encoder_counts < 1:
        raise ValueError(f"sensors.encoder_counts: must be >= 1 count per revolution, got "
                         f"{se.encoder_counts}")
    if not se.gear_ratio > 0:
        raise ValueError(f"sensors.gear_ratio: must be > 0, got {se.gear_ratio:g}")
    if se.velocity_cutoff < 0:
        raise ValueError(f"sensors.velocity_cutoff: must be >= 0 Hz (0: no filter), got "
                         f"{se.velocity_cutoff:g}")
    if se.current_noise < 0:
        raise ValueError(f"sensors.current_noise: must be >= 0 A/sqrt(Hz), got "
                         f"{se.current_noise:g}")
    if se.current_bits < 1:
        raise ValueError(f"sensors.current_bits: must be >= 1 bit, got {se.current_bits}")
    if not se.current_range > 0:
        raise ValueError(f"sensors.current_range: must be > 0 A, got {se.current_range:g}")
    if se.seed < 0:
        raise ValueError(f"sensors.seed: must be >= 0, got {se.seed}")
    if ac.pwm_bits < 1:
        raise ValueError(f"actuator.pwm_bits: must be >= 1 bit, got {ac.pwm_bits}")
    if ac.supply < 0:
        raise ValueError(f"actuator.supply: must be > 0 V (0: the input's limit M), got "
                         f"{ac.supply:g}")
    if ac.dead_time < 0:
        raise ValueError(f"actuator.dead_time: must be >= 0 s, got {ac.dead_time:g}")
    if not ac.pwm_frequency > 0:
        raise ValueError(f"actuator.pwm_frequency: must be > 0 Hz, got {ac.pwm_frequency:g}")
    if ac.dead_time * ac.pwm_frequency >= 0.5:
        raise ValueError(f"actuator.dead_time: {ac.dead_time:g} s is half or more of the "
                         f"PWM period 1/{ac.pwm_frequency:g} Hz")
    if se.encoder:
        pos = _channels(system, units, 0, "rad")
        if not pos:
            raise ValueError("sensors.encoder: the system has no position state (a chain's "
                             "first state in rad) for an encoder to read")
        turns = se.gear_ratio if se.encoder_mount == "motor" else 1.0
        step = 2.0 * math.pi / (se.encoder_counts * turns)
        encoders = [Encoder(i, step) for i in pos]
    if se.velocity:
        rates = _channels(system, units, 1, "rad/s")
        if not rates:
            raise ValueError("sensors.velocity: the system has no rate state (a chain's "
                             "second state in rad/s) to estimate")
        velocities = [Velocity(i, i - 1, se.velocity_cutoff) for i in rates]
    if se.current:
        chans = [i for i, u in enumerate(units) if u == "A"]
        if not chans:
            raise ValueError("sensors.current: the system has no current state (unit A)")
        currents = [CurrentSensor(i, se.current_noise, se.current_bits, se.current_range)
                    for i in chans]
    supply = tuple(ac.supply or lim for lim in limits)
    dead_ch: tuple[int, ...] = ()
    if ac.dead_time > 0:
        tops = [s + n - 1 for s, n in zip(system.cstart, system.chain_lengths, strict=True)]
        if any(units[i] != "A" for i in tops):
            raise ValueError("actuator.dead_time: needs each input's chain to end in a "
                             "current state (unit A), whose sign the error follows")
        dead_ch = tuple(tops)
    if delay > MAX_DELAY:
        raise ValueError(f"controller.delay_samples: at most {MAX_DELAY} samples, got {delay}")
    u = spec.initial.u
    u0 = tuple(u) if isinstance(u, tuple) else (float(u),) * len(limits)
    u0 = tuple(min(max(float(v), -lim), lim) for v, lim in zip(u0, limits, strict=True))
    return Sampling(every, delay, tuple(encoders), tuple(velocities), tuple(currents),
                    se.seed, ac.pwm_bits if ac.pwm else 0, supply,
                    ac.dead_time, ac.pwm_frequency, dead_ch, u0)
