"""The rigid-body dynamics of :mod:`fadi_mj.core.rigid` as kernels (:mod:`fadi_mj.core.jit`):
flat constants, preallocated scratch, no allocation, for a compiled loop (issue 32).

The same algorithms (Featherstone's RNEA and CRBA) over a serial chain, written with
3-vectors in each body's coordinates: a spatial motion vector is (w, v), the angular and the
linear velocity of the body's origin; a force (n, f), the moment about the origin and the
force. Body i's hinge has the motion subspace (a, b), a its axis and b = anchor x a; X, from
its parent's coordinates to its own, maps a motion (w, v) to (E w, E (v + w x o)) with E the
rotation parent -> body and o its origin in the parent; X^T maps a force (n, f) back to
(E^T n + o x E^T f, E^T f). ``tests/test_rigid.py`` holds them to :mod:`fadi_mj.core.rigid`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any

import numpy as np

from .jit import kernel

#: One body's block in :func:`tree_constants`: frame origin (3) and rotation (9, row-major)
#: in its parent at q = ref, hinge anchor (3) and axis (3), mass, centre of mass (3), inertia
#: about it (9, row-major), ref, armature, the hinge's viscous damping.
O_POS, O_ROT, O_ANCHOR, O_AXIS, O_MASS, O_COM, O_INERTIA, O_REF, O_ARM, O_DAMP = (
    0, 3, 12, 15, 18, 19, 22, 31, 32, 33)
BODY = 34
#: Before the blocks: n, then gravity (3) [m/s^2].
HEAD = 4

#: The scratch (:func:`tree_scratch`): per body the rotation parent -> body ``E`` (n, 3, 3),
#: its origin in the parent ``o`` (n, 3), velocity ``w``, ``v``, acceleration ``aw``,
#: ``av`` and force ``fn``, ``fl`` (n, 3 each); the composite inertia ``cm`` (n), ``ch``
#: (n, 3) (first moment), ``cI`` (n, 3, 3) (about the origin); 3-vectors ``t``, ``u``
#: (2, 3), and ``rhs`` (n).
TreeScratch = namedtuple("TreeScratch", ["E", "o", "w", "v", "aw", "av", "fn", "fl", "cm",
                                         "ch", "cI", "t", "rhs"])


def tree_constants(tree: Any) -> np.ndarray:
    """The flat constants of a serial :class:`fadi_mj.core.rigid.Tree` (body i's parent
    i - 1)."""
    n = tree.n
    if not np.array_equal(tree.parent, np.arange(-1, n - 1)):
        raise ValueError("tree: the kernels take a serial chain (body i's parent i - 1)")
    p = np.zeros(HEAD + BODY * n)
    p[0], p[1:4] = n, tree.gravity
    for i in range(n):
        b = HEAD + BODY * i
        p[b + O_POS:b + O_POS + 3] = tree.pos[i]
        p[b + O_ROT:b + O_ROT + 9] = np.asarray(tree.rot[i]).ravel()
        p[b + O_ANCHOR:b + O_ANCHOR + 3] = tree.anchor[i]
        p[b + O_AXIS:b + O_AXIS + 3] = tree.axis[i]
        p[b + O_MASS] = tree.mass[i]
        p[b + O_COM:b + O_COM + 3] = tree.com[i]
        p[b + O_INERTIA:b + O_INERTIA + 9] = np.asarray(tree.inertia[i]).ravel()
        p[b + O_REF] = tree.ref[i]
        p[b + O_ARM] = tree.armature[i]
        p[b + O_DAMP] = tree.damping[i]
    return p


def tree_scratch(n: int) -> TreeScratch:
    """Scratch for n bodies."""
    def v3() -> np.ndarray:
        return np.zeros((n, 3))

    return TreeScratch(np.zeros((n, 3, 3)), v3(), v3(), v3(), v3(), v3(), v3(), v3(),
                       np.zeros(n), v3(), np.zeros((n, 3, 3)), np.zeros((2, 3)), np.zeros(n))


@kernel
def tree_kinematics(p, q, K):
    """``K.E[i]`` (rotation parent -> body i) and ``K.o[i]`` (body i's origin in its parent)
    at the angles ``q``: E = (rot R)^T, o = pos + rot (anchor - R anchor), R the rotation by
    q - ref about the axis (Rodrigues)."""
    n = int(p[0])
    for i in range(n):
        b = HEAD + BODY * i
        ax, ay, az = p[b + O_AXIS], p[b + O_AXIS + 1], p[b + O_AXIS + 2]
        th = q[i] - p[b + O_REF]
        c = math.cos(th)
        s = math.sin(th)
        t = 1.0 - c
        r00, r01, r02 = c + t * ax * ax, t * ax * ay - s * az, t * ax * az + s * ay
        r10, r11, r12 = t * ay * ax + s * az, c + t * ay * ay, t * ay * az - s * ax
        r20, r21, r22 = t * az * ax - s * ay, t * az * ay + s * ax, c + t * az * az
        px, py, pz = p[b + O_ANCHOR], p[b + O_ANCHOR + 1], p[b + O_ANCHOR + 2]
        dx = px - (r00 * px + r01 * py + r02 * pz)
        dy = py - (r10 * px + r11 * py + r12 * pz)
        dz = pz - (r20 * px + r21 * py + r22 * pz)
        for r in range(3):
            g0, g1, g2 = p[b + O_ROT + 3 * r], p[b + O_ROT + 3 * r + 1], p[b + O_ROT + 3 * r + 2]
            # row r of rot R is column r of E
            K.E[i, 0, r] = g0 * r00 + g1 * r10 + g2 * r20
            K.E[i, 1, r] = g0 * r01 + g1 * r11 + g2 * r21
            K.E[i, 2, r] = g0 * r02 + g1 * r12 + g2 * r22
            K.o[i, r] = p[b + O_POS + r] + g0 * dx + g1 * dy + g2 * dz
    return 0


@kernel
def _cross_into(a0, a1, a2, b0, b1, b2, out, k):
    """out[k] = a x b."""
    out[k, 0] = a1 * b2 - a2 * b1
    out[k, 1] = a2 * b0 - a0 * b2
    out[k, 2] = a0 * b1 - a1 * b0
    return 0


@kernel
def tree_rnea(p, q, qd, qdd, gravity, K, tau):
    """Joint torques [N m] into ``tau`` for the accelerations ``qdd`` at (q, qd), the
    armature's part left out: :func:`fadi_mj.core.rigid.rnea` (``gravity``: 1.0 with it,
    0.0 without)."""
    n = int(p[0])
    tree_kinematics(p, q, K)
    t = K.t
    for i in range(n):
        b = HEAD + BODY * i
        E = K.E[i]
        ox, oy, oz = K.o[i, 0], K.o[i, 1], K.o[i, 2]
        if i == 0:
            wp0 = wp1 = wp2 = vp0 = vp1 = vp2 = aw0 = aw1 = aw2 = 0.0
            av0, av1, av2 = -gravity * p[1], -gravity * p[2], -gravity * p[3]
        else:
            wp0, wp1, wp2 = K.w[i - 1, 0], K.w[i - 1, 1], K.w[i - 1, 2]
            vp0, vp1, vp2 = K.v[i - 1, 0], K.v[i - 1, 1], K.v[i - 1, 2]
            aw0, aw1, aw2 = K.aw[i - 1, 0], K.aw[i - 1, 1], K.aw[i - 1, 2]
            av0, av1, av2 = K.av[i - 1, 0], K.av[i - 1, 1], K.av[i - 1, 2]
        # X applied: (E w, E (v + w x o)), the velocity and the acceleration alike
        _cross_into(wp0, wp1, wp2, ox, oy, oz, t, 0)
        _cross_into(aw0, aw1, aw2, ox, oy, oz, t, 1)
        a0, a1, a2 = p[b + O_AXIS], p[b + O_AXIS + 1], p[b + O_AXIS + 2]
        pa0, pa1, pa2 = p[b + O_ANCHOR], p[b + O_ANCHOR + 1], p[b + O_ANCHOR + 2]
        s0, s1, s2 = pa1 * a2 - pa2 * a1, pa2 * a0 - pa0 * a2, pa0 * a1 - pa1 * a0
        for r in range(3):
            K.w[i, r] = E[r, 0] * wp0 + E[r, 1] * wp1 + E[r, 2] * wp2
            K.v[i, r] = (E[r, 0] * (vp0 + t[0, 0]) + E[r, 1] * (vp1 + t[0, 1])
                         + E[r, 2] * (vp2 + t[0, 2]))
            K.aw[i, r] = E[r, 0] * aw0 + E[r, 1] * aw1 + E[r, 2] * aw2
            K.av[i, r] = (E[r, 0] * (av0 + t[1, 0]) + E[r, 1] * (av1 + t[1, 1])
                          + E[r, 2] * (av2 + t[1, 2]))
        qi, ai = qd[i], qdd[i]
        K.w[i, 0] += a0 * qi
        K.w[i, 1] += a1 * qi
        K.w[i, 2] += a2 * qi
        K.v[i, 0] += s0 * qi
        K.v[i, 1] += s1 * qi
        K.v[i, 2] += s2 * qi
        w0, w1, w2 = K.w[i, 0], K.w[i, 1], K.w[i, 2]
        v0, v1, v2 = K.v[i, 0], K.v[i, 1], K.v[i, 2]
        # + S qdd + (w, v) x (a qd, b qd) = (w x a qd, w x b qd + v x a qd)
        _cross_into(w0, w1, w2, a0 * qi, a1 * qi, a2 * qi, t, 0)
        K.aw[i, 0] += a0 * ai + t[0, 0]
        K.aw[i, 1] += a1 * ai + t[0, 1]
        K.aw[i, 2] += a2 * ai + t[0, 2]
        _cross_into(w0, w1, w2, s0 * qi, s1 * qi, s2 * qi, t, 0)
        _cross_into(v0, v1, v2, a0 * qi, a1 * qi, a2 * qi, t, 1)
        K.av[i, 0] += s0 * ai + t[0, 0] + t[1, 0]
        K.av[i, 1] += s1 * ai + t[0, 1] + t[1, 1]
        K.av[i, 2] += s2 * ai + t[0, 2] + t[1, 2]
        # f = I a + (w, v) x* I (w, v); I (xw, xv) = (Io xw + h x xv, m xv - h x xw),
        # Io = Ic - m c x (c x .), h = m c; (w, v) x* (n, f) = (w x n + v x f, w x f)
        m = p[b + O_MASS]
        c0, c1, c2 = p[b + O_COM], p[b + O_COM + 1], p[b + O_COM + 2]
        for which in range(2):
            if which == 0:
                x0, x1, x2 = K.aw[i, 0], K.aw[i, 1], K.aw[i, 2]
                y0, y1, y2 = K.av[i, 0], K.av[i, 1], K.av[i, 2]
            else:
                x0, x1, x2, y0, y1, y2 = w0, w1, w2, v0, v1, v2
            cx0, cx1, cx2 = c1 * x2 - c2 * x1, c2 * x0 - c0 * x2, c0 * x1 - c1 * x0
            n0 = (p[b + O_INERTIA] * x0 + p[b + O_INERTIA + 1] * x1 + p[b + O_INERTIA + 2] * x2
                  - m * (c1 * cx2 - c2 * cx1) + m * (c1 * y2 - c2 * y1))
            n1 = (p[b + O_INERTIA + 3] * x0 + p[b + O_INERTIA + 4] * x1
                  + p[b + O_INERTIA + 5] * x2 - m * (c2 * cx0 - c0 * cx2)
                  + m * (c2 * y0 - c0 * y2))
            n2 = (p[b + O_INERTIA + 6] * x0 + p[b + O_INERTIA + 7] * x1
                  + p[b + O_INERTIA + 8] * x2 - m * (c0 * cx1 - c1 * cx0)
                  + m * (c0 * y1 - c1 * y0))
            f0, f1, f2 = m * (y0 - cx0), m * (y1 - cx1), m * (y2 - cx2)
            if which == 0:
                K.fn[i, 0], K.fn[i, 1], K.fn[i, 2] = n0, n1, n2
                K.fl[i, 0], K.fl[i, 1], K.fl[i, 2] = f0, f1, f2
            else:
                _cross_into(w0, w1, w2, n0, n1, n2, t, 0)
                _cross_into(v0, v1, v2, f0, f1, f2, t, 1)
                K.fn[i, 0] += t[0, 0] + t[1, 0]
                K.fn[i, 1] += t[0, 1] + t[1, 1]
                K.fn[i, 2] += t[0, 2] + t[1, 2]
                _cross_into(w0, w1, w2, f0, f1, f2, t, 0)
                K.fl[i, 0] += t[0, 0]
                K.fl[i, 1] += t[0, 1]
                K.fl[i, 2] += t[0, 2]
    for i in range(n - 1, -1, -1):
        b = HEAD + BODY * i
        a0, a1, a2 = p[b + O_AXIS], p[b + O_AXIS + 1], p[b + O_AXIS + 2]
        pa0, pa1, pa2 = p[b + O_ANCHOR], p[b + O_ANCHOR + 1], p[b + O_ANCHOR + 2]
        s0, s1, s2 = pa1 * a2 - pa2 * a1, pa2 * a0 - pa0 * a2, pa0 * a1 - pa1 * a0
        tau[i] = (a0 * K.fn[i, 0] + a1 * K.fn[i, 1] + a2 * K.fn[i, 2]
                  + s0 * K.fl[i, 0] + s1 * K.fl[i, 1] + s2 * K.fl[i, 2])
        if i > 0:  # X^T f into the parent: (E^T n + o x E^T f, E^T f)
            E = K.E[i]
            for r in range(3):
                t[0, r] = E[0, r] * K.fn[i, 0] + E[1, r] * K.fn[i, 1] + E[2, r] * K.fn[i, 2]
                t[1, r] = E[0, r] * K.fl[i, 0] + E[1, r] * K.fl[i, 1] + E[2, r] * K.fl[i, 2]
            ox, oy, oz = K.o[i, 0], K.o[i, 1], K.o[i, 2]
            K.fn[i - 1, 0] += t[0, 0] + oy * t[1, 2] - oz * t[1, 1]
            K.fn[i - 1, 1] += t[0, 1] + oz * t[1, 0] - ox * t[1, 2]
            K.fn[i - 1, 2] += t[0, 2] + ox * t[1, 1] - oy * t[1, 0]
            K.fl[i - 1, 0] += t[1, 0]
            K.fl[i - 1, 1] += t[1, 1]
            K.fl[i - 1, 2] += t[1, 2]
    return 0


@kernel
def tree_crba(p, q, K, H):
    """The mass matrix M(q) [kg m^2] into ``H`` (n x n), the armature on its diagonal:
    :func:`fadi_mj.core.rigid.mass_matrix`."""
    n = int(p[0])
    tree_kinematics(p, q, K)
    for i in range(n):  # each body's own: mass, first moment, inertia about its origin
        b = HEAD + BODY * i
        m = p[b + O_MASS]
        c0, c1, c2 = p[b + O_COM], p[b + O_COM + 1], p[b + O_COM + 2]
        cc = c0 * c0 + c1 * c1 + c2 * c2
        K.cm[i] = m
        K.ch[i, 0], K.ch[i, 1], K.ch[i, 2] = m * c0, m * c1, m * c2
        for j in range(3):
            cj = c0 if j == 0 else (c1 if j == 1 else c2)
            for k in range(3):
                ck = c0 if k == 0 else (c1 if k == 1 else c2)
                K.cI[i, j, k] = p[b + O_INERTIA + 3 * j + k] + m * ((cc if j == k else 0.0)
                                                                    - cj * ck)
    for i in range(n - 1, 0, -1):  # the composite of i into its parent's coordinates
        E = K.E[i]
        m = K.cm[i]
        o0, o1, o2 = K.o[i, 0], K.o[i, 1], K.o[i, 2]
        h0 = E[0, 0] * K.ch[i, 0] + E[1, 0] * K.ch[i, 1] + E[2, 0] * K.ch[i, 2]
        h1 = E[0, 1] * K.ch[i, 0] + E[1, 1] * K.ch[i, 1] + E[2, 1] * K.ch[i, 2]
        h2 = E[0, 2] * K.ch[i, 0] + E[1, 2] * K.ch[i, 1] + E[2, 2] * K.ch[i, 2]
        oh = o0 * h0 + o1 * h1 + o2 * h2
        oo = o0 * o0 + o1 * o1 + o2 * o2
        for j in range(3):
            oj = o0 if j == 0 else (o1 if j == 1 else o2)
            hj = h0 if j == 0 else (h1 if j == 1 else h2)
            for k in range(3):
                ok = o0 if k == 0 else (o1 if k == 1 else o2)
                hk = h0 if k == 0 else (h1 if k == 1 else h2)
                rot = 0.0  # (E^T cI E)_jk
                for r in range(3):
                    for s in range(3):
                        rot += E[r, j] * K.cI[i, r, s] * E[s, k]
                d = 1.0 if j == k else 0.0
                # the origin moved by o: - (o x h x + h x o x) - m o x o x
                K.cI[i - 1, j, k] += (rot - (hj * ok + oj * hk - 2.0 * d * oh)
                                      - m * (oj * ok - d * oo))
        K.cm[i - 1] += m
        K.ch[i - 1, 0] += h0 + m * o0
        K.ch[i - 1, 1] += h1 + m * o1
        K.ch[i - 1, 2] += h2 + m * o2
    t = K.t
    for i in range(n):
        b = HEAD + BODY * i
        a0, a1, a2 = p[b + O_AXIS], p[b + O_AXIS + 1], p[b + O_AXIS + 2]
        pa0, pa1, pa2 = p[b + O_ANCHOR], p[b + O_ANCHOR + 1], p[b + O_ANCHOR + 2]
        s0, s1, s2 = pa1 * a2 - pa2 * a1, pa2 * a0 - pa0 * a2, pa0 * a1 - pa1 * a0
        m = K.cm[i]
        h0, h1, h2 = K.ch[i, 0], K.ch[i, 1], K.ch[i, 2]
        # F = Ic S = (Io a + h x b, m b - h x a)
        for r in range(3):
            t[0, r] = K.cI[i, r, 0] * a0 + K.cI[i, r, 1] * a1 + K.cI[i, r, 2] * a2
        t[0, 0] += h1 * s2 - h2 * s1
        t[0, 1] += h2 * s0 - h0 * s2
        t[0, 2] += h0 * s1 - h1 * s0
        t[1, 0] = m * s0 - (h1 * a2 - h2 * a1)
        t[1, 1] = m * s1 - (h2 * a0 - h0 * a2)
        t[1, 2] = m * s2 - (h0 * a1 - h1 * a0)
        H[i, i] = (a0 * t[0, 0] + a1 * t[0, 1] + a2 * t[0, 2] + s0 * t[1, 0] + s1 * t[1, 1]
                   + s2 * t[1, 2] + p[b + O_ARM])
        for j in range(i, 0, -1):  # F to body j - 1's coordinates: X_j^T F
            E = K.E[j]
            n0 = E[0, 0] * t[0, 0] + E[1, 0] * t[0, 1] + E[2, 0] * t[0, 2]
            n1 = E[0, 1] * t[0, 0] + E[1, 1] * t[0, 1] + E[2, 1] * t[0, 2]
            n2 = E[0, 2] * t[0, 0] + E[1, 2] * t[0, 1] + E[2, 2] * t[0, 2]
            f0 = E[0, 0] * t[1, 0] + E[1, 0] * t[1, 1] + E[2, 0] * t[1, 2]
            f1 = E[0, 1] * t[1, 0] + E[1, 1] * t[1, 1] + E[2, 1] * t[1, 2]
            f2 = E[0, 2] * t[1, 0] + E[1, 2] * t[1, 1] + E[2, 2] * t[1, 2]
            o0, o1, o2 = K.o[j, 0], K.o[j, 1], K.o[j, 2]
            t[0, 0] = n0 + o1 * f2 - o2 * f1
            t[0, 1] = n1 + o2 * f0 - o0 * f2
            t[0, 2] = n2 + o0 * f1 - o1 * f0
            t[1, 0], t[1, 1], t[1, 2] = f0, f1, f2
            bj = HEAD + BODY * (j - 1)
            a0, a1, a2 = p[bj + O_AXIS], p[bj + O_AXIS + 1], p[bj + O_AXIS + 2]
            pa0, pa1, pa2 = p[bj + O_ANCHOR], p[bj + O_ANCHOR + 1], p[bj + O_ANCHOR + 2]
            s0, s1, s2 = pa1 * a2 - pa2 * a1, pa2 * a0 - pa0 * a2, pa0 * a1 - pa1 * a0
            H[i, j - 1] = H[j - 1, i] = (a0 * t[0, 0] + a1 * t[0, 1] + a2 * t[0, 2]
                                         + s0 * t[1, 0] + s1 * t[1, 1] + s2 * t[1, 2])
    return 0


@kernel
def tree_forward(p, q, qd, tau, K, H, acc):
    """The accelerations [rad/s^2] under the joint torques ``tau`` into ``acc``: M^-1 (tau -
    bias - damping qd) by a Cholesky factorization of M in ``H`` (its lower triangle):
    :func:`fadi_mj.core.rigid.forward`."""
    n = int(p[0])
    for i in range(n):
        K.rhs[i] = 0.0
    tree_rnea(p, q, qd, K.rhs, 1.0, K, acc)  # the bias into acc (qdd = 0: rhs is zero)
    for i in range(n):
        K.rhs[i] = tau[i] - acc[i] - p[HEAD + BODY * i + O_DAMP] * qd[i]
    tree_crba(p, q, K, H)
    cholesky(H, n)
    cholesky_solve(H, n, K.rhs, acc)
    return 0


@kernel
def cholesky(H, n):
    """H = L L^T in place (L in the lower triangle of ``H``; its upper triangle left as it
    was), for a symmetric positive definite ``H`` (n x n)."""
    for j in range(n):
        d = H[j, j]
        for k in range(j):
            d -= H[j, k] * H[j, k]
        d = math.sqrt(d)
        H[j, j] = d
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= H[i, k] * H[j, k]
            H[i, j] = s / d
    return 0


@kernel
def cholesky_solve(H, n, b, out):
    """``out`` = (L L^T)^-1 ``b`` with L in the lower triangle of ``H`` (:func:`cholesky`):
    L y = b, then L^T out = y (``out`` may not be ``b``)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= H[i, k] * out[k]
        out[i] = s / H[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= H[k, i] * out[k]
        out[i] = s / H[i, i]
    return 0


#: The scratch of :func:`tree_rk4_step`: the stages' rates ``kq``, ``kv`` (4, n) and the
#: stage state ``qs``, ``vs`` (n each), and the accelerations ``acc`` (n).
StepScratch = namedtuple("StepScratch", ["kq", "kv", "qs", "vs", "acc", "H"])


def step_scratch(n: int) -> StepScratch:
    """Scratch of :func:`tree_rk4_step` for n bodies."""
    return StepScratch(np.zeros((4, n)), np.zeros((4, n)), np.zeros(n), np.zeros(n),
                       np.zeros(n), np.zeros((n, n)))


@kernel
def tree_rk4_step(p, q, qd, tau, dt, K, S):
    """One classical RK4 step of dt [s] of the chain, in place on (q, qd), the joint torques
    ``tau`` held over it (as MuJoCo's RK4 holds ``qfrc_applied``)."""
    n = int(p[0])
    for i in range(n):
        S.qs[i] = q[i]
        S.vs[i] = qd[i]
    for stage in range(4):
        tree_forward(p, S.qs, S.vs, tau, K, S.H, S.acc)
        for i in range(n):
            S.kq[stage, i] = S.vs[i]
            S.kv[stage, i] = S.acc[i]
        if stage < 3:
            h = 0.5 * dt if stage < 2 else dt
            for i in range(n):
                S.qs[i] = q[i] + h * S.kq[stage, i]
                S.vs[i] = qd[i] + h * S.kv[stage, i]
    h6 = dt / 6.0
    for i in range(n):
        q[i] += h6 * (S.kq[0, i] + 2.0 * S.kq[1, i] + 2.0 * S.kq[2, i] + S.kq[3, i])
        qd[i] += h6 * (S.kv[0, i] + 2.0 * S.kv[1, i] + 2.0 * S.kv[2, i] + S.kv[3, i])
    return 0


@kernel
def tree_rk4_steps(p, q, qd, tau, dt, K, S, steps):
    """``steps`` steps of :func:`tree_rk4_step` (the twin's mechanics alone, for the
    benchmark against MuJoCo's own C loop)."""
    for _ in range(steps):
        tree_rk4_step(p, q, qd, tau, dt, K, S)
    return 0
