# Copyright 2026 flapper_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Compiled kernels of the N-link flapper: link forces, the chain's balance, one Radau step.

Dimensionless as the one-link core: length ``L``, time ``1/omega``; forces per ``C_par L``
(granular) or ``xi_perp L^2 omega`` (viscous).  Link ``i`` (length ``l = 1/N``) has angle
``theta_i`` from ``e_x``, tangent ``t_i`` and normal ``n_i = e_z x t_i``; its joint, where
spring ``i`` (stiffness ``K_i``) joins it to link ``i - 1`` (link ``-1`` being the driven
end's fixed direction ``e_x``), is at ``X_i`` and moves with ``U_i``:

    X_{i+1} = X_i + l t_i,    U_0 = v0 e_y,    U_{i+1} = U_i + l w_i n_i.

``w`` is the rate variable of the one-link core: ``dtheta/dt`` in a viscous fluid (``v0 = b
cos t``); in a granular medium ``dtheta/dy``, per unit travel ``y`` of the driven end, with
``v0 = sigma``, the sign of the stroke -- the granular force depends on the direction of
motion only, so the balance has neither ``t`` nor ``b`` in it and a stroke is autonomous in
``y``.  The balance of torque on the sub-chain ``i >= j`` about joint ``j`` (the reaction at
the joint has no moment there) gives N equations for the N rates:

    R_j = sum_{i >= j} [(X_i - X_j) x F_i + tau_i] - K_j (theta_j - theta_{j-1}) = 0,

with ``F_i`` the medium's force on link ``i`` and ``tau_i`` its torque about ``X_i``.  The
force on a link follows from its joint velocity in its own frame, ``(a, d) = (U.t, U.n)``,
and its rate: the point ``s' in [0, l]`` moves with ``(a, d + s' w)``.  In granular media that
is the one-link core's ``beta (sin phi, cos phi + s w~)`` with ``phi = atan2(a, d)``,
``beta = |U|``, ``s = s'/l`` and ``w~ = l w / |U|``, so the closed forms of
:mod:`flapper_ros.core.granular` give the link's force and torque; their derivatives are
below in closed form too, so that Newton's method has the exact Jacobian.  For N = 1,
``R_0 = -(J + K phi)``: the one-link core's torque balance.
"""

from __future__ import annotations

import math

from flapper_ros.core.granular import forces_kernel, torque_kernel
from flapper_ros.core.jit import kernel
from flapper_ros.core.quadrature import gauss_legendre
from flapper_ros.core.rod_kernels import A11, A12, A21, A22, C1
import numpy as np

GRANULAR, VISCOUS = 0, 1
NEWTON_MAX = 40
# Trial lengths of chain_radau's line search, halved from the Newton step: 1 to 2^-14.  A step
# with no balance (a chain past its fold) descends on |R| to a minimum above 0 with ever
# shorter steps, and with 40 trials its last iterations cost 20-40 residuals each: 90 % of the
# links figure's CPU time.  Of the 12 337 steps of its granular 5- and 20-link curves that
# converge, 5 ever took a step below 2^-14 (2^-10: 32 of them, and an N = 2 point then
# crawled through its stroke); at 15 trials the curves take half the time, and 6 of the
# figure's 508 points moved, by at most 1.5e-8 relative.
LINE_SEARCH_TRIALS = 15
# 5-point Gauss-Legendre rule on [0, 1], for the moments at small |w| (see _link_moments).
_GAUSS = gauss_legendre(5)
# Below |w| < 0.02 sqrt(p^2 + m^2) the closed forms cancel; the integrands' poles are then
# 50 link lengths away and 5 Gauss points are exact to rounding (as in granular.py).
_SMALL_W2 = 0.02 ** 2
_TINY_M2 = 1e-300
_TINY_V2 = 1e-300


@kernel
def _link_moments(p: float, m2: float, w: float) -> tuple[float, float, float, float, float]:
    """
    Return five s-integrals over [0, 1] with ``c = p + s w``, ``R = sqrt(c^2 + m^2)``.

    ``(int 1/R, int m^2/R^3, int c/R^3, int s m^2/R^3, int s c/R^3)``: what the
    derivatives of the link's force factors need.
    """
    if w * w < _SMALL_W2 * (p * p + m2):
        i0 = k0 = k1 = a2 = a3 = 0.0
        for s, weight in _GAUSS:
            c = p + s * w
            r2 = c * c + m2
            r = math.sqrt(r2)
            r3 = weight / (r2 * r)
            i0 += weight / r
            k0 += m2 * r3
            k1 += c * r3
            a2 += s * m2 * r3
            a3 += s * c * r3
        return i0, k0, k1, a2, a3
    c0, c1 = p, p + w
    r0, r1 = math.sqrt(c0 * c0 + m2), math.sqrt(c1 * c1 + m2)
    if c0 * c1 > 0.0:  # differences rewritten without cancellation when c0, c1 agree in sign
        den = c1 * r0 + c0 * r1
        das = math.asinh(w * (c0 + c1) / den)
        k0 = m2 * (c0 + c1) / (den * r0 * r1)
    else:
        m = math.sqrt(m2)
        das = math.asinh(c1 / m) - math.asinh(c0 / m)
        k0 = (c1 / r1 - c0 / r0) / w
    w2 = w * w
    i0 = das / w
    k1 = (c0 + c1) / ((r0 + r1) * r0 * r1)  # (1/R0 - 1/R1) / w
    a2 = -((m2 + p * c1) / r1 - (m2 + p * c0) / r0) / w2
    a3 = (das - w / r1) / w2
    return i0, k0, k1, a2, a3


@kernel
def force_derivatives(phi: float, w: float, mu2: float, weight: float
                      ) -> tuple[float, float, float, float]:
    """
    Partial derivatives of the one-link force factors of :func:`forces_kernel`.

    With ``T = sin phi int 1/R_q`` and ``G = int c/R_q + weight int c/R_m`` (``q = |sin phi|``,
    ``m = mu q``): ``(dT/dphi, dT/dw, dG/dphi, dG/dw)``, from ``d(c/R)/dc = m^2/R^3`` and
    ``d(c/R)/dphi = -sin phi (m^2 + mu^2 p c)/R^3`` at fixed ``w``.
    """
    p, sin_phi = math.cos(phi), math.sin(phi)
    q2 = max(sin_phi * sin_phi, _TINY_M2)
    m2 = max(mu2 * q2, _TINY_M2)
    i0q, k0q, k1q, a2q, a3q = _link_moments(p, q2, w)
    _, k0m, k1m, a2m, _ = _link_moments(p, m2, w)
    # d/dphi of sin(phi) int 1/R: cos phi int 1/R + sin^2 phi int (c - p)/R^3, and
    # sin^2 phi int (c - p)/R^3 = w int s q^2/R^3.
    dt_dphi = p * i0q + w * a2q
    dt_dw = -sin_phi * a3q
    dg_dphi = -sin_phi * (k0q + p * k1q + weight * (k0m + mu2 * p * k1m))
    dg_dw = a2q + weight * a2m
    return dt_dphi, dt_dw, dg_dphi, dg_dw


@kernel
def link_local(kind: int, mu2: float, weight: float, inv_gamma: float, ell: float,
               a: float, d: float, w: float, derivatives: bool
               ) -> tuple[float, float, float, float, float, float, float, float, float,
                          float, float, float]:
    """
    Return one link's force in its own frame, its torque about its joint, and derivatives.

    ``(F_t, F_n, tau, F_t_a, F_t_d, F_t_w, F_n_a, F_n_d, F_n_w, tau_a, tau_d, tau_w)`` for joint
    velocity ``(a, d)`` in the link's (tangent, normal) frame and rate ``w``; derivatives are
    zeros without ``derivatives``.
    """
    if kind == VISCOUS:
        # f = -(xi_par t t + xi_perp n n).u, xi_perp = 1, integrated over s' in [0, l].
        ft = -ell * inv_gamma * a
        fn = -ell * (d + 0.5 * ell * w)
        tau = -(0.5 * ell * ell * d + ell ** 3 * w / 3.0)
        return (ft, fn, tau, -ell * inv_gamma, 0.0, 0.0, 0.0, -ell, -0.5 * ell * ell,
                0.0, -0.5 * ell * ell, -ell ** 3 / 3.0)
    v2 = max(a * a + d * d, _TINY_V2)
    v = math.sqrt(v2)
    phi = math.atan2(a, d)
    wt = ell * w / v
    j, j_phi, j_w = torque_kernel(phi, wt, mu2, weight, derivatives)
    tg, ng = forces_kernel(phi, wt, mu2, weight)
    ft, fn, tau = -ell * tg, -ell * ng, -ell * ell * j
    if not derivatives:
        return ft, fn, tau, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    t_phi, t_w, g_phi, g_w = force_derivatives(phi, wt, mu2, weight)
    # Chain rule through phi = atan2(a, d) and w~ = l w / |U|.
    phi_a, phi_d = d / v2, -a / v2
    wt_a, wt_d, wt_w = -wt * a / v2, -wt * d / v2, ell / v
    return (ft, fn, tau,
            -ell * (t_phi * phi_a + t_w * wt_a), -ell * (t_phi * phi_d + t_w * wt_d),
            -ell * t_w * wt_w,
            -ell * (g_phi * phi_a + g_w * wt_a), -ell * (g_phi * phi_d + g_w * wt_d),
            -ell * g_w * wt_w,
            -ell * ell * (j_phi * phi_a + j_w * wt_a), -ell * ell * (j_phi * phi_d + j_w * wt_d),
            -ell * ell * j_w * wt_w)


@kernel
def chain_balance(kind: int, mu2: float, weight: float, inv_gamma: float, springs: np.ndarray,
                  v0: float, theta: np.ndarray, w: np.ndarray, jacobian: bool
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the balance residuals ``R``, ``dR/dtheta``, ``dR/dw`` and the links' wrenches.

    The last is ``(N, 5)``: per link the lab-frame force ``(F_x, F_y)``, its torque about its
    own joint, and the joint's position ``X_i``.  The Jacobians are zeros without
    ``jacobian``.  Suffix sums over the links make both O(N^2).
    """
    n = theta.size
    ell = 1.0 / n
    pos = np.zeros((n, 2))
    tan = np.zeros((n, 2))
    nor = np.zeros((n, 2))
    vel = np.zeros((n, 2))
    x = y = ux = 0.0
    uy = v0
    for i in range(n):
        c, s = math.cos(theta[i]), math.sin(theta[i])
        pos[i, 0], pos[i, 1] = x, y
        vel[i, 0], vel[i, 1] = ux, uy
        tan[i, 0], tan[i, 1] = c, s
        nor[i, 0], nor[i, 1] = -s, c
        x += ell * c
        y += ell * s
        ux -= ell * w[i] * s
        uy += ell * w[i] * c
    loc = np.zeros((n, 12))
    links = np.zeros((n, 5))
    for i in range(n):
        a = vel[i, 0] * tan[i, 0] + vel[i, 1] * tan[i, 1]
        d = vel[i, 0] * nor[i, 0] + vel[i, 1] * nor[i, 1]
        local = link_local(kind, mu2, weight, inv_gamma, ell, a, d, w[i], jacobian)
        for k in range(12):
            loc[i, k] = local[k]
        links[i, 0] = loc[i, 0] * tan[i, 0] + loc[i, 1] * nor[i, 0]
        links[i, 1] = loc[i, 0] * tan[i, 1] + loc[i, 1] * nor[i, 1]
        links[i, 2] = loc[i, 2]
        links[i, 3], links[i, 4] = pos[i, 0], pos[i, 1]
    # Suffix sums: force on links >= j, and their moment about the origin.
    ftot = np.zeros((n + 1, 2))
    mtot = np.zeros(n + 1)
    for i in range(n - 1, -1, -1):
        ftot[i, 0] = ftot[i + 1, 0] + links[i, 0]
        ftot[i, 1] = ftot[i + 1, 1] + links[i, 1]
        mtot[i] = mtot[i + 1] + pos[i, 0] * links[i, 1] - pos[i, 1] * links[i, 0] + links[i, 2]
    residual = np.zeros(n)
    for j in range(n):
        previous = theta[j - 1] if j > 0 else 0.0
        residual[j] = (mtot[j] - (pos[j, 0] * ftot[j, 1] - pos[j, 1] * ftot[j, 0])
                       - springs[j] * (theta[j] - previous))
    rx = np.zeros((n, n))
    rw = np.zeros((n, n))
    if not jacobian:
        return residual, rx, rw, links
    # Per link: dF/dU (2x2), dtau/dU, dF/dw, dtau/dw, dF/dtheta, dtau/dtheta (U held fixed).
    g = np.zeros((n, 2, 2))
    gt = np.zeros((n, 2))
    fw = np.zeros((n, 2))
    tw = np.zeros(n)
    fth = np.zeros((n, 2))
    tth = np.zeros(n)
    for i in range(n):
        t0, t1, n0, n1 = tan[i, 0], tan[i, 1], nor[i, 0], nor[i, 1]
        ft, fn, fta, ftd, ftw = loc[i, 0], loc[i, 1], loc[i, 3], loc[i, 4], loc[i, 5]
        fna, fnd, fnw = loc[i, 6], loc[i, 7], loc[i, 8]
        ta, td, tww = loc[i, 9], loc[i, 10], loc[i, 11]
        a = vel[i, 0] * t0 + vel[i, 1] * t1
        d = vel[i, 0] * n0 + vel[i, 1] * n1
        for r in range(2):
            for col in range(2):
                g[i, r, col] = (tan[i, r] * (fta * tan[i, col] + ftd * nor[i, col])
                                + nor[i, r] * (fna * tan[i, col] + fnd * nor[i, col]))
        gt[i, 0], gt[i, 1] = ta * t0 + td * n0, ta * t1 + td * n1
        fw[i, 0], fw[i, 1] = ftw * t0 + fnw * n0, ftw * t1 + fnw * n1
        tw[i] = tww
        # d(a, d)/dtheta = (d, -a); dt/dtheta = n, dn/dtheta = -t.
        dft, dfn = fta * d - ftd * a, fna * d - fnd * a
        fth[i, 0] = dft * t0 + ft * n0 + dfn * n0 - fn * t0
        fth[i, 1] = dft * t1 + ft * n1 + dfn * n1 - fn * t1
        tth[i] = ta * d - td * a
    # Suffix sums of X_i x (G_i v) + g_i . v as a row vector in v, and of G_i.
    sp = np.zeros((n + 1, 2))
    sg = np.zeros((n + 1, 2, 2))
    for i in range(n - 1, -1, -1):
        for col in range(2):
            sp[i, col] = (sp[i + 1, col] + pos[i, 0] * g[i, 1, col] - pos[i, 1] * g[i, 0, col]
                          + gt[i, col])
            sg[i, 0, col] = sg[i + 1, 0, col] + g[i, 0, col]
            sg[i, 1, col] = sg[i + 1, 1, col] + g[i, 1, col]
    for j in range(n):
        xj, yj = pos[j, 0], pos[j, 1]
        for k in range(n):
            m = max(j, k + 1)
            if m < n:
                # U_i, i > k, moves with l n_k per unit w_k and -l w_k t_k per unit theta_k.
                vx, vy = ell * nor[k, 0], ell * nor[k, 1]
                gx = sg[m, 0, 0] * vx + sg[m, 0, 1] * vy
                gy = sg[m, 1, 0] * vx + sg[m, 1, 1] * vy
                rw[j, k] += sp[m, 0] * vx + sp[m, 1] * vy - (xj * gy - yj * gx)
                vx, vy = -ell * w[k] * tan[k, 0], -ell * w[k] * tan[k, 1]
                gx = sg[m, 0, 0] * vx + sg[m, 0, 1] * vy
                gy = sg[m, 1, 0] * vx + sg[m, 1, 1] * vy
                rx[j, k] += sp[m, 0] * vx + sp[m, 1] * vy - (xj * gy - yj * gx)
            if k >= j:
                dx, dy = pos[k, 0] - xj, pos[k, 1] - yj
                rw[j, k] += dx * fw[k, 1] - dy * fw[k, 0] + tw[k]
                rx[j, k] += dx * fth[k, 1] - dy * fth[k, 0] + tth[k]
                # The joints beyond k swing about X_k: d(X_i - X_j)/dtheta_k = l n_k, i > k.
                rx[j, k] += ell * (nor[k, 0] * ftot[k + 1, 1] - nor[k, 1] * ftot[k + 1, 0])
        rx[j, j] -= springs[j]
        if j > 0:
            rx[j, j - 1] += springs[j]
    return residual, rx, rw, links


