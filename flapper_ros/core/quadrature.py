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

"""Gauss-Legendre rules on ``[0, 1]``, the one source of the core's fixed quadratures."""

from __future__ import annotations

from functools import lru_cache

from flapper_ros.core.errors import ConfigurationError
import numpy as np


@lru_cache(maxsize=None)
def gauss_legendre(points: int) -> tuple[tuple[float, float], ...]:
    """
    Return the ``points``-point Gauss-Legendre rule on ``[0, 1]`` as ``(node, weight)`` pairs.

    Exact for polynomials of degree ``2 points - 1``.  Plain floats in a tuple, which the
    compiled kernels take as a constant.

    :raises ConfigurationError: (a ``ValueError``) unless ``points`` is an integer >= 1.
    """
    if not (isinstance(points, int) and points >= 1):
        raise ConfigurationError(f'points must be an integer >= 1, got {points!r}')
    nodes, weights = np.polynomial.legendre.leggauss(points)
    return tuple((float((x + 1.0) / 2.0), float(w / 2.0)) for x, w in zip(nodes, weights))
