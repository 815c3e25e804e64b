"""How far the general compiled loop is from a hand-written one doing the same arithmetic.

    python bench/hand_written.py             # ~30 s; prints a Markdown table

Example 1 as shipped (``numerical``: implicit observers, explicit-Euler fast states, the
sampled input, RK4 plant, dt = 1e-5 s) written by hand as one numba function over scalars:
the two observers (orders 2 and 1), the reconstruction (eq. 11), the controller (eqs. 14-32),
the disturbances and RK4, every operation in the order fadi-mj's kernels take it, and the
same 20 values stored per step. It leaves out what the general loop does besides that
arithmetic: the divergence checks, the reference's evaluation (it is 0), the rows-written
counter and the (empty) plant extras. Before timing, the script checks that both loops give
the same numbers bit for bit (x, u, d, the observers' z, alpha) at every step of the whole
10 s; it stops if they do not. Both loops are then timed alternately in this one process
(best of 5), over the first 0.2 s (the start-up, where the observer of x1 never slides) and
the whole 10 s.

This is a reference for the general loop's cost only: it holds one system and one set of
options, and it is not part of the package.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load
from fadi_mj.studies.bench import _kernel_time


@numba.njit(inline="always")
def _f0(x0, s0, g1):
    gx = g1 * x0
    return 0.4 * s0 + 0.5 * s0 * s0 * s0 + math.log1p(gx * gx)


@numba.njit(inline="always")
def _f1(x0, x1, s1, g1, g2):
    a = 1.0 + g1 * x1
    return x1 * x1 * s1 + math.tanh(s1) + g2 * x0 * x0 / (a * a + x1 * x1)


@numba.njit(inline="always")
def _sat(s, M):
    if s > M:
        return M
    if s < -M:
        return -M
    return s


@numba.njit(inline="always")
def _root2(a0, a1, a2, B):
    rho = B ** (1.0 / 3)
    alt = (B - 1.0) / a1
    if alt < rho:
        rho = alt
    for _ in range(60):
        p = 1.0
        dp = 0.0
        dp = dp * rho + p
        p = p * rho + a0
        dp = dp * rho + p
        p = p * rho + a1
        dp = dp * rho + p
        p = p * rho + a2
        new = rho - (p - B) / dp
        if new <= 0.0:
            new = 0.5 * rho
        if abs(rho - new) <= 1e-15 * new:
            return new
        rho = new
    return rho


@numba.njit(error_model="numpy")
def hand_loop(N, out, x0, x1, kg, an, kq, cof, c, dt, g1, g2, M, K0, K1, eps, eps1):
    """Steps 0 .. N - 1 of example 1; row k % len(out) of ``out`` holds step k."""
    za0, za1, za2, zb0, zb1 = x0, 0.0, 0.0, x1, 0.0  # estimates
    sa0, sa1, sa2, sb0, sb1 = x0, 0.0, 0.0, x1, 0.0  # the implicit observers' states
    alpha = u = omega = 0.0
    fp0 = fp1 = vprev = 0.0
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for k in range(N):
        t = k * dt
        xm0, xm1 = x0, x1
        if k > 0:
            F0 = 0.5 * dt * (_f0(xm0, xm1, g1) + fp0)
            F1 = 0.5 * dt * (_f1(xm0, xm1, vprev, g1, g2) + fp1)
            acc = 0.0 + 1.0 * sa0           # observer of x1, r = 2
            acc += dt * sa1
            acc += (dt * dt) * sa2
            Tl = dt * dt * dt
            b = xm0 - F0 - acc
            B = abs(b) / (kg[2] * Tl)
            if B <= 1.0:
                q0, q1, q2 = 0.0, 0.0, b / (Tl / dt)
            else:
                sz = dt * kq[0] * _root2(an[0], an[1], an[2], B)
                sg = 1.0 if b > 0.0 else -1.0
                q2 = sg * dt * kg[2] * 1.0
                q1 = sg * dt * kg[1] * sz
                q0 = sg * dt * kg[0] * (sz * sz)
            sa2 += q2
            sa1 = sa1 + dt * sa2 + q1
            sa0 = sa0 + dt * sa1 + q0
            sa0 += F0
            za0 = 0.0 + cof[0] * 1.0 * sa0
            za0 += cof[1] * dt * sa1
            za0 += cof[2] * (dt * dt) * sa2
            za1 = 0.0 + cof[4] * 1.0 * sa1
            za1 += cof[5] * dt * sa2
            za2 = 0.0 + cof[8] * 1.0 * sa2
            acc = 0.0 + 1.0 * sb0           # observer of x2, r = 1
            acc += dt * sb1
            Tl = dt * dt
            b = xm1 - F1 - acc
            B = abs(b) / (kg[4] * Tl)
            if B <= 1.0:
                p0, p1 = 0.0, b / (Tl / dt)
            else:
                a0 = an[3]
                sz = dt * kq[1] * (0.5 * (-a0 + math.sqrt(a0 * a0 + 4.0 * (B - 1.0))))
                sg = 1.0 if b > 0.0 else -1.0
                p1 = sg * dt * kg[4] * 1.0
                p0 = sg * dt * kg[3] * sz
            sb1 += p1
            sb0 = sb0 + dt * sb1 + p0
            sb0 += F1
            zb0 = 0.0 + cof[9] * 1.0 * sb0
            zb0 += cof[10] * dt * sb1
            zb1 = 0.0 + cof[12] * 1.0 * sb1
        S0 = 0.0 + za1                      # eq. (11)
        S1 = 0.0 + za2 + zb1
        xh0, xh1 = xm0, xm1 + S0
        fc0 = _f0(xm0, xh1 - S0, g1)
        fc1 = _f1(xm0, xm1, u, g1, g2)
        v = _sat(u, M)
        fo0 = _f0(xm0, xm1, g1)
        fo1 = _f1(xm0, xm1, v, g1, g2)
        fp0, fp1, vprev = fo0, fo1, v
        e0 = xh0 - 0.0
        da = -1.0 * (K0 * e0 + (fc0 + S0) - 0.0) / eps
        e1 = xh1 - alpha
        fu = fc1 + S1
        du = -1.0 * (K1 * e1 + fu - da + omega) / eps
        domega = ((fo1 + S1) - fu - omega) / eps1
        sn = math.sin(c[1] * t)
        d0 = c[0] + x0 + sn
        d1 = c[2] + c[1] * sn
        j = k % out.shape[0]
        out[j, 0], out[j, 1], out[j, 2], out[j, 3], out[j, 4] = t, x0, x1, xm0, xm1
        out[j, 5], out[j, 6], out[j, 7], out[j, 8], out[j, 9] = 0.0, 0.0, u, v, d0
        out[j, 10], out[j, 11], out[j, 12], out[j, 13], out[j, 14] = d1, za0, za1, za2, zb0
        out[j, 15], out[j, 16], out[j, 17], out[j, 18], out[j, 19] = zb1, alpha, omega, e0, e1
        alpha += dt * da
        u = u + dt * du
        omega += dt * domega
        k10, k11 = fo0 + d0, fo1 + d1       # RK4, its first f the observers'
        y0, y1 = x0 + h2 * k10, x1 + h2 * k11
        sn = math.sin(c[1] * (t + h2))
        k20 = _f0(y0, y1, g1) + (c[0] + y0 + sn)
        k21 = _f1(y0, y1, v, g1, g2) + (c[2] + c[1] * sn)
        y0, y1 = x0 + h2 * k20, x1 + h2 * k21
        sn = math.sin(c[1] * (t + h2))
        k30 = _f0(y0, y1, g1) + (c[0] + y0 + sn)
        k31 = _f1(y0, y1, v, g1, g2) + (c[2] + c[1] * sn)
        y0, y1 = x0 + dt * k30, x1 + dt * k31
        sn = math.sin(c[1] * (t + dt))
        k40 = _f0(y0, y1, g1) + (c[0] + y0 + sn)
        k41 = _f1(y0, y1, v, g1, g2) + (c[2] + c[1] * sn)
        x0 = x0 + h6 * (k10 + 2.0 * k20 + 2.0 * k30 + k40)
        x1 = x1 + h6 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
    return x0


def _arguments(sc):
    """The hand loop's numbers, read from the scenario (which must be example 1 as shipped)."""
    shipped = (sc.system.kind == "numerical" and sc.controller.kind == "fadi"
               and sc.observer.discretization == "implicit"
               and sc.controller.discretization == "euler"
               and sc.controller.applied == "sampled" and sc.controller.antiwindup == "none"
               and sc.controller.reading == "measured" and sc.noise_exprs is None
               and sc.disturbance.d == ("15 + x1 + sin(5*t)", "3 + 5*sin(5*t)")
               and sc.reference.y == "0")
    if not shipped:
        raise SystemExit("bench/hand_written.py holds example 1 as shipped only")
    mem = sc.make_controller().observers.memory
    p = sc.system.constants
    return (float(sc.initial.x[0]), float(sc.initial.x[1]), mem.kg, mem.an, mem.kq, mem.cof,
            np.array([15.0, 5.0, 3.0]), sc.dt, p["gamma1"], p["gamma2"], p["M"],
            sc.controller.k[0], sc.controller.k[1], sc.controller.eps, sc.controller.eps1)


