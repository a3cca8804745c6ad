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

"""Step grids over a stroke or half period, graded where a chain's path is not smooth."""

from __future__ import annotations

import math

from flapper_ros.core.thrust import uniform_steps


def crossing_steps(n: int, crossing: float) -> list[float]:
    """
    Return about ``n`` steps over a stroke, graded quadratically at ``crossing`` only.

    For one link: where it passes ``theta = 0`` the thrust density has a ``|t - t*| log|t -
    t*|`` point (as in the one-link core).  Unlike
    :func:`~flapper_ros.core.thrust.graded_steps` the steps are not refined at the turning
    point; the L-stable step takes the rod's swing there in its stride.
    """
    h = math.pi / n
    if not 0.0 < crossing < math.pi:
        return uniform_steps(n)
    first = math.ceil(2.0 * crossing / h)
    second = math.ceil(2.0 * (math.pi - crossing) / h)
    nodes = [crossing * (1.0 - (1.0 - j / first) ** 2) for j in range(first)]
    nodes += [crossing + (math.pi - crossing) * (j / second) ** 2 for j in range(second + 1)]
    return [b - a for a, b in zip(nodes, nodes[1:])]


def start_steps(n: int) -> list[float]:
    """
    Return ``2 n`` steps over a stroke, graded quadratically at its start (longest ``pi/n``).

    At a turning point each joint of a granular chain swings across on a travel ``dy ~
    1/lambda_j`` (its stiff rate), i.e. within ``dt ~ (lambda_j b)^(-1/2)``; uniform steps
    leave the swings of ever smaller scales unresolved, and the thrust then converges
    erratically.  Nodes ``pi (j / 2n)^2`` resolve scales down to ``~h^2``.  The crossings of
    ``theta = 0`` (N of them, one per link) are not graded: their errors, ``~h^2 log h``
    each, are measured to stay below 1e-5 relative from ``n = 64`` on.
    """
    m = 2 * n
    nodes = [math.pi * (j / m) ** 2 for j in range(m + 1)]
    return [b - a for a, b in zip(nodes, nodes[1:])]


def snap_steps(n: int, fold: float, jump: float = 0.0) -> list[float]:
    """
    Return steps over a stroke graded quadratically at its start, at a fold and after a jump.

    A soft chain's path ends at a fold ``fold`` after the stroke's start (see :func:`snap`),
    where its rates vary as the square root of the distance: steps of ``h`` there leave
    errors of ``h^1.5`` that depend on where the fold falls between two nodes.  Steps of
    ``h^2`` at the fold bring them to ``h^3``.  On ``[0, fold]`` the nodes ``fold g(j/m)``
    with ``g(u) = u^2 (3 - 2u)`` (graded at both ends, ``m`` to match :func:`start_steps`'s
    steps at the start); after it ``2 n`` steps graded at it as :func:`start_steps`'s at
    the start, of which the snap skips those it covers.  The path resumes ``jump`` after
    the fold, at a branch's end, where the steps are graded again (measured at K = 0.3, N =
    4: graded at the fold only, the levels' changes stalled at 5e-5 between two doublings;
    graded at the jump's end too, they fall at an order of about 2).
    """
    if not 0.0 < fold < math.pi / 2:
        return start_steps(n)
    m = max(2, math.ceil(2 * n * math.sqrt(3.0 * fold / math.pi)))
    nodes = [fold * u * u * (3.0 - 2.0 * u) for u in (j / m for j in range(m + 1))]
    after = [fold + (math.pi - fold) * (j / (2 * n)) ** 2 for j in range(1, 2 * n + 1)]
    if 0.0 < jump < math.pi - fold:
        # Short steps from the fold still, so the snap starts at it: a step across the jump
        # can converge, to a path of the chain the snap does not take.
        resume = fold + jump
        after = [a for a in after if a < resume] + [
            resume + (math.pi - resume) * (j / (2 * n)) ** 2 for j in range(2 * n + 1)]
    return [b - a for a, b in zip(nodes + after, (nodes + after)[1:])]
