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
Drive waveforms: how the driven end travels between ``-b`` and ``b`` in one period.

The driven end is at ``y(t) = b Y(t)`` (dimensionless, phase ``t``), with ``Y`` odd,
half-wave symmetric (``Y(t + pi) = -Y(t)``), ``Y(+-pi/2) = +-1`` and monotone within each
stroke, so the turning points stay at ``t = +-pi/2`` for every waveform:

- ``sine``: ``Y = sin t``, the paper's drive (the default);
- ``triangle``: ``Y = (2/pi) arcsin(sin t)``, constant-speed strokes, ``|Y'| = 2/pi``;
- ``tanh``: ``Y = tanh(s sin t) / tanh(s)`` with the shape ``s >= 0``: ``s -> 0`` is the sine
  (``Y = sin t + O(s^2)``), and ``s -> infinity`` a square wave smoothed over
  ``|t| ~ 1/s`` about the mid-stroke, the end resting near ``+-b`` most of the period.

Only ``Y'`` enters the dynamics (the velocity factor, ``cos t`` for the sine).  The compiled
kernels take a waveform as an integer code and the shape (:attr:`Waveform.kernel_args`, built
once per model), the sine first, so the sine costs one integer comparison.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math

from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.jit import kernel
import numpy as np

__all__ = ['drive_velocity', 'SHAPE_MAX', 'SINE', 'Waveform', 'WaveformName', 'WAVEFORMS']

# Kernel codes.
SINE_CODE, TRIANGLE_CODE, TANH_CODE = 0, 1, 2
# The largest tanh shape accepted: Y is then a square wave but for |t| < 1/50 about mid-stroke.
SHAPE_MAX = 50.0
# The triangle's velocity jumps at the turning points, which every step of the integrators
# ends on; a step's end rounded a few ulps past one must still see the stroke it ends.  Its
# sign is therefore taken this far before t (phases are O(10), their rounding O(1e-15)).
_LEFT = 1e-9


class WaveformName(enum.StrEnum):
    """A drive waveform's name, equal to (and printed as) its string."""

    SINE = 'sine'
    TRIANGLE = 'triangle'
    TANH = 'tanh'


WAVEFORMS: tuple[str, ...] = tuple(w.value for w in WaveformName)
_CODES = {WaveformName.SINE: SINE_CODE, WaveformName.TRIANGLE: TRIANGLE_CODE,
          WaveformName.TANH: TANH_CODE}


@kernel
def drive_velocity(wave: int, shape: float, t: float) -> float:
    """
    Return ``Y'(t)``, the driven end's velocity over ``b omega`` (``cos t`` for the sine).

    At a triangle's turning point, the limit from before it (see ``_LEFT``).
    """
    if wave == SINE_CODE:
        return math.cos(t)
    if wave == TRIANGLE_CODE:
        return 2.0 / math.pi if math.cos(t - _LEFT) > 0.0 else -2.0 / math.pi
    if shape == 0.0:
        return math.cos(t)
    ch = math.cosh(shape * math.sin(t))
    return shape * math.cos(t) / (math.tanh(shape) * ch * ch)


@dataclass(frozen=True)
class Waveform:
    """
    A drive waveform: its name and, for ``tanh``, the shape ``s`` (see the module docstring).

    :raises ConfigurationError: (a ``ValueError``) for an unknown name or a shape out of
        ``[0, SHAPE_MAX]``, or a nonzero shape for a waveform without one.
    """

    name: str = WaveformName.SINE
    shape: float = 0.0

    def __post_init__(self) -> None:
        try:
            name = WaveformName(self.name)
        except ValueError:
            raise ConfigurationError(
                f'waveform must be one of {", ".join(WAVEFORMS)}, got {self.name!r}') from None
        shape = float(self.shape)
        if name is WaveformName.TANH:
            if not (math.isfinite(shape) and 0.0 <= shape <= SHAPE_MAX):
                raise ConfigurationError(
                    f'the tanh shape must be finite and in [0, {SHAPE_MAX:g}], got {shape!r}')
        elif shape != 0.0:
            raise ConfigurationError(f'the {name} waveform has no shape, got {shape!r}')
        object.__setattr__(self, 'name', name)
        object.__setattr__(self, 'shape', shape)

    @property
    def kernel_args(self) -> tuple[int, float]:
        """Return the waveform as the compiled kernels take it: code and shape."""
        return _CODES[WaveformName(self.name)], self.shape

    def __str__(self) -> str:
        return f'tanh:{self.shape:g}' if self.name == WaveformName.TANH else str(self.name)

    @classmethod
    def parse(cls, text: str, shape: float | None = None) -> Waveform:
        """
        Return the waveform ``sine``, ``triangle``, ``tanh`` (with ``shape``) or ``tanh:S``.

        :raises ConfigurationError: for anything else.
        """
        name, colon, given = text.partition(':')
        if colon and (not given.strip() or name != WaveformName.TANH):
            raise ConfigurationError(
                f'a waveform is NAME or tanh:SHAPE (a number after the colon), got {text!r}')
        if given:
            try:
                value = float(given)
            except ValueError:
                raise ConfigurationError(
                    f'a waveform is NAME or tanh:SHAPE, got {text!r}') from None
            return cls(name, value)
        return cls(name, 0.0 if shape is None else shape)

    @property
    def peak_velocity(self) -> float:
        """Return ``max |Y'|``: 1 for the sine, ``2/pi`` the triangle, ``s/tanh s`` the tanh."""
        if self.name == WaveformName.TRIANGLE:
            return 2.0 / math.pi
        if self.name == WaveformName.TANH and self.shape > 0.0:
            return self.shape / math.tanh(self.shape)
        return 1.0

    def velocity(self, t: float) -> float:
        """Return ``Y'(t)``."""
        return drive_velocity(*self.kernel_args, t)

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Return ``Y(t)``, in ``[-1, 1]``."""
        t = np.asarray(t, dtype=float)
        if self.name == WaveformName.SINE or (self.name == WaveformName.TANH
                                              and self.shape == 0.0):
            return np.asarray(np.sin(t))
        if self.name == WaveformName.TRIANGLE:
            return np.asarray(2.0 / math.pi * np.arcsin(np.clip(np.sin(t), -1.0, 1.0)))
        return np.asarray(np.tanh(self.shape * np.sin(t)) / math.tanh(self.shape))

    def phase_of(self, u: np.ndarray | float) -> np.ndarray:
        """Return the phase ``t`` in ``[-pi/2, pi/2]`` of the rising stroke where ``Y = u``."""
        u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        if self.name == WaveformName.SINE or (self.name == WaveformName.TANH
                                              and self.shape == 0.0):
            return np.asarray(np.arcsin(u))
        if self.name == WaveformName.TRIANGLE:
            return np.asarray(0.5 * math.pi * u)
        s = self.shape
        with np.errstate(divide='ignore'):  # u = +-1 at s where tanh(s) rounds to 1
            inner = np.arctanh(u * math.tanh(s)) / s
        return np.asarray(np.arcsin(np.clip(inner, -1.0, 1.0)))


SINE = Waveform()
