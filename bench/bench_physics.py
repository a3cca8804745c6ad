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
Speed of the physics core against the baseline a scipy user would write (issue 2).

Run ``python bench/bench_physics.py`` (about 2 minutes; ``--quick`` for a shorter pass).  In
one run, on the same machine, it prints:

(a) one granular mean thrust ``F`` at ``b = 1``, ``K_g = 1.3`` to 1e-4 relative: the core's
    :func:`flapper_ros.core.thrust.mean_thrust` and the baseline below, their times, values and
    errors against a tight core reference (``rtol = 1e-9``), and the ratio of the times;
(b) a 200-point sweep ``K_g in geomspace(0.05, 20)`` at ``b = 1`` (``rtol = 1e-4``): the
    core's wall time, the baseline's time estimated from a few points, the ratio, and the
    core's largest error against tighter core runs on a few points;
(c) one ``Stepper.step(1e-3)`` call at the default configuration, against a bare Python call;
(d) start-up and sweeps, each a fresh process: ``flapper thrust`` for one point (the
    start-up), the 200-point ``flapper thrust`` of (b) and the same points by ``flapper
    sweep``, each beyond that start-up, and the 100 x 100 ``flapper sweep`` map; beside each,
    the same command of the baseline commit (``--baseline``) as a ratio;
(e) a 100 x 100 ``(b, K_g)`` map by :func:`flapper_ros.studies.sweep.sweep` on 2 processes,
    against the serial loop of ``mean_thrust`` over it, estimated from 200 of its points.

The baseline is written from the paper alone (eq. "governing", sec. II C): fixed-step
classical Runge-Kutta in time, ``theta_dot`` found at every stage by ``scipy.optimize.brentq``
on the torque balance with the s-integral by ``scipy.integrate.quad``, the thrust integrated
alongside, period after period from ``theta(0) = 0`` until the period mean settles.  Its step
count is chosen by refinement until it meets the accuracy asked of the core, so that the two
are compared at equal accuracy.  Timings are wall-clock and noisy on a shared machine.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import cProfile
import importlib.util
import math
import os
import pstats
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from flapper_ros.core.medium import GAMMA0, RATIO  # the medium of the baseline too
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.thrust import mean_thrust
from scipy.integrate import quad
from scipy.optimize import brentq

B = 1.0
K_SINGLE = 1.3
TARGET = 1e-4  # relative accuracy asked of F in (a) and (b)
TIGHT = 1e-9  # rtol of the core's reference runs
SWEEP = (0.05, 20.0, 200)
# main before wave 5 of issue 23: the baseline of (d).
BASELINE = 'bedb9da2c428df3c2da51c97d8f3cfffe6d5570c'
# Real-axis stability limit of classical RK4: |h lambda| <= 2.785.
RK4_STABILITY = 2.785


# =============================================================================================
# Baseline: what a careful scipy user writes from the paper
# =============================================================================================


class BaselineError(RuntimeError):
    """The baseline found no torque balance (its step left the admissible angles)."""


class BaselineTimeout(RuntimeError):
    """The baseline ran out of its wall-time allowance; it says how far it got."""

    def __init__(self, steps: int, periods: int, elapsed: float) -> None:
        super().__init__(f'stopped after {steps} steps ({periods} full periods)')
        self.steps, self.periods, self.elapsed = steps, periods, elapsed


