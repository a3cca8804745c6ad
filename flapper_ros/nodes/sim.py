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
The ``sim`` command: ``ros2 run flapper_ros sim`` and ``flapper sim``, the simulator node's main.

Parses the node's own arguments (``--paused``, ``--wait-for TOPIC[:COUNT] ...``,
``--wait-timeout``, ``--wait-for-node``, ``--orbit-time-limit``; ``--ros-args`` go to rclpy)
and spins :class:`~flapper_ros.nodes.sim_node.SimNode` until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import sys

from flapper_ros.core import jit
from flapper_ros.core.errors import SolverError
from flapper_ros.nodes.dds_profile import use_writer_profile
from flapper_ros.nodes.ros_args import one_line, own_args_or_exit, REFUSED
from flapper_ros.nodes.signals import (ignore_stop_signals, init_rclpy, shut_down,
                                       spin_until_stopped)
from flapper_ros.nodes.start_hold import (parse_wait_for, StartHoldError, StartTimeout,
                                          WAIT_TIMEOUT)
import rclpy


def main(argv: list[str] | None = None) -> int:
    """
    Run the node until SIGINT or SIGTERM (once or repeatedly); exit code 0 for both.

    The process ends through Python's finalization, not at once: the DDS participant must be
    deleted (:func:`~flapper_ros.nodes.signals.shut_down`), which tells the graph the node
    has gone; after an ``os._exit`` its name stayed in ``ros2 node list`` until its lease
    expired.
    """
    try:
        code = _run(argv)
    except KeyboardInterrupt:
        # A signal before the node's own handling of them (init_rclpy), as Python starts.
        ignore_stop_signals()
        code = 0
    return code


def _seconds(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'must be finite and > 0, got {text!r}')
    return value


def _run(argv: list[str] | None) -> int:
    # The kernels start interpreted and compiled ones take their place once numba has them
    # (flapper_ros.nodes.sim_kernels): so the core is imported here, after deferring them.
    jit.defer()
    from flapper_ros.nodes.sim_node import NODE_NAME, SimNode
    from flapper_ros.nodes.sim_orbits import ORBIT_TIME_LIMIT

    prog = 'sim' if argv is None else 'flapper sim'
    argv = sys.argv if argv is None else [prog, *argv]
    parser = argparse.ArgumentParser(
        prog=prog, description='Flexible flapper simulator node (parameters: --ros-args -p '
        'NAME:=VALUE or --params-file FILE).')
    parser.add_argument('--paused', action='store_true', help='start paused')
    parser.add_argument('--wait-for', nargs='+', action='extend', default=[],
                        metavar='TOPIC[:COUNT]',
                        help='hold time at 0 until each TOPIC has COUNT (default 1) '
                             'subscribers matched, e.g. a recorder started to record the run '
                             'from its first step')
    parser.add_argument('--wait-timeout', type=float, default=WAIT_TIMEOUT, metavar='SECONDS',
                        help=f'give up (exit 1) after this long without the matches '
                             f'(default {WAIT_TIMEOUT:g}; 0: wait for ever)')
    parser.add_argument('--wait-for-node', metavar='NODE',
                        help='with --wait-for: the subscriptions of this node (a recorder) '
                             'must be among those matched, whoever else subscribes')
    parser.add_argument('--orbit-time-limit', type=_seconds, default=ORBIT_TIME_LIMIT,
                        metavar='SECONDS',
                        help="CPU seconds a granular chain's start orbit may take to find, "
                        f'on a change of links, on ~/reset and at start (default '
                        f'{ORBIT_TIME_LIMIT:g})')
    own = own_args_or_exit(argv, parser.prog)
    args = parser.parse_args(own[1:])
    try:
        wait_for = parse_wait_for(args.wait_for)
        if not (args.wait_timeout >= 0.0 and math.isfinite(args.wait_timeout)):
            raise StartHoldError(f'--wait-timeout must be finite and >= 0 s (0: for ever), '
                                 f'got {args.wait_timeout!r}')
        if args.wait_for_node and not wait_for:
            raise StartHoldError('--wait-for-node needs --wait-for: the topics to wait on')
    except StartHoldError as err:
        parser.error(str(err))
    # Before the node exists: its writers' NACK suppression (dds_profile).
    profile = use_writer_profile()
    init_rclpy(argv)
    node = None
    try:
        try:
            node = SimNode(paused=args.paused, wait_for=wait_for,
                           wait_timeout=args.wait_timeout, wait_for_node=args.wait_for_node,
                           orbit_time_limit=args.orbit_time_limit)
        except StartHoldError as err:
            sys.stderr.write(f'{prog}: error: {err}\n')
            return 2
        except REFUSED + (ValueError,) as err:
            # Start parameters out of their domain are a usage error, as a bad option is.
            sys.stderr.write(f'{prog}: error: invalid parameters: {one_line(err)}\n')
            return 2
        except SolverError as err:
            rclpy.logging.get_logger(NODE_NAME).fatal(f'cannot start the flapper: {err}')
            return 1
        finally:
            if profile is not None:
                profile.unlink(missing_ok=True)  # read when the node's participant was made
        spin_until_stopped(node)
    except StartTimeout as err:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(err))
        return 1
    except KeyboardInterrupt:
        pass  # a stop signal while a chain's start orbit was searched for (Background.wait)
    finally:
        shut_down(node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
