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
The two media of the paper, and the default coefficients of each: written here only.

The default granular medium is the loosely packed one of Maladen et al. (2009),
``C_S/C_F = 1.82`` and ``gamma0 = 13.8 deg``, with which the paper's steady-limit numbers come
out; the default viscous fluid has the slender-body resistance ratio
``gamma = xi_perp/xi_par = 2``.
"""

from __future__ import annotations

import enum
import math

from flapper_ros.core.errors import ConfigurationError

# Granular: C_S / C_F, and the RFT angle gamma0 [rad].
RATIO = 1.82
GAMMA0 = math.radians(13.8)
# Viscous: the resistance ratio gamma = xi_perp / xi_par.
DRAG_RATIO = 2.0


class Medium(enum.StrEnum):
    """
    The surrounding medium; equal to (and printed as) its name, ``'granular'`` or ``'viscous'``.

    A string enum, so that a parameter file's, a bag's or a CSV row's ``'granular'`` is a
    ``Medium`` as it stands.
    """

    GRANULAR = 'granular'
    VISCOUS = 'viscous'

    @classmethod
    def of(cls, value: str) -> Medium:
        """
        Return the medium named ``value``.

        :raises ConfigurationError: for any other name.
        """
        try:
            return cls(value)
        except ValueError:
            raise ConfigurationError(
                f"medium must be 'granular' or 'viscous', got {value!r}") from None

    @property
    def strokes(self) -> bool:
        """Whether the motion splits into strokes of the driven end (rate-independent force)."""
        return self is Medium.GRANULAR

    @property
    def k_name(self) -> str:
        """Return the paper's name of the dimensionless stiffness in this medium."""
        return 'K_g' if self is Medium.GRANULAR else 'K_v'


MEDIA: tuple[str, ...] = tuple(m.value for m in Medium)
