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
The N-link flapper's model: N rigid links of length ``L/N`` joined by N torsional springs.

Spring ``i`` joins link ``i`` to link ``i - 1``; spring 0 joins link 0 to the driven end, as
the paper's one spring does, so ``links = 1`` is the paper's flapper exactly.  The medium acts
on every link with the paper's force densities (granular RFT, eqs. 2.5-2.6, or viscous RFT,
eq. 2.3); the balance of torque on each sub-chain about its joint (the model and its
Jacobian: :mod:`flapper_ros.core.chain.kernels`) gives the N joint rates.

Stiffness.  ``K`` is the dimensionless bending stiffness of the filament the chain stands
for, ``A / (C_par L^3)`` (granular) or ``A / (xi_perp omega L^4)`` (viscous); spring ``i`` is
``K_i = N K p_i`` with the profile ``p`` (default 1: the uniform ``kappa_i = A N / L``).  For
one link that is the paper's ``K_g = kappa / (C_par L^2)`` or ``K_v = kappa / (xi_perp L^3
omega)``, with ``kappa = A / L``; an SI configuration's ``stiffness`` is read the same way.

Dimensionless numbers (:func:`sperm_number`):

- viscous: the sperm number ``Sp = L (xi_perp omega / A)^(1/4) = K^(-1/4)``, the filament's
  length over the length on which bending and viscous drag balance (Wiggins & Goldstein
  1998);
