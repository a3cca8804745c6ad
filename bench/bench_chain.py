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
Speed of the N-link mean thrust against a naive RK4 + root-finding baseline (issue 14).

Run ``python bench/bench_chain.py`` (a few minutes on a loaded machine).  For each case
(medium, N) it prints the core's :func:`flapper_ros.core.chain.chain_mean_thrust` time at ``rtol =
1e-4`` (issue 14's targets: N = 10 under 0.2 s, N = 50 under 5 s), and the baseline's time,
measured per RK4 step and multiplied by the steps it needs, a lower bound:

- steps per period: RK4's real-axis stability limit ``h |lambda| <= 2.785`` for the
  stiffest rate ``lambda`` of the linearised chain met on the periodic orbit (from the
  core's exact Jacobians; granular: mid-stroke, ``|cos t| >= 1/2``), and at least 256;
- periods: from rest until the transient has decayed to ``1e-4``, from the spectral radius
  of the orbit's period map (the core's sensitivities).

The baseline is written from the paper alone: classical RK4 in time, the joint rates at
every stage by ``scipy.optimize.root`` (hybrid method, finite-difference Jacobian) on the
sub-chains' torque balances, each link's force integrated by 16-point Gauss-Legendre
quadrature.  Timings are wall-clock and noisy on a shared machine; the ratio is what counts.
"""

from __future__ import annotations

import argparse
import math
import time

from flapper_ros.core import chain
import numpy as np
from scipy.optimize import root

RTOL = 1e-4
RATIO, TAN2 = 1.82, math.tan(math.radians(13.8)) ** 2
GAUSS_X, GAUSS_W = np.polynomial.legendre.leggauss(16)


class NaiveChain:
    """RK4 + root finding on the N-link flapper, from the paper's force densities."""

    def __init__(self, medium: str, b: float, K: float, links: int) -> None:  # noqa: N803
        self.medium, self.b, self.links = medium, b, links
        self.springs = np.full(links, links * K)
        self.ell = 1.0 / links
        self.s = (GAUSS_X + 1.0) / 2.0 * self.ell
        self.weights = GAUSS_W / 2.0 * self.ell

    def _forces(self, t: float, theta: np.ndarray, rate: np.ndarray) -> tuple:
        vel = np.array([0.0, self.b * math.cos(t)])
        pos = np.zeros(2)
        out = []
        for i in range(self.links):
            tt = np.array([math.cos(theta[i]), math.sin(theta[i])])
            nn = np.array([-tt[1], tt[0]])
            u = vel[None, :] + self.s[:, None] * rate[i] * nn[None, :]
            if self.medium == 'viscous':
                f = -(0.5 * (u @ tt)[:, None] * tt + (u @ nn)[:, None] * nn)
            else:
                speed = np.maximum(np.linalg.norm(u, axis=1), 1e-300)
                uh = u / speed[:, None]
                un = uh @ nn
                f = -((uh @ tt)[:, None] * tt
                      + ((1.0 + RATIO / np.sqrt(TAN2 + un * un)) * un)[:, None] * nn)
            force = self.weights @ f
            torque = self.weights @ (self.s * (f[:, 1] * tt[0] - f[:, 0] * tt[1]))
            out.append((pos.copy(), force, torque))
            pos = pos + self.ell * tt
            vel = vel + self.ell * rate[i] * nn
        return out

    def _balance(self, rate: np.ndarray, t: float, theta: np.ndarray) -> np.ndarray:
        links = self._forces(t, theta, rate)
        r = np.zeros(self.links)
        for j in range(self.links):
            xj = links[j][0]
            total = 0.0
            for x, f, tq in links[j:]:
                d = x - xj
                total += d[0] * f[1] - d[1] * f[0] + tq
            previous = theta[j - 1] if j else 0.0
            r[j] = total - self.springs[j] * (theta[j] - previous)
        return r

    def rates(self, t: float, theta: np.ndarray, guess: np.ndarray) -> np.ndarray:
        solution = root(self._balance, guess, args=(t, theta), method='hybr', tol=1e-12)
        return solution.x

    def rk4_step(self, t: float, theta: np.ndarray, h: float, guess: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        k1 = self.rates(t, theta, guess)
        k2 = self.rates(t + h / 2, theta + h / 2 * k1, k1)
        k3 = self.rates(t + h / 2, theta + h / 2 * k2, k2)
        k4 = self.rates(t + h, theta + h * k3, k3)
        return theta + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), k4


def baseline_cost(medium: str, b: float, K: float, links: int,  # noqa: N803
                  model: chain.ChainModel, state: chain.ChainSteadyState
                  ) -> tuple[float, int, int]:
    """Return the baseline's estimated time, its steps per period and its periods."""
    # The stiffest rate on the orbit, from the core's exact Jacobians: dw/dtheta = -Rw^-1 Rx.
    steps = chain.uniform_steps(32)
    trace: list = []
    warm: dict = {}
    _, _, monodromy = chain.half_period(model, state.orbit_start, steps, sensitivity=True,
                                        warm=warm, trace=trace)
    stiffest = 0.0
    for k, (t, x) in enumerate(trace[1:]):
        if k not in warm or (model.strokes and abs(math.cos(t)) < 0.5):
            # A halved step keeps no stage rates; near a granular turning point the relaxed
            # chain's dR/dw is nearly singular (rates the angles barely depend on), whose
            # spurious eigenvalues would make the bound astronomical: mid-stroke only.
            continue
        w = warm[k][1]
        _, rx, rw, _ = model.balance(t, x, w, jacobian=True)
        eig = np.linalg.eigvals(-np.linalg.solve(rw, rx)) * model.rate(t)
        stiffest = max(stiffest, float(np.max(np.abs(eig))))
    per_period = max(256, 4 * math.ceil(2.0 * math.pi * stiffest / 2.785 / 4.0))
    radius = float(np.max(np.abs(np.linalg.eigvals(monodromy @ monodromy))))
    periods = max(2, math.ceil(math.log(RTOL) / math.log(radius))) if radius < 1.0 else 1000
    naive = NaiveChain(medium, b, K, links)
    theta = np.array(state.orbit_start)
    guess = np.zeros(links)
    h = 2.0 * math.pi / per_period
    begin = time.perf_counter()
    count = 0
    while count < 8 or time.perf_counter() - begin < 1.0:
        theta, guess = naive.rk4_step(0.1 + count * h, theta, h, guess)
        count += 1
    per_step = (time.perf_counter() - begin) / count
    return per_step * per_period * periods, per_period, periods


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='N = 1 and 10 only')
    args = parser.parse_args()
    sizes = (1, 10) if args.quick else (1, 10, 20, 50)
    cases = [(medium, 1.0, K, links) for links in sizes
             for medium, K in (('viscous', 0.3), ('granular', 1.3))]  # noqa: N806
    if not args.quick:
        cases += [('viscous', 1.0, 0.01, 50), ('granular', 1.0, 10.0, 50)]
    chain.chain_mean_thrust(chain.chain_model('viscous', 1.0, 0.3, 2), rtol=RTOL)  # compile
    chain.chain_mean_thrust(chain.chain_model('granular', 1.0, 1.3, 2), rtol=RTOL)
    print(f'{"medium":9} {"b":>4} {"K":>5} {"N":>3} {"F":>10} {"core s":>8} '
          f'{"baseline s":>11} {"steps/T":>8} {"periods":>7} {"ratio":>8}')
    for medium, b, K, links in cases:  # noqa: N806
        model = chain.chain_model(medium, b, K, links)
        begin = time.perf_counter()
        try:
            state = chain.chain_mean_thrust(model, rtol=RTOL)
        except chain.SolverError as error:
            print(f'{medium:9} {b:4g} {K:5g} {links:3d}  core failed: {error}')
            continue
        core = time.perf_counter() - begin
        try:
            base, per_period, periods = baseline_cost(medium, b, K, links, model, state)
        except chain.SolverError as error:
            print(f'{medium:9} {b:4g} {K:5g} {links:3d} {state.mean_thrust:10.6f} {core:8.3f}'
                  f'  (baseline estimate failed: {error})')
            continue
        print(f'{medium:9} {b:4g} {K:5g} {links:3d} {state.mean_thrust:10.6f} {core:8.3f} '
              f'{base:11.1f} {per_period:8d} {periods:7d} {base / core:8.0f}', flush=True)


if __name__ == '__main__':
    main()