def main() -> None:
    sc = load("numerical")
    args = _arguments(sc)
    steps = round(sc.horizon / sc.dt)
    out = np.zeros((steps, 20))
    hand_loop(steps, out, *args)
    res = run_scenario(sc, kernel="compiled")
    for name, ours, cols in (("x", res.x, slice(1, 3)), ("u", res.u[:, :1], slice(7, 8)),
                             ("d", res.d, slice(9, 11)), ("z", res.z, slice(11, 16)),
                             ("alpha", res.alpha, slice(16, 17))):
        if not np.array_equal(ours[:steps], out[:, cols]):
            raise SystemExit(f"the hand-written loop's {name} differs from fadi-mj's")
    print(f"The hand-written loop and fadi-mj's give the same x, u, d, z and alpha bit for bit "
          f"at all {steps} steps.\n")
    del res
    out = np.zeros((65536, 20))
    print("| steps | fadi-mj's loop [us/step] | hand-written [us/step] | ratio |")
    print("|---|---|---|---|")
    for n, label in ((20_000, "first 0.2 s"), (steps, "whole 10 s")):
        short = load("numerical", [f"horizon={n * sc.dt:g}"])
        _kernel_time(load("numerical", ["horizon=0.01"]), None)
        ours, hand = [], []
        for _ in range(5):
            ours.append(_kernel_time(short, None))
            t0 = time.perf_counter()
            hand_loop(n, out, *args)
            hand.append((time.perf_counter() - t0) / n)
        a, b = min(ours) * 1e6, min(hand) * 1e6
        print(f"| {n} ({label}) | {a:.3f} | {b:.3f} | {a / b:.2f} |")


if __name__ == "__main__":
    main()
