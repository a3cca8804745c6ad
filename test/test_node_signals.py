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
its finalizer nothing to do, and an error of a context just shut down taken as the stop.
"""

import subprocess
import sys

from flapper_ros.nodes.signals import executor_for, stopped_cleanly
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


def test_spin_once_on_a_context_just_shut_down_is_a_clean_stop(rclpy_context):
    # rclpy's SIGINT handler shuts the context down at any moment: the view's loop called
    # spin_once just after rclpy.ok() had said yes, whose timer could not be made on the dead
    # context (RCLError), and the view printed the traceback and exited 1 (issue 25's runs).
    from rclpy.node import Node

    node = Node('signals_spin_once', context=rclpy_context)
    with executor_for(node) as executor:
        with pytest.raises(RuntimeError, match='a fault'):
            with stopped_cleanly(rclpy_context):  # rclpy is up: a fault is not a stop
                raise RuntimeError('a fault while rclpy is up')
        rclpy_context.try_shutdown()
        with pytest.raises(Exception, match='context is not valid'):
            executor.spin_once(timeout_sec=0.1)  # what the view met
        with stopped_cleanly(rclpy_context):
            executor.spin_once(timeout_sec=0.1)
