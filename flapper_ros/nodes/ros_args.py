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
A node's command line: its own options, and the ``--ros-args`` rcl parses, checked first.

rcl parses ``--ros-args`` (``-p``, ``--params-file``, remappings) in
``rclpy.utilities.remove_ros_args`` and again in ``rclpy.init``; a file that is missing or
not YAML made either raise ``RCLInvalidROSArgsError`` (a ``RuntimeError``) with rcl's
source locations, ``at /project/src/parser.c:271``, as a traceback.  :func:`own_args`
returns the arguments that are not ROS's, or raises :class:`RosArgsError` in one line;
:func:`own_args_or_exit` says that line and exits 2, as argparse does for its own options.
Parameters rcl parsed but the node refuses when it is made (``-p use_sim_time:=abc``, which
every node declares, or a value out of a declared range) are usage errors too:
:func:`node_or_exit` makes the node or says why not in one line and exits 2.
"""

from __future__ import annotations

import ast
import re
import sys
from typing import Callable, TypeVar

from flapper_ros.core.errors import ConfigurationError
import rclpy
from rclpy.exceptions import NameValidationException, ParameterException

N = TypeVar('N')
# What rclpy raises, making a node, for a parameter override or a name it cannot take.
REFUSED: tuple[type[BaseException], ...] = (ParameterException, NameValidationException)

# rcl's error strings end in the C source locations they passed through.
_LOCATIONS = re.compile(r',? at \S+\.c:\d+')


class RosArgsError(ConfigurationError):
    """The ``--ros-args`` of a command line are not valid; the message says why, in a line."""


def own_args(argv: list[str]) -> list[str]:
    """
    Return ``argv`` without its ROS arguments (``argv[0]`` kept), as ``remove_ros_args``.

    :raises RosArgsError: if rcl cannot parse them (a parameter file missing or not YAML).
    """
    try:
        return rclpy.utilities.remove_ros_args(argv)
    except RuntimeError as err:
        if type(err).__name__ == 'UnknownROSArgsError':
            # Its text is the Python list of what rcl did not know: name them instead.
            try:
                unknown = ' '.join(map(str, ast.literal_eval(str(err))))
            except (ValueError, SyntaxError, TypeError):
                unknown = str(err)
            raise RosArgsError(f'unknown --ros-args: {unknown}') from None
        text = _LOCATIONS.sub('', ' '.join(str(err).split()))
        raise RosArgsError(f'invalid --ros-args: {text}') from None


def own_args_or_exit(argv: list[str], prog: str) -> list[str]:
    """Return :func:`own_args`; on a :class:`RosArgsError`, say ``PROG: error: ...``, exit 2."""
    try:
        return own_args(argv)
    except RosArgsError as err:
        sys.stderr.write(f'{prog}: error: {err}\n')
        raise SystemExit(2) from None


def one_line(err: BaseException) -> str:
    """Return ``err``'s text in one line (rclpy's name errors add the name, a caret under it)."""
    return ' '.join(line.strip() for line in str(err).splitlines()
                    if line.strip().strip('^'))


def node_or_exit(make: Callable[[], N], prog: str,
                 refused: tuple[type[BaseException], ...] = ()) -> N:
    """
    Return ``make()``, the node; if it refuses its start parameters, say why and exit 2.

    :param refused: more exception types that mean a start parameter out of its domain.
    """
    try:
        return make()
    except REFUSED + refused as err:
        sys.stderr.write(f'{prog}: error: {one_line(err)}\n')
        raise SystemExit(2) from None