class Baseline:
    """
    Fixed-step RK4 on the dimensionless granular flapper, ``brentq`` + ``quad`` per stage.

    The velocity of the point ``s`` is ``u = b cos(t) e_y + s theta_dot n``, with
    ``t = (cos th, sin th)`` and ``n = (-sin th, cos th)``.  ``theta_dot`` solves

        int_0^1 s (u_hat.n) (1 + (C_S/C_F) / sqrt(tan^2 g0 + (u_hat.n)^2)) ds + K theta = 0,

    and the thrust density is ``-int_0^1 f_x ds`` with
    ``f = -[(u_hat.t) t + (1 + (C_S/C_F) / sqrt(tan^2 g0 + (u_hat.n)^2)) (u_hat.n) n]``.
    At a turning point (``b cos t = 0``) the rod is at rest, ``theta_dot = 0``, and the force
    reverses: the turning points are put on the time grid (steps per period a multiple of
    4), and the force at a stage there is its limit from inside the step.
    """

    def __init__(self, b: float, K: float, ratio: float = RATIO,  # noqa: N803
                 gamma0: float = GAMMA0) -> None:
        self.b, self.K, self.ratio = b, K, ratio
        self.tan2 = math.tan(gamma0) ** 2
        self.quad_calls = 0

    def _quad(self, integrand, kink: float | None) -> float:
        # Where u . n = 0 on the rod (the point it turns about), u_hat changes fast: tell quad.
        self.quad_calls += 1
        points = (kink,) if kink is not None and 0.0 < kink < 1.0 else None
        return quad(integrand, 0.0, 1.0, points=points)[0]

    def torque_balance(self, theta_dot: float, beta: float, theta: float) -> float:
        """Left-hand side of the paper's eq. (governing); ``beta = b cos t``."""
        ut, un0 = beta * math.sin(theta), beta * math.cos(theta)
        ratio, tan2 = self.ratio, self.tan2

        def integrand(s: float) -> float:
            un = un0 + s * theta_dot
            speed = math.hypot(ut, un)
            if speed == 0.0:
                return 0.0
            n = un / speed
            return s * n * (1.0 + ratio / math.sqrt(tan2 + n * n))

        kink = -un0 / theta_dot if theta_dot != 0.0 else None
        return self._quad(integrand, kink) + self.K * theta

    def theta_dot(self, t: float, theta: float) -> float:
        """Solve the torque balance for ``theta_dot`` by Brent's method."""
        beta = self.b * math.cos(t)
        if beta == 0.0:
            return 0.0
        r0 = self.torque_balance(0.0, beta, theta)
        if r0 == 0.0:
            return 0.0
        # The left-hand side increases with theta_dot, whose scale is |beta|: step away from
        # 0 on the side of the root, by factors of 4, until the sign changes.
        near, far = 0.0, math.copysign(abs(beta), -r0)
        for _ in range(40):
            if (self.torque_balance(far, beta, theta) > 0.0) != (r0 > 0.0):
                break
            near, far = far, 4.0 * far
        else:
            raise BaselineError(f'no torque balance at t={t!r}, theta={theta!r}')
        return brentq(self.torque_balance, min(near, far), max(near, far),
                      args=(beta, theta), xtol=1e-12 * abs(beta), rtol=1e-12)

    def thrust_density(self, t: float, theta: float, theta_dot: float) -> float:
        """``-int_0^1 f_x ds``, the propulsive force at this instant."""
        beta = self.b * math.cos(t)
        c, s_ = math.cos(theta), math.sin(theta)
        ut, un0 = beta * s_, beta * c
        ratio, tan2 = self.ratio, self.tan2

        def integrand(s: float) -> float:
            un = un0 + s * theta_dot
            speed = math.hypot(ut, un)
            if speed == 0.0:
                return 0.0
            tt, n = ut / speed, un / speed
            return tt * c - (1.0 + ratio / math.sqrt(tan2 + n * n)) * n * s_

        kink = -un0 / theta_dot if theta_dot != 0.0 else None
        return self._quad(integrand, kink)

    def rhs(self, t: float, theta: float) -> tuple[float, float]:
        theta_dot = self.theta_dot(t, theta)
        return theta_dot, self.thrust_density(t, theta, theta_dot)

    def rk4_step(self, t: float, theta: float, h: float) -> tuple[float, float]:
        """Return ``theta`` at ``t + h`` and the thrust integrated over the step."""
        nudge = 1e-9 * h
        ta = t + nudge if abs(math.cos(t)) < 1e-9 else t
        tb = t + h - nudge if abs(math.cos(t + h)) < 1e-9 else t + h
        k1, f1 = self.rhs(ta, theta)
        k2, f2 = self.rhs(t + 0.5 * h, theta + 0.5 * h * k1)
        k3, f3 = self.rhs(t + 0.5 * h, theta + 0.5 * h * k2)
        k4, f4 = self.rhs(tb, theta + h * k3)
        return (theta + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4),
                h / 6.0 * (f1 + 2.0 * f2 + 2.0 * f3 + f4))

    def period(self, theta: float, n: int, deadline: float = math.inf,
               done: int = 0) -> tuple[float, float]:
        """RK4 over one period in ``n`` steps; return ``theta`` at its end and the mean F."""
        h = 2.0 * math.pi / n
        total = 0.0
        for k in range(n):
            if time.perf_counter() > deadline:
                raise BaselineTimeout(done + k, 0, 0.0)
            theta, thrust = self.rk4_step(k * h, theta, h)
            total += thrust
        return theta, total / (2.0 * math.pi)

    def mean_thrust(self, n: int, tol: float = TARGET, max_periods: int = 60,
                    budget: float = math.inf) -> tuple[float, int]:
        """
        Integrate period after period until the period mean changes by <= ``tol`` relative.

        :return: ``(F, periods)``.
        :raises BaselineTimeout: after ``budget`` seconds of wall time.
        """
        start = time.perf_counter()
        theta, previous = 0.0, None
        for periods in range(1, max_periods + 1):
            try:
                theta, thrust = self.period(theta, n, start + budget, (periods - 1) * n)
            except BaselineTimeout as stop:
                raise BaselineTimeout(stop.steps, periods - 1, time.perf_counter() - start)
            if previous is not None and abs(thrust - previous) <= tol * abs(thrust):
                return thrust, periods
            previous = thrust
        raise BaselineError(f'no periodic steady state within {max_periods} periods')


