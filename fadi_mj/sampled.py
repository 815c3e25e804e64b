"""Control as a drive runs it: its own sample rate, a computation delay, sensors and a PWM
actuator between the controller and the plant (docs/SAMPLED.md).

The closed loop (:func:`fadi_mj.loops.closed_loop`) runs these kernels only in a loop built
with ``SAMPLED`` (a constant of its module): a scenario with none of ``controller.rate``,
``controller.delay_samples``, ``[sensors]`` or ``[actuator]`` runs the loop it ran before,
bit for bit and at the same cost. In a sampled loop, every ``every``-th physics step is a
sample: the sensors read the plant's state, the controller samples and steps over
``every * dt``, and the input it commands enters a delay line of ``delay`` samples; the
actuator quantizes the line's oldest input (PWM resolution), holds it to the next sample
(zero-order hold) and adds the dead time's voltage error at every physics step.

Every number is SI: the encoder's step in rad (of the link), the current's in A, the
voltages in V, the times in s.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np

from .core.jit import kernel
from .expr_runtime import randn, random_state

#: The run-time data of a sampled loop (:meth:`Sampling.loop_data`):
#:
#: - ``every`` (int): physics steps per sample; ``delay`` (int): samples between a sample
#:   and the input computed from it reaching the actuator;
#: - ``line`` (delay + 1, m) and ``head`` (1,): the delay line, a ring of commanded inputs;
#:   ``u_cmd`` (m): the actuator's quantized input, held between samples;
#: - ``enc_ch``, ``enc_q``: the channels an encoder reads and its step [rad] (floor);
#: - ``vel_ch``, ``vel_pos``, ``vel_a``: the channels replaced by a velocity estimate, the
#:   position channel it differences, the first-order filter's coefficient per sample;
#:   ``vel_prev``, ``vel_f``: the last position read and the filtered estimate;
#: - ``cur_ch``, ``cur_sigma``, ``cur_q``, ``cur_range``: the current sensor's channels, its
#:   noise per sample [A], its ADC step [A] and range [A];
#: - ``pwm_q``, ``supply`` (m): the PWM's voltage step and the supply [V] (step 0: none);
#: - ``dead`` (m), ``dead_ch`` (m): the dead time's voltage error [V] and the current channel
#:   whose sign it follows (-1: none);
#: - ``started`` (1,): whether the first sample was taken; ``RS``: the current noise's draws;
#:   ``v`` (m): the voltage the plant holds over the physics step (``actuate``);
#: - ``cols``, ``held``: the row's columns of the controller's arrays (``x_meas``, ``u``, the
#:   part's blocks: :func:`fadi_mj.results.control_arrays`) and their values at the last
#:   sample, which the rows between samples repeat (``hold``).
#: The current sensor's draws are Python's Mersenne Twister seeded with SENSOR_SEED +
#: ``sensors.seed``: never the stream of a ``noise.seed`` (< 2^32 in practice), which a
#: shared seed would repeat draw for draw.
SENSOR_SEED = 2 ** 32

SampledData = namedtuple("SampledData", [
    "every", "delay", "line", "head", "u_cmd", "enc_ch", "enc_q", "vel_ch", "vel_pos",
    "vel_a", "vel_prev", "vel_f", "cur_ch", "cur_sigma", "cur_q", "cur_range", "pwm_q",
    "supply", "dead", "dead_ch", "started", "RS", "v", "cols", "held"])


@dataclass(frozen=True)
class Encoder:
    """An encoder on a position channel: ``step`` [rad] of the link per count."""

    channel: int
    step: float


@dataclass(frozen=True)
class Velocity:
    """A velocity estimate of ``channel`` from the differences of ``position`` over a sample,
    through a first-order filter of ``cutoff`` [Hz] (0: none)."""

    channel: int
    position: int
    cutoff: float


@dataclass(frozen=True)
class CurrentSensor:
    """A current sensor on ``channel``: white noise of ``density`` [A/sqrt(Hz)] over the
    sample rate's Nyquist band, an ADC of ``bits`` over +-``range`` [A]."""

    channel: int
    density: float
    bits: int
    range: float


