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
The nodes' way out.

Stop signals ignored, Python's report of one that raced it dropped, an executor that leaves
its finalizer nothing to do, and a SIGINT that tears a node down in order.
"""

import subprocess
import sys

from flapper_ros.nodes.signals import executor_for
import pytest

# In a child: ignoring SIGINT sets the process-wide disposition, which pytest must keep.
CHILD = """
import signal
from flapper_ros.nodes.signals import ignore_stop_signals
ignore_stop_signals()
assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


class Unraisable:
    def __init__(self, text):
        self.text = text

    def __del__(self):  # what a finalizer raises is unraisable: it goes to the hook
        raise OSError(self.text)


Unraisable('Signal 2 ignored due to race condition')
Unraisable('some other failure')
ignore_stop_signals()  # again, as the nodes do after rclpy's shutdown: the hook stays one
Unraisable('Signal 15 ignored due to race condition')
"""


def test_stop_signals_are_ignored_and_only_their_race_report_is_dropped():
    done = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'ignored due to race condition' not in done.stderr
    assert 'some other failure' in done.stderr


def test_a_spun_executor_is_shut_down_so_its_finalizer_order_cannot_matter(rclpy_context):
    from rclpy.node import Node

    node = Node('signals_executor', context=rclpy_context)
    try:
        with executor_for(node) as executor:
            executor.spin_once(timeout_sec=0.0)
        # The cyclic collector may finalize the SIGINT guard condition before the executor
        # (a sim exiting on QUITTING printed the InvalidHandle traceback this caused).  Here
        # that order is forced: without the shutdown, the executor's __del__ raises.
        guard = executor._sigint_gc
        if guard is not None:
            guard.__del__()
        executor.__del__()
    finally:
        node.destroy_node()


# In a child: a node's main, sent a real SIGINT at the moment asked for, saying whether its
# context was still up when its node was destroyed (Node.destroy_node, after its subclass's).
SIGNAL_AT = """
import os
import signal
import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

destroy = Node.destroy_node


def destroy_node(self):
    print('context up when the node was destroyed:', rclpy.ok(context=self.context), flush=True)
    destroy(self)


def signal_at(cls, name, call):
    method = getattr(cls, name)
    calls = []

    def signalled(*args, **kwargs):
        calls.append(None)
        if len(calls) == call:
            os.kill(os.getpid(), signal.SIGINT)
        return method(*args, **kwargs)
    setattr(cls, name, signalled)


Node.destroy_node = destroy_node
"""
SIGINT_AT = SIGNAL_AT + """
signal_at({where})
from flapper_ros.nodes import {module}
sys.exit({module}.main({args!r}))
"""
# The executable as ros2 run starts it (flapper_ros.cli.main's function of that name), and
# what it leaves to the interpreter's exit.
EXECUTABLE_EXIT = SIGNAL_AT + """
import gc
signal_at(SingleThreadedExecutor, "spin_once", 20)
from flapper_ros.cli import main
from flapper_ros.nodes import signals
sys.argv = [{module!r}, *{args!r}]
status = getattr(main, {module!r})()
print('status', status, 'released', signals.rclpy_released(), 'frozen', gc.get_freeze_count() > 0)
"""
MOMENTS = {
    # As its base class starts: before any of its entities, timers and threads exist.
    'while the node is made': 'Node, "__init__", 1',
    'while it spins': 'SingleThreadedExecutor, "spin_once", 20',
}


@pytest.mark.parametrize('moment', MOMENTS)
@pytest.mark.parametrize('module, args', [('sim', []), ('drive_sine', []),
                                          ('view', ['--port', '0'])])
def test_a_sigint_destroys_the_node_before_its_context_is_shut_down(
        ros_env, module, args, moment):
    # rclpy's SIGINT handler shut the context down from its own thread the moment the signal
    # came, under a live node: a sim stopped while its node was made exited 1 with an
    # RCLError traceback (issue 25's fault run), and two sims stopped in CI crashed (-11).
    script = SIGINT_AT.format(module=module, args=args, where=MOMENTS[moment])
    child = subprocess.run([sys.executable, '-c', script], env=ros_env, capture_output=True,
                           text=True, timeout=120)
    assert child.returncode == 0, child.stderr
    assert 'Traceback' not in child.stderr
    assert 'context up when the node was destroyed: True' in child.stdout, child.stderr


@pytest.mark.parametrize('module, args', [('sim', []), ('recorder', ['-o', 'bag']),
                                          ('view', ['--port', '0'])])
def test_a_stopped_node_destroys_its_context_and_leaves_its_heap_to_the_exit(
        ros_env, tmp_path, module, args):
    # The interpreter's last collections walked numba's and scipy's objects: 0.8 of the 1.0 s
    # a stopped sim took to exit.  The heap is frozen for them only once the context is
    # destroyed, its DDS participant with it (a frozen handle in a cycle would keep it).
    child = subprocess.run([sys.executable, '-c', EXECUTABLE_EXIT.format(module=module,
                                                                         args=args)],
                           env=ros_env, cwd=tmp_path, capture_output=True, text=True,
                           timeout=120)
    assert child.returncode == 0, child.stderr
    assert 'status 0 released True frozen True' in child.stdout, child.stderr
    assert 'Traceback' not in child.stderr
