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

"""The model's side of a segment: its configuration, the core's mean thrust, settling."""

from __future__ import annotations

from flapper_ros.analysis.results import Segment
from flapper_ros.core.errors import FlapperError
from flapper_ros.core.parameters import BY_NAME, CHAIN_FIELDS, CONFIG_FIELDS, FlapperConfig
from flapper_ros.core.thrust import steady_mean_thrust


def check_settling(segment: Segment, settle_tol: float) -> None:
    """Warn if the transient outlasted the model's own settling from rest (plus 2 periods)."""
    if segment.config is None or segment.unexplained or segment.parameters.get('links', 1) > 1:
        return  # the chain's settling from rest is not modelled
    if segment.parameters.get('drive_source', 'waveform') == 'command':
        return  # nor a commanded drive's
    straddling = sum(1 for p in segment.periods if p.start < segment.t_start)
    transient = segment.transient - straddling
    settling = _model_settling(segment.config, settle_tol)
    if settling is not None and transient > settling + 2:
        segment.warnings.append(
            f'the transient took {transient} periods, longer than the model needs from rest '
            f'for these parameters ({settling} periods to {settle_tol:g})')


_SETTLING_CACHE: dict[tuple[FlapperConfig, float], int | None] = {}


def _model_settling(config: FlapperConfig, settle_tol: float) -> int | None:
    """Return the periods the model takes from rest until successive means agree to tol."""
    key = (config, settle_tol)
    if key not in _SETTLING_CACHE:
        from flapper_ros.core.thrust import config_model, march

        try:
            _SETTLING_CACHE[key] = march(config_model(config), rtol=settle_tol,
                                         max_periods=1000)[1]
        except (ValueError, RuntimeError):
            _SETTLING_CACHE[key] = None
    return _SETTLING_CACHE[key]


_MODEL_CACHE: dict[FlapperConfig, float] = {}


def model_check(segment: Segment) -> None:
    """Set the segment's configuration and the core's prediction for it."""
    try:
        # A bag from before the chain has neither links nor a profile: one link.
        config = FlapperConfig(**{name: segment.parameters[name] if name not in CHAIN_FIELDS
                                  else segment.parameters.get(name, BY_NAME[name].default)
                                  for name in CONFIG_FIELDS})
        if config.links == 1:
            config = config.rod
    except (KeyError, ValueError) as err:
        segment.model_error = f'the parameters do not make a flapper: {err}'
        return
    segment.config = config
    if segment.parameters.get('drive_source', 'waveform') == 'command':
        # The drive followed commands: the core's waveform prediction is not for that motion.
        segment.model_error = ('a commanded drive (drive_source command): the model predicts '
                               'the waveform run, not the commanded motion')
        return
    if config not in _MODEL_CACHE:
        try:
            _MODEL_CACHE[config] = _predict(config)
        except (FlapperError, ValueError) as err:  # ValueError: scipy's root finders
            segment.model_error = f'the model has no periodic steady state: {err}'
            return
    segment.model_mean_thrust = _MODEL_CACHE[config]


def _predict(config: FlapperConfig) -> float:
    """Return the model's steady mean thrust [N]: the rod's, or the chain's for N > 1."""
    if config.links == 1:
        return steady_mean_thrust(config)
    from flapper_ros.core.chain import chain_mean_thrust, config_chain

    model = config_chain(config)
    return chain_mean_thrust(model).mean_thrust * config.force_scale
