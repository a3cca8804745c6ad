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
The package's one error root, :class:`FlapperError`, and the errors of the core under it.

Each layer raises its own subclass (``SolverError`` here, ``BagError`` for bags,
``AnalysisError`` for the analysis of a bag); a front end catches ``FlapperError`` alone and
turns it into one line and an exit status.  :class:`ConfigurationError` is also a
``ValueError``, so that code validating its input the standard way keeps working.
"""

from __future__ import annotations


class FlapperError(Exception):
    """Something flapper_ros was asked to do failed; the message says what and why."""


class ConfigurationError(FlapperError, ValueError):
    """A parameter, option or argument is out of its domain; nothing was done."""


class SolverError(FlapperError, RuntimeError):
    """The torque balance could not be solved; the state is left as it was."""


class TimeLimitError(FlapperError):
    """A computation ran out of its time (or was called off) before it found an answer."""