- granular analogue: the drag does not depend on speed, so no frequency enters; bending
  torque ``A / l`` balances the granular torque ``C_par l^2`` on a length
  ``l_g = (A / C_par)^(1/3)``, and ``Sp_g = L / l_g = K^(-1/3)``.  Over one stroke the
  filament bends on that length; the amplitude ``b`` sets only how much of the stroke the
  turning points take (paper sec. IV B: at ``b >> 1`` the thrust depends on ``K`` alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import NamedTuple, Sequence

from flapper_ros.core.asymptotics import granular_large_k_f1
from flapper_ros.core.chain import kernels as ck
from flapper_ros.core.dynamics import SolverError
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, Medium, RATIO
from flapper_ros.core.parameters import FlapperConfig, MAX_LINKS
from flapper_ros.core.thrust import make_model
import numpy as np

# The model as the kernels take it: kind, sin^2 gamma0, weight, 1/gamma, springs.
KernelArgs = tuple[int, float, float, float, np.ndarray]


@dataclass(frozen=True)
class ChainModel:
    """
    Dimensionless N-link flapper (see the module docstring for ``K`` and ``springs``).

    :param springs: the joint stiffnesses ``K_i``, spring 0 at the driven end.
    """

    medium: str
    b: float
    K: float  # noqa: N815 (the paper's name)
    springs: tuple[float, ...]
    ratio: float = RATIO
    gamma0: float = GAMMA0
    drag_ratio: float = DRAG_RATIO
    _arrays: dict[str, KernelArgs] = field(default_factory=dict, compare=False, repr=False)

    @property
    def links(self) -> int:
        return len(self.springs)

    @property
    def strokes(self) -> bool:
        """Whether the dynamics run stroke by stroke (granular: the force reverses)."""
        return self.medium == 'granular'

    @property
    def kernel_args(self) -> KernelArgs:
        """Return the model as the kernels take it: kind, sin^2 g0, weight, 1/gamma, springs."""
        if not self._arrays:
            args: tuple[int, float, float, float]
            if self.medium == 'granular':
                medium = GranularMedium(self.ratio, self.gamma0)
                args = (ck.GRANULAR, medium.mu2, medium.weight, 0.0)
            else:
                args = (ck.VISCOUS, 0.0, 0.0, 1.0 / self.drag_ratio)
            self._arrays['args'] = args + (np.array(self.springs, dtype=float),)
        return self._arrays['args']

    def rate(self, t: float) -> float:
        return abs(self.b * math.cos(t)) if self.strokes else 1.0

    def drive(self, t: float, sigma: float) -> float:
        """Return ``v0``, the driven end's velocity per unit rate (``sigma``, or ``b cos t``)."""
        return sigma if self.strokes else self.b * math.cos(t)

    def balance(self, t: float, theta: np.ndarray, w: np.ndarray, sigma: float = 1.0,
                jacobian: bool = False) -> tuple[np.ndarray, ...]:
        """Return ``(R, dR/dtheta, dR/dw, links)`` of :func:`chain_balance`."""
        return ck.chain_balance(*self.kernel_args, self.drive(t, sigma),
                                np.asarray(theta, dtype=float), np.asarray(w, dtype=float),
                                jacobian)

    def solve(self, t: float, theta: np.ndarray, w: np.ndarray | None = None,
              sigma: float = 1.0) -> np.ndarray:
        """Return the joint rates ``w`` that balance the chain at ``theta``."""
        theta = np.asarray(theta, dtype=float)
        guess = np.zeros(theta.size) if w is None else np.asarray(w, dtype=float)
        ok, w, _ = ck.chain_solve(*self.kernel_args, self.drive(t, sigma), theta, guess)
        if not ok:
            raise SolverError(f'no balance of the chain at theta={theta!r}')
        return w


def chain_model(medium: str, b: float, K: float, links: int = 1,  # noqa: N803
                stiffness_profile: Sequence[float] | None = None, *, ratio: float = RATIO,
                gamma0: float = GAMMA0, drag_ratio: float = DRAG_RATIO) -> ChainModel:
    """
    Build and validate a dimensionless chain: ``K_i = links K stiffness_profile[i]``.

    The medium, ``b``, ``K`` and the medium's coefficients are validated as
    :func:`~flapper_ros.core.thrust.make_model` validates them; the links and the profile
    here.

    :param stiffness_profile: ``links`` numbers >= 0 (default all 1); spring 0 may be 0 (a
        free hinge at the driven end) in a viscous fluid.
    :raises ConfigurationError: (a ``ValueError``) naming the argument out of its domain.
    """
    make_model(medium, b, K, ratio=ratio, gamma0=gamma0, drag_ratio=drag_ratio)
    b, K, ratio, gamma0, drag_ratio = map(float, (b, K, ratio, gamma0, drag_ratio))  # noqa: N806
    if isinstance(links, bool) or not isinstance(links, int) or not 1 <= links <= MAX_LINKS:
        raise ConfigurationError(f'links must be an integer in [1, {MAX_LINKS}], got {links!r}')
    if stiffness_profile is None:
        profile = [1.0] * links
    else:
        profile = [float(p) for p in stiffness_profile]
    if len(profile) != links:
        raise ConfigurationError(f'stiffness_profile needs {links} values, got {len(profile)}')
    if not all(math.isfinite(p) and p >= 0.0 for p in profile) or (
            medium == 'granular' and not profile[0] > 0.0) or not all(
            p > 0.0 for p in profile[1:]):
        raise ConfigurationError(f'stiffness_profile must be finite and > 0 (spring 0 may be '
                                 f'0 in a viscous fluid), got {profile!r}')
    springs = tuple(links * K * p for p in profile)
    return ChainModel(medium, b, K, springs, ratio, gamma0, drag_ratio)


def config_chain(config: FlapperConfig) -> ChainModel:
    """
    Return the dimensionless chain of an SI configuration, its shape ``config``'s.

    ``config.stiffness`` is read as ``A / L`` (the one spring of the paper's flapper), so
    ``config.K`` is the filament's ``K`` and joint ``i`` of ``N = config.links`` has
    ``kappa_i = N p_i stiffness`` (``p = config.stiffness_profile``, uniform if empty).
    """
    return chain_model(config.medium, config.b, config.K, config.links,
                       config.stiffness_profile or None,
                       ratio=config.C_S / config.C_F, gamma0=config.gamma0,
                       drag_ratio=config.drag_ratio)


def sperm_number(medium: str, K: float) -> float:  # noqa: N803
    """``Sp = K^(-1/4)`` (viscous) or its granular analogue ``K^(-1/3)`` (module docstring)."""
    viscous = Medium.of(medium) is Medium.VISCOUS
    return float(K ** (-0.25 if viscous else -1.0 / 3.0))


def large_stiffness_thrust(links: int, K: float, ratio: float = RATIO,  # noqa: N803
                           gamma0: float = GAMMA0) -> float:
    """
    Leading-order granular thrust of a uniform chain at ``K >> 1``: ``c_N F1 / K``.

    The paper's weakly flexible limit (sec. IV A) link by link: the chain translates almost
    straight and normal to itself, so each sub-chain's granular torque about its joint is
    ``(1 + weight)(1 - x_j)^2 / 2`` (``weight = (C_S/C_F) cos gamma0``), balanced by
    ``N K dtheta_j``; the thrust density is ``weight |theta(x)|``.  Hence
    ``c_N = (1/N) sum_j (1 - j/N)^3``: 1 for one link (the paper's ``F1 / K_g``), 1/4 for the
    filament.
    """
    c = sum((1.0 - j / links) ** 3 for j in range(links)) / links
    return c * granular_large_k_f1(ratio, gamma0) / K


class LinkWrench(NamedTuple):
    """Force of the medium on one link [N] and its torque about the link's joint [N m]."""

    force_x: float
    force_y: float
    torque: float


def totals(links: np.ndarray) -> np.ndarray:
    """Total force ``(F_x, F_y)`` on the chain and its torque about the driven end."""
    return ck.totals(links)