def step_ladder(first: int = 16, last: int = 1 << 17) -> list[int]:
    """Return the steps per period to try: multiples of 4 growing by about sqrt(2)."""
    ladder, n = [], float(first)
    while n <= last:
        ladder.append(4 * math.ceil(n / 4.0 - 1e-9))
        n *= math.sqrt(2.0)
    return ladder


def orbit_states(K: float, count: int = 64) -> list[tuple[float, float]]:  # noqa: N803
    """
    Return ``count`` states ``(t, theta)`` spread over one period near the periodic orbit.

    From the core's stepper after two periods of settling from ``theta = 0`` (at small
    ``K_g`` the orbit is approached slowly; the states only serve to bound the stiffness and
    to time steps).
    """
    config = FlapperConfig().with_dimensionless(B, K)
    stepper = Stepper(config)
    per_period = 4 * count
    dt = 1.0 / (config.frequency * per_period)
    for _ in range(2 * per_period):
        stepper.step(dt)
    states = []
    for _ in range(count):
        for _ in range(per_period // count):
            stepper.step(dt)
        states.append((stepper.phase, stepper.theta))
    return states


def stability_steps(K: float, states: list[tuple[float, float]]) -> int:  # noqa: N803
    """
    Return the fewest steps per period for which RK4 is stable on the orbit (a lower bound).

    ``lambda = d theta_dot / d theta`` of the baseline's own right-hand side, by central
    differences, at the given states; RK4 needs ``h max|lambda| <= 2.785``.
    """
    baseline, largest, eps = Baseline(B, K), 0.0, 1e-6
    for phase, theta in states:
        if abs(math.cos(phase)) < 1e-6:
            continue
        try:
            slope = (baseline.theta_dot(phase, theta + eps)
                     - baseline.theta_dot(phase, theta - eps)) / (2.0 * eps)
        except BaselineError:
            continue
        largest = max(largest, abs(slope))
    return math.ceil(2.0 * math.pi * largest / RK4_STABILITY)


def step_time(K: float, n: int, states: list[tuple[float, float]],  # noqa: N803
              runs: int = 16, length: int = 4) -> float:
    """Return the mean time of one baseline RK4 step (``n`` per period) along the orbit."""
    baseline, h = Baseline(B, K), 2.0 * math.pi / n
    steps, start = 0, time.perf_counter()
    for phase, theta in states[::max(1, len(states) // runs)]:
        t = round(phase / h) * h  # on the grid, which holds the turning points
        try:
            for _ in range(length):
                theta = baseline.rk4_step(t, theta, h)[0]
                t += h
                steps += 1
        except BaselineError:
            continue
    return (time.perf_counter() - start) / max(steps, 1)


# =============================================================================================
# Benchmark
# =============================================================================================


def core_point(K: float, rtol: float = TARGET) -> float:  # noqa: N803
    return mean_thrust('granular', B, K, rtol=rtol).mean_thrust


_REFERENCES: dict[float, float] = {}


def reference(K: float) -> float:  # noqa: N803
    """Return the core's F at ``rtol = TIGHT`` (with room for the steps that takes), cached."""
    if K not in _REFERENCES:
        _REFERENCES[K] = mean_thrust('granular', B, K, rtol=TIGHT, max_steps=1 << 18).mean_thrust
    return _REFERENCES[K]


def sweep_grid() -> list[float]:
    low, high, count = SWEEP
    return [low * (high / low) ** (i / (count - 1)) for i in range(count)]


def timed(function, repeat: int = 1):
    """Return ``(median seconds, last result)`` over ``repeat`` calls of ``function()``."""
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def goal(met: bool) -> str:
    return 'MET' if met else 'NOT MET'


def relative(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference)


def bench_single(quick: bool) -> dict:
    print(f'(a) one granular F at b = {B:g}, K_g = {K_SINGLE:g}, to {TARGET:g} relative')
    exact = reference(K_SINGLE)
    print(f'    reference: core mean_thrust(rtol={TIGHT:g}) F = {exact:.10f}')
    core_time, core_f = timed(lambda: core_point(K_SINGLE), 3 if quick else 7)
    core_error = relative(core_f, exact)
    # Refine the baseline's step count until it meets the target against the reference.
    search_start = time.perf_counter()
    tried = []
    for n in step_ladder():
        baseline = Baseline(B, K_SINGLE)
        start = time.perf_counter()
        try:
            value, periods = baseline.mean_thrust(n)
        except BaselineError as failure:
            tried.append(f'{n}: failed ({failure})')
            continue
        elapsed = time.perf_counter() - start
        error = relative(value, exact)
        tried.append(f'{n}: {error:.1e}')
        if error <= TARGET:
            break
    else:
        raise BaselineError('the baseline never met the target')
    search = time.perf_counter() - search_start
    steps = n * periods
    print(f'    baseline refinement, steps/period: error -> {"; ".join(tried)}')
    print(f'    core     : {core_time * 1e3:9.2f} ms (median of {3 if quick else 7})  '
          f'F = {core_f:.10f}  error {core_error:.2e}')
    print(f'    baseline : {elapsed * 1e3:9.2f} ms (the final run; search took {search:.1f} s)  '
          f'F = {value:.10f}  error {error:.2e}')
    print(f'               {n} steps/period x {periods} periods = {steps} RK4 steps, '
          f'{baseline.quad_calls} quad calls ({baseline.quad_calls / (4 * steps):.1f} per stage)')
    ratio = elapsed / core_time
    fair = core_error <= error
    print(f'    accuracy: core {"equal or better" if fair else "WORSE"} '
          f'({core_error:.1e} vs {error:.1e}; target {TARGET:g})')
    print(f'    ratio baseline/core: {ratio:.0f}x   goal >= 500x at equal or better accuracy: '
          f'{goal(ratio >= 500.0 and fair)}')
    return {'steps': n, 'periods': periods, 'step_time': elapsed / steps}


def sweep_core(ks: list[float], workers: int) -> list[float]:
    if workers == 1:
        return [core_point(k) for k in ks]
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(core_point, ks, chunksize=4))


def baseline_point(K: float, n_accurate: int, budget: float) -> dict:  # noqa: N803
    """
    Run the baseline at one sweep point, or start it and estimate its full time.

    Steps per period: the larger of what (a) needed for accuracy and the RK4 stability bound,
    up the ladder.  A run longer than ``budget`` stops and is extrapolated: the time of one
    step, measured on 64 steps along the orbit, x steps per period x periods, these at least
    2 (the fewest the convergence test allows) -- an extrapolated time is a lower bound.
    """
    states = orbit_states(K)
    bound = stability_steps(K, states)
    n = next(m for m in step_ladder() if m >= max(n_accurate, bound))
    sample = {'K': K, 'bound': bound, 'value': None}
    start = time.perf_counter()
    for _ in range(3):
        try:
            value, periods = Baseline(B, K).mean_thrust(n, budget=budget)
            return {**sample, 'n': n, 'time': time.perf_counter() - start, 'periods': periods,
                    'value': value}
        except BaselineTimeout as stop:
            periods = max(2, stop.periods + 1)
            per_step = step_time(K, n, states)
            return {**sample, 'n': n, 'time': per_step * n * periods, 'periods': periods,
                    'done': stop.steps, 'per_step': per_step}
        except BaselineError:
            # Unstable after all: the next rung, with what remains of the budget.
            budget = max(0.0, budget - (time.perf_counter() - start))
            n = next(m for m in step_ladder() if m > n)
    raise BaselineError(f'baseline unstable at K_g={K!r} up to {n} steps/period')


def interpolate_total(samples: list[dict], ks: list[float]) -> float:
    """Sum over ``ks`` of the sample times, interpolated linearly in (log K, log time)."""
    points = sorted((math.log(s['K']), math.log(s['time'])) for s in samples)
    total = 0.0
    for k in ks:
        x = math.log(k)
        j = 1  # the segment holding x; the end ones extend outwards
        while j < len(points) - 1 and x > points[j][0]:
            j += 1
        (x0, y0), (x1, y1) = points[j - 1], points[j]
        total += math.exp(y0 + (y1 - y0) * (x - x0) / (x1 - x0))
    return total


def bench_sweep(quick: bool, n_accurate: int) -> None:
    ks = sweep_grid()
    low, high, count = SWEEP
    print(f'(b) {count}-point sweep K_g in geomspace({low:g}, {high:g}) at b = {B:g}, '
          f'rtol {TARGET:g}')
    if importlib.util.find_spec('flapper_ros.studies.sweep') is not None:
        print('    (flapper_ros.studies.sweep exists; not used: timed here are mean_thrust in a '
              'loop and in a 2-process pool)')
    cpu = time.process_time()
    serial, values = timed(lambda: sweep_core(ks, 1))
    cpu = time.process_time() - cpu
    print(f'    core, loop of mean_thrust             : {serial:7.2f} s wall, {cpu:.2f} s CPU')
    pooled, _ = timed(lambda: sweep_core(ks, 2))
    print(f'    core, ProcessPoolExecutor(2) over K   : {pooled:7.2f} s (pool start included)')
    best = min(pooled, serial)
    print(f'    goal <= 0.3 s (in a started process): {goal(min(best, cpu) <= 0.3)} '
          f'({best:.2f} s wall, {cpu:.2f} s CPU)')
    picks = (0, 99, 199) if quick else (0, 25, 50, 75, 99, 125, 150, 175, 199)
    errors = [(relative(values[i], reference(ks[i])), ks[i]) for i in picks]
    worst = max(errors)
    within = sum(e <= TARGET for e, _ in errors)
    print(f'    core sweep max relative error vs rtol={TIGHT:g} at {len(picks)} points: '
          f'{worst[0]:.2e} (at K_g = {worst[1]:.3g}); {within} of {len(picks)} within '
          f'{TARGET:g}')
    print('      errors: ' + ', '.join(f'K_g={k:.3g}: {e:.1e}' for e, k in errors))
    # The baseline: a few points, run or started, then interpolated over the grid.
    budget = 3.0 if quick else 12.0
    indices = (0, 99, 199) if quick else (0, 50, 99, 150, 199)
    print(f'    baseline at {len(indices)} points (each run stops after {budget:g} s and is '
          f'extrapolated):')
    samples = []
    for i in indices:
        sample = baseline_point(ks[i], n_accurate, budget)
        samples.append(sample)
        if sample['value'] is not None:
            error = relative(sample['value'], reference(ks[i]))
            how = (f'ran {sample["time"]:.1f} s, {sample["periods"]} periods, '
                   f'error {error:.1e}'
                   + ('' if error <= TARGET else ' -- misses the target: a lower bound'))
        else:
            how = (f'stopped after {sample["done"]} steps; EXTRAPOLATED: '
                   f'{sample["per_step"] * 1e3:.1f} ms/step x {sample["n"]} x '
                   f'{sample["periods"]} periods >= {sample["time"]:.3g} s')
        print(f'      K_g = {ks[i]:7.3f}: {sample["n"]:6d} steps/period (RK4 stability '
              f'bound {sample["bound"]}); {how}')
    estimate = interpolate_total(samples, ks)
    print(f'    baseline sweep, estimated (log-log interpolation of those points over the '
          f'{count}): {estimate:.3g} s = {estimate / 3600:.2g} h')
    print(f'    ratio baseline/core: {estimate / best:.3g}x (against the core: {best:.2f} s)')


def bench_step(quick: bool) -> None:
    calls = 5000 if quick else 20000
    print(f'(c) Stepper.step(1e-3) at the default configuration, {calls} calls after warm-up')
    stepper = Stepper(FlapperConfig())
    clock = time.perf_counter_ns
    for _ in range(2000):
        stepper.step(1e-3)

    def measure(function, argument) -> list[float]:
        durations = []
        for _ in range(calls):
            start = clock()
            function(argument)
            durations.append(clock() - start)
        return sorted(d / 1e3 for d in durations)

    step = measure(stepper.step, 1e-3)
    bare = measure(math.sin, 0.5)

    def line(name: str, sample: list[float]) -> float:
        mean = statistics.fmean(sample)
        print(f'    {name}: mean {mean:8.2f} us   median {sample[len(sample) // 2]:8.2f} us   '
              f'p99 {sample[int(0.99 * len(sample))]:8.2f} us')
        return mean

    step_mean = line('Stepper.step(1e-3)', step)
    bare_mean = line('math.sin(0.5)     ', bare)
    print(f'    ratio step/bare call: {step_mean / bare_mean:.0f}x   goal < 20 us: '
          f'{goal(step_mean < 20.0)} ({step_mean:.1f} us)')


def _command(argv: list[str], code: str | None = None, tree: str | None = None
             ) -> tuple[float, float]:
    """
    Return ``(wall, CPU)`` seconds of a fresh process: ``flapper ARGV``, or ``code``.

    ``tree``: run the package found there instead (``flapper`` through ``python -c``).
    """
    flapper = os.path.join(os.path.dirname(sys.executable), 'flapper')
    env = None
    if tree is not None:
        env = dict(os.environ, PYTHONPATH=tree)
        code = code or ('import sys; from flapper_ros.cli.main import main; '
                        'sys.exit(main(sys.argv[1:]))')
    command = [sys.executable, '-c', code, *argv] if code is not None else [flapper, *argv]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    # In tree: ``python -c`` puts the working directory first on its path, before PYTHONPATH.
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env, cwd=tree)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _best(runs: list[tuple[float, float]]) -> tuple[float, float]:
    return min(w for w, _ in runs), min(c for _, c in runs)


def _baseline_tree(commit: str, folder: str) -> str | None:
    """Extract ``commit``'s package into ``folder``, its numba cache warmed; None if no git."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        archive = subprocess.run(['git', '-C', root, 'archive', commit, 'flapper_ros'],
                                 check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    subprocess.run(['tar', '-x', '-C', folder], input=archive, check=True)
    for argv in (['thrust', '-b', '1', '-K', *(['1.3'] * 30), '--rtol', '1e-2'],
                 ['sweep', '-b', '1', '2', '3', '4', '-K', '1.3', '--rtol', '1e-2',
                  '--workers', '1', '--no-progress']):
        _command(argv, tree=folder)  # compiles once, untimed
    return folder


# The commands of issue 23's start-up and sweep figures.
ONE = ['thrust', '-b', '1', '-K', '1.3', '--rtol', '1e-4']
# The same point on the compiled kernels (``--links`` always takes them): the start-up that a
# many-point command pays too, importing numba and loading its cache, and issue 23's meaning
# of "start-up" (its one point then ran compiled).
ONE_COMPILED = [*ONE, '--links', '1']
MAP = ['sweep', '-b', '0.05:20:100:log', '-K', '0.05:20:100:log', '--rtol', '1e-4',
       '--no-progress', '--out', '-']


def bench_startup(quick: bool, baseline: str | None) -> None:
    repeat = 3 if quick else 5
    many = ['thrust', '-b', '1', '-K', *(f'{k:.6g}' for k in sweep_grid()), '--rtol', '1e-4']
    swept = ['sweep', '-b', '1', '-K', '0.05:20:200:log', '--rtol', '1e-4', '--no-progress',
             '--out', '-']
    commands = {'one': ONE, 'one_compiled': ONE_COMPILED, 'many': many, 'swept': swept,
                'map': MAP}
    print(f'(d) start-up and sweeps, fresh processes, best of {repeat} (wall and CPU seconds '
          f'of the process and its workers; load average {os.getloadavg()[0]:.1f})')
    with tempfile.TemporaryDirectory() as folder:
        tree = _baseline_tree(baseline, folder) if baseline else None
        runs: dict[str, list[tuple[float, float]]] = {k: [] for k in commands}
        old: dict[str, list[tuple[float, float]]] = {k: [] for k in commands}
        for _ in range(repeat):  # interleaved, so that a burst of load hits all alike
            for name, argv in commands.items():
                runs[name].append(_command(argv))
                if tree is not None:
                    old[name].append(_command(argv, tree=tree))
    best = {k: _best(v) for k, v in runs.items()}
    before = {k: _best(v) for k, v in old.items() if v}
    (w1, c1) = best['one']

    def line(name: str, label: str) -> None:
        wall, cpu = best[name]
        text = f'    {label:<44}: {wall:6.2f} s wall {cpu:6.2f} s CPU'
        if name in before:
            ow, oc = before[name]
            text += (f'; {baseline[:7]}: {ow:6.2f} s wall {oc:6.2f} s CPU, ratio '
                     f'{wall / ow:.2f} wall {cpu / oc:.2f} CPU')
        print(text)

    line('one', 'flapper thrust, one point (the start-up)')
    print(f'    goal <= 0.6 s: {goal(min(w1, c1) <= 0.6)} ({w1:.2f} s wall, {c1:.2f} s CPU)')
    line('one_compiled', 'the same point on the compiled kernels')
    (wj, cj) = best['one_compiled']
    for name, label in (('many', 'flapper thrust, the 200 points of (b)'),
                        ('swept', 'flapper sweep -b 1 -K 0.05:20:200:log')):
        line(name, label)
        wall, cpu = best[name]
        print(f'      beyond the interpreted one point: {wall - w1:.2f} s wall, '
              f'{cpu - c1:.2f} s CPU')
        print(f'      beyond the compiled one point (numba started): {wall - wj:.2f} s wall, '
              f'{cpu - cj:.2f} s CPU; goal <= 0.3 s: {goal(min(wall - wj, cpu - cj) <= 0.3)}')
    line('map', 'flapper sweep, 100 x 100 (b, K_g) map')
    print(f'      goal <= 5 s wall on 2 cores: {goal(best["map"][0] <= 5.0)}')


def bench_map(quick: bool) -> None:
    from flapper_ros.studies.sweep import grid, sweep

    count = 40 if quick else 100
    values = [0.05 * (400.0) ** (i / (count - 1)) for i in range(count)]
    points = grid('granular', values, values)
    print(f'(e) {count} x {count} (b, K_g) map, granular, rtol {TARGET:g}, sweep() on 2 '
          'processes (method auto: one stroke table per K_g)')
    start = time.perf_counter()
    rows = sweep(points, rtol=TARGET, workers=2, progress=False)
    elapsed = time.perf_counter() - start
    failed = sum(r['status'] != 'ok' for r in rows)
    sample = points[::max(1, len(points) // 200)]
    loop, values_core = timed(lambda: [mean_thrust('granular', p.b, p.K, rtol=TARGET)
                                       for p in sample])
    estimate = loop * len(points) / len(sample)
    by_point = {(r['b'], r['K']): r['mean_thrust'] for r in rows}
    worst = max(abs(by_point[(p.b, p.K)] - v.mean_thrust) / max(abs(v.mean_thrust), 1e-3)
                for p, v in zip(sample, values_core))
    print(f'    sweep: {elapsed:6.2f} s wall ({failed} failed); serial mean_thrust loop, '
          f'estimated from {len(sample)} points: {estimate:6.2f} s; '
          f'ratio {estimate / elapsed:.1f}x')
    print(f'    largest difference stroke vs core over those points: {worst:.1e} (relative, '
          f'floor 1e-3)')
    if count == 100:
        print(f'    goal <= 5 s: {goal(elapsed <= 5.0)}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='fewer repeats and points')
    parser.add_argument('--profile', action='store_true',
                        help='also print a cProfile of the core sweep (serial)')
    parser.add_argument('--baseline', metavar='COMMIT', default=BASELINE,
                        help='commit whose (d) commands are timed beside, as ratios '
                             f"(default {BASELINE[:7]}, main before issue 23's wave 5; '' none)")
    parser.add_argument('--only-startup', action='store_true', help='only (d)')
    args = parser.parse_args()
    start = time.perf_counter()
    if args.only_startup:
        bench_startup(args.quick, args.baseline or None)
        print(f'total {time.perf_counter() - start:.0f} s')
        return
    single = bench_single(args.quick)
    bench_sweep(args.quick, single['steps'])
    bench_step(args.quick)
    bench_startup(args.quick, args.baseline or None)
    bench_map(args.quick)
    if args.profile:
        profile = cProfile.Profile()
        profile.runcall(lambda: [core_point(k) for k in sweep_grid()])
        pstats.Stats(profile).sort_stats('tottime').print_stats(15)
    print(f'total {time.perf_counter() - start:.0f} s')


if __name__ == '__main__':
    main()