@dataclass(frozen=True)
class Sampling:
    """What a sampled loop does (:func:`sampling_of` builds it from a scenario).

    Parameters
    ----------
    every : int
        Physics steps per control sample (``controller.rate`` divides the plant's rate).
    delay : int
        ``controller.delay_samples``: the input computed at sample k is applied from k + d.
    encoders, velocities, currents : tuple
        The sensors (:class:`Encoder`, :class:`Velocity`, :class:`CurrentSensor`).
    seed : int
        The current noise's seed (``sensors.seed``).
    pwm_bits : int
        The PWM's resolution over +-supply (0: the voltage is exact).
    supply : tuple of float
        Each input's supply voltage [V].
    dead_time, pwm_frequency : float
        The bridge's dead time [s] and its switching frequency [Hz]: a voltage error of
        2 supply dead_time f_pwm against the sign of the current (``dead_channels``).
    dead_channels : tuple of int
        Each input's current channel (-1: none).
    u0 : tuple of float
        The input held before the loop started (``initial.u`` within the limits): the delay
        line's content until the first computed input comes out of it.
    """

    every: int = 1
    delay: int = 0
    encoders: tuple[Encoder, ...] = ()
    velocities: tuple[Velocity, ...] = ()
    currents: tuple[CurrentSensor, ...] = ()
    seed: int = 0
    pwm_bits: int = 0
    supply: tuple[float, ...] = ()
    dead_time: float = 0.0
    pwm_frequency: float = 0.0
    dead_channels: tuple[int, ...] = ()
    u0: tuple[float, ...] = ()

    @property
    def active(self) -> bool:
        """Whether the loop needs its sampled form (anything but the physics-step default)."""
        return (self.every != 1 or self.delay != 0 or bool(self.encoders or self.velocities
                                                           or self.currents)
                or self.pwm_bits > 0 or self.dead_time > 0)

    def loop_data(self, m: int, dt: float, cols: Any = ()) -> SampledData:
        """The loop's :data:`SampledData` for m inputs, the physics step ``dt`` [s] and the
        row's columns ``cols`` of the controller's arrays."""
        h = self.every * dt
        f64, i64 = np.float64, np.int64

        def arr(values: Any, dtype: Any) -> np.ndarray:
            a = np.array(values, dtype=dtype)
            return a if a.size else np.zeros(0, dtype=dtype)

        sup = np.array(self.supply or (0.0,) * m, f64)
        pwm_q = (2.0 * sup / 2 ** self.pwm_bits if self.pwm_bits > 0 else np.zeros(m))
        dead = 2.0 * sup * self.dead_time * self.pwm_frequency
        u0 = np.array(self.u0 or (0.0,) * m, f64)
        return SampledData(
            int(self.every), int(self.delay), np.tile(u0, (self.delay + 1, 1)),
            np.zeros(1, i64), u0.copy(),
            arr([e.channel for e in self.encoders], i64), arr([e.step for e in self.encoders],
                                                              f64),
            arr([v.channel for v in self.velocities], i64),
            arr([v.position for v in self.velocities], i64),
            arr([1.0 - math.exp(-2.0 * math.pi * v.cutoff * h) if v.cutoff > 0 else 1.0
                 for v in self.velocities], f64),
            np.zeros(len(self.velocities)), np.zeros(len(self.velocities)),
            arr([c.channel for c in self.currents], i64),
            arr([c.density * math.sqrt(0.5 / h) for c in self.currents], f64),
            arr([2.0 * c.range / 2 ** c.bits for c in self.currents], f64),
            arr([c.range for c in self.currents], f64),
            np.asarray(pwm_q, f64), sup, np.asarray(dead, f64),
            np.array(self.dead_channels or (-1,) * m, i64), np.zeros(1, i64),
            random_state(SENSOR_SEED + self.seed if self.currents else None), np.zeros(m),
            arr(cols, i64), np.zeros(len(cols)))

    def meta(self, dt: float) -> dict[str, Any]:
        """What the run's metadata says of it."""
        h = self.every * dt
        return {"control_dt": h, "control_rate_hz": 1.0 / h, "control_every": self.every,
                "delay_samples": self.delay,
                "sensors": {"encoders": [vars(e) for e in self.encoders],
                            "velocities": [vars(v) for v in self.velocities],
                            "currents": [vars(c) for c in self.currents]},
                "actuator": {"pwm_bits": self.pwm_bits, "supply": list(self.supply),
                             "dead_time": self.dead_time,
                             "pwm_frequency": self.pwm_frequency}}


