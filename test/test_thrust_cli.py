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
``flapper thrust`` as a user runs it: the installed command, its output and its errors.

The outputs checked against the core come from the installed command; the usage errors and
the comparison of ``--links 1`` with the rod's output run its ``main`` in this process (they
cannot hang, and a process each only added a second of imports).
"""

import contextlib
import io
import json
import subprocess

from executables import executable
from flapper_ros.cli import main
from flapper_ros.core import chain
from flapper_ros.core.parameters import MAX_LINKS
from flapper_ros.core.thrust import mean_thrust
import pytest

FLAPPER = executable('flapper')


def flapper(*args: str, process: bool = True) -> subprocess.CompletedProcess:
    """Run ``flapper thrust ARGS``: the installed command, or its ``main`` here."""
    if process:
        return subprocess.run([FLAPPER, 'thrust', *args], capture_output=True, text=True,
                              timeout=120)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main.main(['thrust', *args])
        except SystemExit as exited:  # argparse's usage errors
            status = exited.code
    return subprocess.CompletedProcess(['flapper', 'thrust', *args], status or 0,
                                       out.getvalue(), err.getvalue())


def test_json_has_one_object_per_k_with_the_core_numbers():
    result = flapper('--medium', 'granular', '-b', '1', '-K', '0.5', '1.3', '--json')
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)
    assert [row['K'] for row in rows] == [0.5, 1.3]
    for row in rows:
        state = mean_thrust('granular', 1.0, row['K'])
        assert row['b'] == 1.0
        assert row['mean_thrust'] == pytest.approx(state.mean_thrust, rel=1e-12)
        assert row['theta_amplitude'] == pytest.approx(state.theta_amplitude, rel=1e-12)
    assert rows[1]['mean_thrust'] == pytest.approx(0.854, abs=1e-3)


def test_table_has_a_row_per_k():
    result = flapper('--medium', 'viscous', '-b', '1', '-K', '0.1', '1', '10')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 4 and lines[0].split()[:3] == ['medium', 'b', 'K']
    assert float(lines[3].split()[3]) == pytest.approx(
        mean_thrust('viscous', 1.0, 10.0).mean_thrust, rel=1e-6)


def test_si_options_give_newtons():
    # 0.1 m rod, r = 5 mm, C_F = 2000 N/m^2: force scale 2 r C_F L = 2 N; kappa = 0.26 N m
    # is K_g = 1.3 and y0 = 0.1 m is b = 1.
    result = flapper('--length', '0.1', '--radius', '0.005', '--C-F', '2000', '--C-S', '3640',
                     '--amplitude', '0.1', '--stiffness', '0.26', '--json')
    assert result.returncode == 0, result.stderr
    (row,) = json.loads(result.stdout)
    assert row['b'] == pytest.approx(1.0) and row['K'] == pytest.approx(1.3)
    assert row['mean_thrust_newtons'] == pytest.approx(2.0 * row['mean_thrust'], rel=1e-12)


@pytest.mark.parametrize('args,message', [
    (['-b', '1', '-K', 'nan'], 'K must be finite and > 0, got nan'),
    (['-b', '1', '-K', '-3'], 'K must be finite and > 0'),
    (['-b', 'inf', '-K', '1'], 'b must be finite'),
    (['-K', '1'], 'give -b and -K'),
    (['--stiffness', '-1'], 'Parameter stiffness out of range Min: 0.0 (exclusive)'),
    (['--radius', '0.2', '--stiffness', '1'], 'radius must be < length'),
    # In range one by one, but C_par L^2 underflows: K_g would divide by zero.
    (['--C-F', '1e-320', '-b', '1', '-K', '1'], 'force scale of the granular model'),
    (['--medium', 'viscous', '--xi-perp', '1e-320', '-b', '1', '-K', '1'],
     'force scale of the viscous model'),
    # Valid, but no resolution the solver allows resolves the drive's travel: refused at
    # once, naming the limit (it used to be refused after trying every resolution).
    (['-b', '1e4', '-K', '1e-3'], 'needs more than 16384 steps a half period'),
])
def test_bad_input_is_one_line_and_nonzero(args, message):
    result = flapper(*args, process=False)
    assert result.returncode != 0
    assert message in result.stderr
    assert 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


# --- chains: --links N ---------------------------------------------------------------------

def test_links_1_is_todays_output_exactly():
    for args in (['-b', '1', '-K', '1.3', '0.5'], ['--medium', 'viscous', '-b', '1', '-K', '2']):
        for extra in ([], ['--json']):
            today = flapper(*args, *extra, process=False)
            assert today.returncode == 0, today.stderr
            assert flapper(*args, *extra, '--links', '1', process=False).stdout == today.stdout


@pytest.mark.parametrize('medium,links,k,profile', [
    ('granular', 2, 1.3, None), ('viscous', 3, 0.3, None), ('viscous', 3, 0.3, [2.0, 1.0, 0.5]),
])
def test_links_n_is_the_chain_core(medium, links, k, profile):
    args = ['--medium', medium, '-b', '1', '-K', str(k), '--links', str(links)]
    if profile is not None:
        args += ['--stiffness-profile', ','.join(map(str, profile))]
    result = flapper(*args, '--json')
    assert result.returncode == 0, result.stderr
    (row,) = json.loads(result.stdout)
    state = chain.chain_mean_thrust(chain.chain_model(medium, 1.0, k, links, profile))
    assert row['mean_thrust'] == state.mean_thrust and row['error_estimate'] == state.error
    assert row['orbit_start'] == list(state.orbit_start)
    assert row['links'] == links and row['stiffness_profile'] == (profile or [1.0] * links)
    assert row['sperm_number'] == pytest.approx(k ** (-0.25 if medium == 'viscous' else -1 / 3))
    table = flapper(*args).stdout.splitlines()
    assert table[0].split() == ['medium', 'links', 'b', 'K', 'Sp', 'F']
    assert float(table[1].split()[-1]) == pytest.approx(state.mean_thrust, abs=1e-8)


@pytest.mark.parametrize('args,message', [
    (['--links', '0'], f'links must be an integer in [1, {MAX_LINKS}], got 0'),
    (['--links', str(MAX_LINKS + 1)],
     f'links must be an integer in [1, {MAX_LINKS}], got {MAX_LINKS + 1}'),
    (['--links', '3', '--stiffness-profile', '1,1'], 'stiffness_profile needs 3 values, got 2'),
    (['--links', '2', '--stiffness-profile', '1,-1'], 'stiffness_profile must be finite and > 0'),
    (['--links', '2', '--stiffness-profile', '0,1'], 'spring 0 may be 0 in a viscous fluid'),
    (['--links', '2', '--waveform', 'triangle'], 'a chain (--links > 1) has the sine drive only'),
])
def test_bad_chains_are_one_line_usage_errors(args, message):
    result = flapper('-b', '1', '-K', '1', *args, process=False)
    assert result.returncode == 2
    assert result.stderr == f'flapper thrust: error: {result.stderr.split(": error: ")[1]}'
    assert message in result.stderr and len(result.stderr.splitlines()) == 1
