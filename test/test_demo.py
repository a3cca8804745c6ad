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
``flapper demo`` end to end: sim and recorder processes, a stiffness change, the analysis.

The one run of the real simulator through DDS in the analysis tests: each segment's mean
thrust from the bag is checked against the core, once from the simulator's period means and
once from theta's zero crossings and the thrust samples.
"""

from __future__ import annotations

import json
import subprocess

from executables import executable
from flapper_ros.analysis.periods import analyze
from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import read_messages
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import steady_mean_thrust
import pytest

# /diagnostics (once a wall second) may have none in a run this short.
DATA_TOPICS = ('/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust', '/clock')


def test_demo_gives_the_paper_optimum_from_a_bag(ros_domain, ros_env, tmp_path):
    bag = tmp_path / 'bag'
    done = subprocess.run(
        [executable('flapper'), 'demo', '--periods', '6', '--output', str(bag), '--json',
         str(tmp_path / 'demo.json'), '--domain-id', str(ros_domain)],
        env=ros_env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "At the paper's optimum, b = 1 and K_g = 1.3, the bag gives F = 0.8538" in done.stdout
    segments = json.loads((tmp_path / 'demo.json').read_text())['segments']
    assert [s['parameters']['stiffness'] for s in segments] == pytest.approx([0.26, 0.52])
    for segment in segments:
        config = FlapperConfig(**{k: v for k, v in segment['parameters'].items()
                                  if k in FlapperConfig.__dataclass_fields__})
        core = steady_mean_thrust(config)
        # Each steady period is within settle_tol (1e-4) of the steady value, and the
        # simulator's period means, integrated over every 1 ms step, within 1e-6 of the core.
        assert segment['mean_thrust'] == pytest.approx(core, rel=1e-4 + 1e-6)
        assert segment['model_mean_thrust'] == pytest.approx(core, rel=1e-9)
        assert segment['settled'] and segment['periods'] >= 4
    # The bag starts at the first step, none missing: the sim held time at 0 until the
    # recorder was matched (the topics are volatile, nothing was replayed to it).
    metadata = read_metadata_yaml(bag)
    first_sequence = json.loads(metadata.custom_data['flapper_ros.first_sequence'])
    assert all(first_sequence[t] == 1 for t in DATA_TOPICS), first_sequence
    assert first_sequence.get('/diagnostics', 1) == 1, first_sequence
    assert set(json.loads(metadata.custom_data['flapper_ros.lost']).values()) == {0}
    first = next(read_messages(bag, ['/joint_states'])).message.header.stamp
    assert (first.sec, first.nanosec) == (0, 0)
    # From theta and the 100 Hz thrust samples alone: the trapezoid rule's 0.3 %.
    for segment in analyze(bag, periods='joint').segments:
        assert segment.mean_thrust == pytest.approx(segment.model_mean_thrust, rel=1e-2)
