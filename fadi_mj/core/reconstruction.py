"""Model reconstruction with the observer outputs (eq. 11), for any order n and m chains."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .jit import kernel
from .system import PureFeedbackSystem


@kernel
def offsets(z, zoff, cstart, clen, has_obs, S):
    """Offsets S_k = sum_{m=1}^{k} z^m_{k-m+1} of eq. (11), every channel of every chain.

    ``S_k`` is both what is added to f_k to form fh_k and the offset between xh_{k+1} and
    x_{k+1}: ``xh_{k+1} = x_{k+1} + S_k``. Chain c holds channels ``cstart[c] ..
    cstart[c] + clen[c] - 1``; observer q's states sit at ``z[zoff[q]..]``. Without observers
    (``has_obs`` False, the ABB baseline) S = 0.
    """
    for c in range(len(cstart)):
        s0 = cstart[c]
        for kk in range(clen[c]):
            k = s0 + kk
            acc = 0.0
            if has_obs:
                for q in range(s0, k + 1):
                    acc += z[zoff[q] + k + 1 - q]
            S[k] = acc


@kernel
def reconstruct(xm, S, cstart, clen, xh):
    """xh of eq. (11): ``xh_1 = x_1``, ``xh_{k+1} = x_{k+1} + S_k`` along each chain."""
    for c in range(len(cstart)):
        s0 = cstart[c]
        xh[s0] = xm[s0]
        for kk in range(clen[c] - 1):
            k = s0 + kk
            xh[k + 1] = xm[k + 1] + S[k]


def estimate_offsets(z: Sequence[Sequence[float]]) -> list[float]:
    """Offsets S_k of eq. (11) of one chain from its observers' states ``z`` (one list per
    channel, 0-based ``S[k] = sum_{c=0}^{k} z[c][k + 1 - c]``); see :func:`offsets`."""
    n = len(z)
    flat = np.array([v for zi in z for v in zi], dtype=np.float64)
    zoff = np.cumsum([0, *(len(zi) for zi in z)]).astype(np.int64)
    S = np.zeros(n)
    offsets(flat, zoff, np.zeros(1, np.int64), np.full(1, n, np.int64), True, S)
    return [float(v) for v in S]


def reconstructed_state(x: Sequence[float], S: Sequence[float]) -> list[float]:
    """xh of eq. (11) of one chain: ``xh_1 = x_1``, ``xh_{k+1} = x_{k+1} + S_k``."""
    n = len(x)
    xh = np.zeros(n)
    reconstruct(np.asarray(x, dtype=np.float64), np.asarray(S, dtype=np.float64),
                np.zeros(1, np.int64), np.full(1, n, np.int64), xh)
    return [float(v) for v in xh]


def fh(system: PureFeedbackSystem, k: int, x: Sequence[float], s_hat: float,
       S: Sequence[float]) -> float:
    """Rebuilt channel function fh_k of eq. (11) (0-based ``k``).

    Parameters
    ----------
    system : PureFeedbackSystem
        The nominal model.
    k : int
        0-based channel.
    x : sequence of float
        States x_1..x_n (the arguments x_1..x_k written back from xh).
    s_hat : float
        Value in the last slot, in reconstructed coordinates (xh_{k+1}, or alpha_k in the
        ``virtual`` reading); for the last channel it is the input and is not shifted.
    S : sequence of float
        Offsets from :func:`estimate_offsets`.

    Notes
    -----
    ``fh_k(xh, s, z) = f_k(x_1..x_k, s - S_k) + S_k`` for k < n and
    ``fh_n(xh, u, z) = f_n(x, u) + S_n`` (eq. 48 is this for n = 2). The closed loop forms the
    same sums in :func:`fadi_mj.core.adi.controller_slots` and
    :func:`~fadi_mj.core.adi.controller_evaluate`.
    """
    n = system.n
    slot = s_hat - S[k] if k < n - 1 else s_hat
    return system.f(k, x, slot) + S[k]
