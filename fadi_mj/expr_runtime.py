"""What compiled expressions call: total math functions and the seeded random draws.

Every function here is a kernel (:mod:`fadi_mj.core.jit`) with IEEE 754 semantics on both
paths: outside its domain a function gives NaN, an overflow gives +-inf, a division by zero
+-inf or NaN, and nothing raises, so that a run that leaves a domain stops with a divergence
message naming the quantity instead of a traceback. ``log(0)`` is NaN, not -inf (as Python's
``math.log``, which refuses 0).

The random draws reproduce Python's :class:`random.Random` exactly (Mersenne Twister MT19937,
``random()`` with 53-bit resolution, ``gauss()`` by the Box-Muller pair it caches), so a seed
gives the same noise on the compiled and the Python path and the same as ``random.Random(seed)``.
"""

from __future__ import annotations

import math
import random
from collections import namedtuple

import numpy as np

from .core.jit import kernel

#: Largest arguments of exp, sinh and cosh with a finite result (beyond: +-inf).
EXP_MAX = 709.782712893384
SINH_MAX = 710.4758600739439
TWOPI = 2.0 * math.pi

#: State of the random draws: ``mt`` the 624 words of MT19937 and the index (int64[625]),
#: ``g`` (has a cached Gaussian, its value) as float64[2].
RandomState = namedtuple("RandomState", ["mt", "g"])


def random_state(seed: int | None) -> RandomState:
    """The state of ``random.Random(seed)`` as arrays the kernels advance (None: unused)."""
    if seed is None:
        return RandomState(np.zeros(625, np.int64), np.zeros(2))
    _, words, gauss_next = random.Random(seed).getstate()
    g = np.zeros(2) if gauss_next is None else np.array([1.0, gauss_next])
    return RandomState(np.array(words, dtype=np.int64), g)


@kernel
def _genrand(mt):
    """Next 32-bit word of MT19937 (Matsumoto & Nishimura 1998), as CPython's ``_random``."""
    i = mt[624]
    if i >= 624:
        for kk in range(624):
            y = (mt[kk] & 0x80000000) | (mt[(kk + 1) % 624] & 0x7FFFFFFF)
            v = mt[(kk + 397) % 624] ^ (y >> 1)
            if y & 1:
                v ^= 0x9908B0DF
            mt[kk] = v
        i = 0
    y = mt[i]
    mt[624] = i + 1
    y ^= y >> 11
    y ^= (y << 7) & 0x9D2C5680
    y ^= (y << 15) & 0xEFC60000
    y ^= y >> 18
    return y


@kernel
def rand(rs):
    """Uniform on [0, 1) with 53-bit resolution (``random.random()``)."""
    a = _genrand(rs.mt) >> 5
    b = _genrand(rs.mt) >> 6
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0)


@kernel
def randn(rs):
    """Standard normal (``random.gauss(0.0, 1.0)``: Box-Muller, the second value cached)."""
    if rs.g[0] != 0.0:
        rs.g[0] = 0.0
        z = rs.g[1]
    else:
        x2pi = rand(rs) * TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - rand(rs)))
        z = math.cos(x2pi) * g2rad
        rs.g[0] = 1.0
        rs.g[1] = math.sin(x2pi) * g2rad
    return 0.0 + z * 1.0


def _trig_py(fn):
    def total(a: float) -> float:  # Python's math raises for +-inf; C gives NaN
        return fn(a) if not math.isinf(a) else math.nan

    return total


@kernel(pure=_trig_py(math.sin))
def f_sin(a):
    return math.sin(a)


@kernel(pure=_trig_py(math.cos))
def f_cos(a):
    return math.cos(a)


@kernel(pure=_trig_py(math.tan))
def f_tan(a):
    return math.tan(a)


@kernel
def f_asin(a):
    return math.asin(a) if -1.0 <= a <= 1.0 else math.nan


@kernel
def f_acos(a):
    return math.acos(a) if -1.0 <= a <= 1.0 else math.nan


@kernel
def f_atan(a):
    return math.atan(a)


@kernel
def f_sinh(a):
    if a > SINH_MAX:
        return math.inf
    if a < -SINH_MAX:
        return -math.inf
    return math.sinh(a)


@kernel
def f_cosh(a):
    if abs(a) > SINH_MAX:
        return math.inf
    return math.cosh(a)


@kernel
def f_tanh(a):
    return math.tanh(a)


@kernel
def f_exp(a):
    if a > EXP_MAX:
        return math.inf
    return math.exp(a)


@kernel
def f_log(a):
    return math.log(a) if a > 0.0 else math.nan


@kernel
def f_sqrt(a):
    return math.sqrt(a) if a >= 0.0 else math.nan


@kernel
def f_abs(a):
    return abs(a)


@kernel
def f_sign(a):
    if a > 0.0:
        return 1.0
    if a < 0.0:
        return -1.0
    return 0.0


@kernel
def f_div(a, b):
    """a / b, IEEE: +-inf for a nonzero a over a zero b, NaN for 0/0."""
    if b == 0.0:
        if a == 0.0 or math.isnan(a):
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)
    return a / b


def _pow_py(a: float, b: float) -> float:
    """The C library's pow, as the compiled path calls it (numpy's power is not: it squares
    for an exponent of 2, which differs from glibc's pow in the last bit for about one base
    in 1,300); numpy's IEEE results where Python's math.pow raises instead (a negative base
    with a non-integer exponent, overflow, a zero base with a negative exponent)."""
    try:
        return math.pow(a, b)
    except (ValueError, OverflowError):
        with np.errstate(all="ignore"):
            return float(np.power(np.float64(a), np.float64(b)))


@kernel(pure=_pow_py)
def f_pow(a, b):
    """a ** b, IEEE (the C library's pow): NaN for a negative base with a non-integer
    exponent, +-inf on overflow and for a zero base with a negative exponent."""
    return a**b