@kernel
def totals(links: np.ndarray) -> np.ndarray:
    """Total force ``(F_x, F_y)`` on the chain and its torque about the driven end."""
    out = np.zeros(3)
    for i in range(links.shape[0]):
        out[0] += links[i, 0]
        out[1] += links[i, 1]
        out[2] += links[i, 3] * links[i, 1] - links[i, 4] * links[i, 0] + links[i, 2]
    return out


@kernel
def _rate(kind: int, b: float, t: float) -> float:
    return abs(b * math.cos(t)) if kind == GRANULAR else 1.0


@kernel
def _drive(kind: int, b: float, sigma: float, t: float) -> float:
    return sigma if kind == GRANULAR else b * math.cos(t)


@kernel
def lu_factor(a: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """
    LU factorisation with partial pivoting, in plain loops: ``(ok, lu, pivots)``.

    Written out rather than numpy's LAPACK: for these small matrices (2N <= a few hundred)
    one thread is fastest, and a multithreaded BLAS on a busy machine was measured 100x
    slower than this (N = 50: 68 ms against 0.7 ms per step).
    """
    n = a.shape[0]
    lu = a.copy()
    pivots = np.arange(n)
    for k in range(n):
        p = k
        big = abs(lu[k, k])
        for i in range(k + 1, n):
            if abs(lu[i, k]) > big:
                big, p = abs(lu[i, k]), i
        if not (big > 0.0 and math.isfinite(big)):
            return False, lu, pivots
        if p != k:
            for j in range(n):
                lu[k, j], lu[p, j] = lu[p, j], lu[k, j]
            pivots[k], pivots[p] = pivots[p], pivots[k]
        inv = 1.0 / lu[k, k]
        for i in range(k + 1, n):
            f = lu[i, k] * inv
            lu[i, k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    lu[i, j] -= f * lu[k, j]
    return True, lu, pivots


@kernel
def lu_solve(lu: np.ndarray, pivots: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` from :func:`lu_factor`."""
    n = lu.shape[0]
    x = np.empty(n)
    for i in range(n):
        x[i] = b[pivots[i]]
    for i in range(n):
        acc = x[i]
        for k in range(i):
            acc -= lu[i, k] * x[k]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= lu[i, k] * x[k]
        x[i] = acc / lu[i, i]
    return x


@kernel
def lu_solve_columns(lu: np.ndarray, pivots: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A X = B`` column by column from :func:`lu_factor`."""
    x = np.empty_like(b)
    for j in range(b.shape[1]):
        x[:, j] = lu_solve(lu, pivots, np.ascontiguousarray(b[:, j]))
    return x


@kernel
def chain_solve(kind: int, mu2: float, weight: float, inv_gamma: float, springs: np.ndarray,
                v0: float, theta: np.ndarray, w: np.ndarray) -> tuple[bool, np.ndarray, int]:
    """
    Solve ``R(theta, w) = 0`` for the rates; ``(converged, w, iterations)``.

    Newton's method with backtracking on ``|R|``: where the granular torque is flat in ``w``
    (a link turning about a point near its end) a full step can be astronomically long.
    """
    w = w.copy()
    r, _, rw, _ = chain_balance(kind, mu2, weight, inv_gamma, springs, v0, theta, w, True)
    norm = np.sqrt(np.sum(r * r))
    for iteration in range(1, 40):
        ok, lu, pivots = lu_factor(rw)
        if not ok:
            break
        delta = lu_solve(lu, pivots, r)
        size = np.max(np.abs(delta))
        if not math.isfinite(size):
            break
        if size <= 1e-13 * (1.0 + np.max(np.abs(w))):
            return True, w - delta, iteration
        scale = 1.0
        # A backtracking line search as chain_radau's, not shared with it: the residual
        # differs (one balance here, the two stages' there; a kernel taking the residual as
        # an argument compiles once per function and is not inlined), and so does the test
        # (plain decrease here, Armijo's there): one test for both would change which
        # iterates they accept, and so the numbers test_reference_sequences.py holds.
        for _ in range(20):
            trial = w - scale * delta
            r_new, _, rw_new, _ = chain_balance(kind, mu2, weight, inv_gamma, springs, v0,
                                                theta, trial, True)
            norm_new = np.sqrt(np.sum(r_new * r_new))
            if norm_new < norm or norm_new == 0.0:
                break
            scale *= 0.5
        else:
            break
        w, r, rw, norm = trial, r_new, rw_new, norm_new
        if norm == 0.0:
            return True, w, iteration
    return False, w, 40


@kernel
def _stage_jacobian(rx1: np.ndarray, rw1: np.ndarray, rx2: np.ndarray, rw2: np.ndarray,
                    b1: float, b2: float) -> np.ndarray:
    """
    Return the Jacobian of the two Radau IIA stage residuals in the stage rates (2N x 2N).

    ``rx``, ``rw``: each stage's residual derivatives in the angles and the rates (N x N);
    ``b1``, ``b2``: the steps in drive phase to each stage, ``h rate(t)``.
    """
    n = rx1.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = rx1 * (A11 * b1) + rw1
    m[:n, n:] = rx1 * (A12 * b2)
    m[n:, :n] = rx2 * (A21 * b1)
    m[n:, n:] = rx2 * (A22 * b2) + rw2
    return m


@kernel
def _stage_residual(kind: int, mu2: float, weight: float, inv_gamma: float,
                    springs: np.ndarray, v1: float, v2: float, x0: np.ndarray, b1: float,
                    b2: float, w1: np.ndarray, w2: np.ndarray, jacobian: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the stage angles, both stages' residuals (stacked), Jacobians and wrenches."""
    n = x0.size
    x1 = x0 + A11 * b1 * w1 + A12 * b2 * w2
    x2 = x0 + A21 * b1 * w1 + A22 * b2 * w2
    r1, rx1, rw1, links1 = chain_balance(kind, mu2, weight, inv_gamma, springs, v1, x1, w1,
                                         jacobian)
    r2, rx2, rw2, links2 = chain_balance(kind, mu2, weight, inv_gamma, springs, v2, x2, w2,
                                         jacobian)
    r = np.empty(2 * n)
    r[:n] = r1
    r[n:] = r2
    return x1, x2, r, rx1, rw1, rx2, rw2, links1, links2


@kernel
def chain_radau(kind: int, mu2: float, weight: float, inv_gamma: float, springs: np.ndarray,
                b: float, sigma: float, t0: float, h: float, x0: np.ndarray, w1: np.ndarray,
                w2: np.ndarray, sensitivity: bool, newton_max: int = NEWTON_MAX
                ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int,
                           np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    One 2-stage Radau IIA step of the chain's DAE ``theta' = rate(t) w``, ``R = 0``.

    At most ``newton_max`` Newton iterations (a caller that takes no step of more can say
    so: a step that finds no balance costs all of them).

    Newton's method on the 2N stage rates.  First simplified: the exact Jacobian of the
    first iterate, refreshed from the third iteration on, as the one-link core.  Where that
    does not contract (the granular torque saturates in ``w``: far from the solution a full
    step can be astronomically long), Newton's method with the exact Jacobian at every
    iterate and a backtracking line search on ``|R|``, which finds the step's solution from
    any start that is not at a stationary point of ``|R|`` (e.g. a chain whose base spring
    holds nearly all the medium can give, at a stroke's start), and gives up where the
    descent needs steps below ``2^-14`` of Newton's (:data:`LINE_SEARCH_TRIALS`).

    :return: ``(converged, w1, w2, x1, x2, iterations, links1, links2, dx2/dx0, r2)``: stage
        rates and angles (the second stage is the step's end), the links' wrenches at both
        stages (see :func:`chain_balance`), the step's sensitivity matrix (identity without
        ``sensitivity``) and the final residual at the end.
    """
    n = x0.size
    t1, t2 = t0 + C1 * h, t0 + h
    b1, b2 = h * _rate(kind, b, t1), h * _rate(kind, b, t2)
    v1, v2 = _drive(kind, b, sigma, t1), _drive(kind, b, sigma, t2)
    w1, w2 = w1.copy(), w2.copy()
    tol = 1e-10 * (1.0 + np.max(np.abs(x0)))
    lu = np.zeros((2 * n, 2 * n))
    pivots = np.arange(2 * n)
    fresh = True
    chord = True
    last = math.inf
    identity = np.eye(n)
    x1, x2, r, rx1, rw1, rx2, rw2, links1, links2 = _stage_residual(
        kind, mu2, weight, inv_gamma, springs, v1, v2, x0, b1, b2, w1, w2, True)
    for iteration in range(1, newton_max + 1):
        if fresh:
            m = _stage_jacobian(rx1, rw1, rx2, rw2, b1, b2)
            if not np.all(np.isfinite(m)):
                break
            ok, lu, pivots = lu_factor(m)
            if not ok:
                break
        delta = lu_solve(lu, pivots, r)
        size = np.max(np.abs(delta))
        if not math.isfinite(size):
            break
        scale = 1.0
        if chord and (size > 0.5 * last or size > 4.0 * (
                1.0 + np.max(np.abs(w1)) + np.max(np.abs(w2)))):
            # The chord iteration diverges or overshoots: from here on, Newton's method with
            # a line search (from the current iterate, whose Jacobian this needs first).
            chord = False
            if not fresh:
                x1, x2, r, rx1, rw1, rx2, rw2, links1, links2 = _stage_residual(
                    kind, mu2, weight, inv_gamma, springs, v1, v2, x0, b1, b2, w1, w2, True)
                fresh = True
                continue
        if not chord:
            # The line search of chain_solve, on the stages' residual (see there why twice),
            # of LINE_SEARCH_TRIALS trials.
            norm = np.sqrt(np.sum(r * r))
            for _ in range(LINE_SEARCH_TRIALS):
                t1w, t2w = w1 - scale * delta[:n], w2 - scale * delta[n:]
                trial = _stage_residual(kind, mu2, weight, inv_gamma, springs, v1, v2, x0, b1,
                                        b2, t1w, t2w, False)[2]
                if np.sqrt(np.sum(trial * trial)) <= (1.0 - 1e-4 * scale) * norm:
                    break
                scale *= 0.5
            else:
                break
        w1 -= scale * delta[:n]
        w2 -= scale * delta[n:]
        dx = max(abs(b1) * np.max(np.abs(delta[:n])), abs(b2) * np.max(np.abs(delta[n:])))
        done = (scale == 1.0 and dx <= tol
                and size <= 1e-7 * (1.0 + np.max(np.abs(w1)) + np.max(np.abs(w2))))
        fresh = not chord or iteration >= 3
        last = size
        x1, x2, r, rx1, rw1, rx2, rw2, links1, links2 = _stage_residual(
            kind, mu2, weight, inv_gamma, springs, v1, v2, x0, b1, b2, w1, w2,
            fresh or sensitivity)
        # Or balanced to rounding: where the chain has relaxed (w ~ 0, late in a stroke)
        # dR/dw is nearly singular, and a rate that no angle depends on (b2 = 0 at a
        # turning point) is known to 1e-6 only.
        done = done or (scale == 1.0 and dx <= tol and np.max(np.abs(r)) <= 1e-13 * (
            1.0 + np.max(np.abs(springs)) * np.max(np.abs(x2))))
        if done:
            sens = identity
            if sensitivity:
                # d/dx0 of the converged stage equations: M dW/dx0 = -[Rx1; Rx2].
                m = _stage_jacobian(rx1, rw1, rx2, rw2, b1, b2)
                right = np.zeros((2 * n, n))
                right[:n, :] = -rx1
                right[n:, :] = -rx2
                ok, lu, pivots = lu_factor(m)
                dw = lu_solve_columns(lu, pivots, right) if ok else np.zeros((2 * n, n))
                sens = identity + A21 * b1 * dw[:n, :] + A22 * b2 * dw[n:, :]
            return True, w1, w2, x1, x2, iteration, links1, links2, sens, r[n:]
    empty = np.zeros((n, 5))
    return False, w1, w2, x0, x0, newton_max, empty, empty, identity, np.zeros(n)
