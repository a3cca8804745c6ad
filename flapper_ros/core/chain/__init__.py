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
The N-link flapper: N rigid links joined by N torsional springs (``links = 1``: the paper's).

By concern:

- :mod:`~flapper_ros.core.chain.model`: the dimensionless chain, its validation, the SI
  configuration's chain, the sperm number and the stiff chain's asymptote;
- :mod:`~flapper_ros.core.chain.kernels`: the compiled balance, its Jacobian and one Radau
  step;
- :mod:`~flapper_ros.core.chain.integration`: the path over a stroke and a soft chain's snap;
- :mod:`~flapper_ros.core.chain.grids`: step grids graded where the path is not smooth;
- :mod:`~flapper_ros.core.chain.orbit`: the periodic orbit and its mean thrust;
- :mod:`~flapper_ros.core.chain.stepper`: :class:`ChainStepper`, fixed steps in SI units.

The names callers use are all here, so ``from flapper_ros.core.chain import ...`` and
``chain.ChainStepper`` read as before the split.
"""

from flapper_ros.core.chain.grids import crossing_steps, snap_steps, start_steps
from flapper_ros.core.chain.integration import (ChainTrace, half_period, integrate, MAX_HALVINGS,
                                                MAX_SNAP, REGULAR, snap, SNAP_HINT, SNAP_TOL,
                                                Stages, Warm)
from flapper_ros.core.chain.model import (chain_model, ChainModel, config_chain, KernelArgs,
                                          large_stiffness_thrust, LinkWrench, sperm_number)
from flapper_ros.core.chain.orbit import (chain_mean_thrust, ChainSteadyState, kept_orbit,
                                          ORBITS_KEPT, SNAP_RTOL, start_orbit)
from flapper_ros.core.chain.stepper import ChainStepper
from flapper_ros.core.dynamics import SolverError
from flapper_ros.core.parameters import MAX_LINKS

__all__ = ['chain_mean_thrust', 'ChainModel', 'ChainSteadyState', 'ChainStepper', 'ChainTrace',
           'KernelArgs', 'LinkWrench', 'MAX_HALVINGS', 'MAX_LINKS', 'MAX_SNAP', 'ORBITS_KEPT',
           'REGULAR', 'SNAP_HINT', 'SNAP_RTOL', 'SNAP_TOL', 'SolverError', 'Stages', 'Warm',
           'chain_model', 'config_chain', 'crossing_steps', 'half_period', 'integrate',
           'kept_orbit', 'large_stiffness_thrust', 'snap', 'snap_steps', 'sperm_number',
           'start_orbit', 'start_steps']