# ------------------------------------------------------------------ the kernels (the loop's)


@kernel
def sense(SD, x, xm, h):
    """The sensors at a sample: each overwrites its channel of ``xm`` (x + the scenario's
    noise) from the plant's state ``x``; ``h`` [s] the sample period.

    An encoder counts whole steps (floor: the count of edges passed); a velocity estimate is
    the filtered difference of its position reading over the sample (0 at the first sample,
    which has no difference yet); a current sensor adds its noise, rounds to its ADC's step
    and clips to its 2^bits codes, -range .. range - step (a bipolar converter's
    two's-complement codes)."""
    first = SD.started[0] == 0
    for e in range(SD.enc_ch.shape[0]):
        i = SD.enc_ch[e]
        xm[i] = math.floor(x[i] / SD.enc_q[e]) * SD.enc_q[e]
    for v in range(SD.vel_ch.shape[0]):
        p = xm[SD.vel_pos[v]]
        if not first:
            raw = (p - SD.vel_prev[v]) / h
            SD.vel_f[v] += SD.vel_a[v] * (raw - SD.vel_f[v])
        SD.vel_prev[v] = p
        xm[SD.vel_ch[v]] = SD.vel_f[v]
    for c in range(SD.cur_ch.shape[0]):
        i = SD.cur_ch[c]
        r = SD.cur_range[c]
        v = x[i] + SD.cur_sigma[c] * randn(SD.RS)
        v = math.floor(v / SD.cur_q[c] + 0.5) * SD.cur_q[c]
        xm[i] = min(max(v, -r), r - SD.cur_q[c])
    SD.started[0] = 1
    return 0


@kernel
def command(SD, u, m):
    """The input commanded at a sample (``u``: what the controller part applies) into the
    delay line, and the line's oldest (``delay`` samples old; the input held before the loop
    started, until the first computed one comes out), quantized by the PWM and held within
    the supply, into ``SD.u_cmd``."""
    h = SD.head[0]
    for c in range(m):
        SD.line[h, c] = u[c]
    h = (h + 1) % (SD.delay + 1)
    SD.head[0] = h
    for c in range(m):
        v = SD.line[h, c]
        if SD.pwm_q[c] > 0.0:
            s = SD.supply[c]
            v = min(max(math.floor(v / SD.pwm_q[c] + 0.5) * SD.pwm_q[c], -s), s)
        SD.u_cmd[c] = v
    return 0


@kernel
def actuate(SD, x, m):
    """The voltage the plant holds over this physics step into ``SD.v``: the held input with
    the dead time's error against the sign of its current, within the supply (a bridge at
    full duty does not switch, and loses nothing to its dead time)."""
    for c in range(m):
        v = SD.u_cmd[c]
        i = SD.dead_ch[c]
        if SD.dead[c] > 0.0 and i >= 0:
            if x[i] > 0.0:
                v -= SD.dead[c]
            elif x[i] < 0.0:
                v += SD.dead[c]
            s = SD.supply[c]
            v = min(max(v, -s), s)
        SD.v[c] = v
    return 0


@kernel
def hold(SD, out, j, sample):
    """The controller's columns of row ``j``: kept at a sample (the values at it), repeated
    from the last sample at every other row, so that the controller's arrays are its samples
    held (zero-order) as its input is."""
    if sample:
        for q in range(SD.cols.shape[0]):
            SD.held[q] = out[j, SD.cols[q]]
    else:
        for q in range(SD.cols.shape[0]):
            out[j, SD.cols[q]] = SD.held[q]
    return 0


def inactive() -> SampledData:
    """The data a loop without ``SAMPLED`` is given (its kernels never read it)."""
    return Sampling().loop_data(1, 1.0)
