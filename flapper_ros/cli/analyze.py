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
``flapper analyze BAG`` (and ``ros2 run flapper_ros analyze BAG``): the thrust of a recorded run.

Prints a table of the segments on stdout; ``--csv`` and ``--json`` write those segments as
CSV or JSON (to stdout with no file name, instead of the table), ``--plot DIR`` the figures as
PNG (with ``convergence.png`` when the segments differ in stiffness alone, as in an
``optimizer`` run: see :mod:`flapper_ros.analysis.convergence`) and ``--report FILE`` an HTML
page.  Every output is made in memory first and each file
is written to a temporary name and renamed, so a bad bag writes nothing and no file is ever
left half written.  Only the topics the table needs are read (through the MCAP index, so a
long bag takes seconds); the figures also read the full-rate topics.  Every chunk's CRC is
checked: a corrupt bag is refused, naming the file and the time span of the bad chunk, unless
``--skip-bad-chunks`` is given.  What the analysis finds suspect is printed as warnings (and
is in the table and the JSON).  A bag that spans a restart of the simulator is analysed run
by run, and the table says it holds several (see :mod:`flapper_ros.analysis.runs`).  Exit
status: 0, or 1 if the bag cannot be analysed (the
reason on stderr), 2 for bad arguments.

``--live`` analyses topics as they are published (by the simulator, or by ``flapper
replay``): the recorder takes them into a bag until SIGINT (Ctrl-C) or ``--duration``
seconds, and that bag is then analysed like any other; ``--keep DIR`` keeps it.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import shutil
import signal
import sys
import tempfile
import time

from flapper_ros.analysis.errors import AnalysisError
from flapper_ros.analysis.periods import analyze, SETTLE_TOL
from flapper_ros.analysis.results import Analysis, MIN_PERIODS
from flapper_ros.analysis.topics import bag_topics, find_topics, JOINT, NODE, PERIOD_SOURCES
from flapper_ros.cli.exits import literal_double_dash, run_command
from flapper_ros.system.children import start_child
from flapper_ros.system.files import (check_output, make_output_directory, STDOUT,
                                      write_output)
from tqdm import tqdm


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='flapper analyze',
        description='Period-averaged thrust of a recorded run, per segment of constant '
                    'parameters, against the model.')
    p.add_argument('bag', nargs='?', help='bag directory or .mcap file')
    p.add_argument('--live', action='store_true',
                   help='record the topics being published now, then analyse them')
    p.add_argument('--duration', type=float, metavar='S',
                   help='with --live: stop after S wall seconds (default: at Ctrl-C)')
    p.add_argument('--keep', metavar='DIR',
                   help='with --live: keep the recording as the bag DIR (must not exist)')
    p.add_argument('--csv', nargs='?', const=STDOUT, metavar='FILE',
                   help='write the segments as CSV (stdout if no FILE)')
    p.add_argument('--json', nargs='?', const=STDOUT, metavar='FILE',
                   help='write the segments as JSON (stdout if no FILE)')
    p.add_argument('--plot', metavar='DIR',
                   help='write PNG figures into DIR (convergence.png too for a stiffness '
                        'search)')
    p.add_argument('--report', metavar='FILE', help='write an HTML report')
    p.add_argument('--node', default=NODE, help=f'simulator node name (default {NODE})')
    p.add_argument('--joint', default=JOINT, help=f'joint whose position is theta '
                   f'(default {JOINT})')
    p.add_argument('--periods', choices=PERIOD_SOURCES, default='auto',
                   help="where periods come from: the simulator's mean_thrust stamps, theta's "
                   'zero crossings (joint), or the first available (auto, default)')
    p.add_argument('--settle-tol', type=float, default=SETTLE_TOL, metavar='REL',
                   help=f'transient criterion: relative tolerance (default {SETTLE_TOL:g})')
    p.add_argument('--min-periods', type=int, default=MIN_PERIODS, metavar='N',
                   help=f'steady periods a segment needs (default {MIN_PERIODS})')
    p.add_argument('--skip-bad-chunks', action='store_true',
                   help='analyse a bag with corrupt chunks (a failed CRC) without them, and '
                        'say how many messages that cost (default: refuse it)')
    return p


def outputs(analysis: Analysis, *, csv: str | None = None, json: str | None = None,
            plot: str | None = None, report: str | None = None) -> dict[Path, bytes]:
    """
    Render the files asked for, in memory: ``{path: content}``.

    :param csv: CSV file name (:data:`STDOUT` or None: no file).
    :param json: JSON file name (likewise).
    :param plot: directory for the PNG figures.
    :param report: HTML report file name.
    """
    files: dict[Path, bytes] = {}
    for name, render in ((csv, analysis.to_csv), (json, analysis.to_json)):
        if name and name != STDOUT:
            files[Path(name)] = render().encode()
    if plot or report:
        # matplotlib only when figures are asked for
        from flapper_ros.analysis import report as figures

        pngs = figures.figures(analysis)
        if plot:
            files.update({Path(plot) / name: data for name, data in pngs.items()})
        if report:
            files[Path(report)] = figures.html_report(analysis, pngs).encode()
    return files


def check_outputs(*, csv: str | None = None, json: str | None = None,
                  plot: str | None = None, report: str | None = None,
                  bag: str | None = None) -> None:
    """
    Check, before any work, that every output asked for can be made where it is asked.

    :param bag: a bag directory to create (``--keep``, ``--output``): its parent must exist.
    :raises OSError: naming the output and its missing (or not a) directory.
    """
    for name in (csv, json, report, bag):
        if name:
            check_output(name)
    if plot:
        check_output(plot, directory=True)


def write_files(files: dict[Path, bytes], prog: str, *, plot: str | None = None) -> bool:
    """
    Write every file atomically; False (with the reason on stderr) if one cannot be.

    :param plot: the figures' directory, made here if missing (its parent must exist).
    """
    try:
        if plot and any(path.parent == Path(plot) for path in files):
            make_output_directory(plot)
        for path, data in files.items():
            write_output(path, data)
    except OSError as err:
        sys.stderr.write(f'{prog}: error: cannot write {err.filename}: {err.strerror}\n')
        return False
    for path in files:
        sys.stderr.write(f'wrote {path}\n')
    return True


def record_live(bag: Path, node: str, duration: float | None) -> None:
    """
    Record the simulator's topics into ``bag`` until SIGINT, SIGTERM or ``duration``.

    The recorder runs in a session of its own, so that a Ctrl-C reaches it once, from here,
    after this process has decided to stop; and it ends with this process (SIGINT, which
    finalizes the bag), however this process ends.

    :raises AnalysisError: if the recorder fails.
    """
    command = [sys.executable, '-m', 'flapper_ros.nodes.recorder', '-o', str(bag),
               '--snapshot-node', '/' + node.strip('/')]
    recorder = start_child(command)
    # While recording, the first SIGINT or SIGTERM means "stop and analyse", not "quit".
    previous = {signum: signal.signal(signum, signal.default_int_handler)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    sys.stderr.write('recording; Ctrl-C to stop and analyse\n' if duration is None else
                     f'recording for {duration:g} s\n')
    try:
        deadline = None if duration is None else time.monotonic() + duration
        while recorder.poll() is None and (deadline is None or time.monotonic() < deadline):
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if recorder.poll() is None:
            recorder.send_signal(signal.SIGINT)
        code = recorder.wait()
    if code != 0:
        raise AnalysisError(f'the recorder stopped with exit status {code}')


def main(argv: list[str] | None = None) -> int:
    literal_double_dash()  # run as the `analyze` executable too, not only by cli.main
    args = parser().parse_args(argv)
    if args.csv == STDOUT and args.json == STDOUT:
        parser().error('--csv and --json cannot both go to stdout; give one a FILE')
    if args.live == (args.bag is not None):
        parser().error('give a BAG, or --live to record one now')
    if not args.live and (args.duration is not None or args.keep):
        parser().error('--duration and --keep go with --live')
    if args.duration is not None and not args.duration > 0.0:
        parser().error(f'--duration must be > 0, got {args.duration!r}')
    if args.keep and Path(args.keep).exists():
        parser().error(f'--keep {args.keep}: it exists; give a new directory')
    return run_command('flapper analyze', lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    # A missing output directory is found now, not after the bag has been read.
    check_outputs(csv=args.csv, json=args.json, plot=args.plot, report=args.report,
                  bag=args.keep)
    work = None
    try:
        if args.live:
            work = Path(tempfile.mkdtemp(prefix='flapper_live_'))
            args.bag = str(Path(args.keep) if args.keep else work / 'live')
            record_live(Path(args.bag), args.node, args.duration)
        return _analyze(args)
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)


def _analyze(args: argparse.Namespace) -> int:
    # The full-rate topics only for the figures (or where the periods need them).
    samples = True if (args.plot or args.report) else None
    try:
        summary = bag_topics(args.bag)
        topics = find_topics({t: k for t, (k, _) in summary.items()}, args.node,
                             periods=args.periods)
        if topics.parameters is not None and not summary[topics.parameters][1]:
            topics = dataclasses.replace(topics, parameters=None)
        total = sum(summary[t][1] for t in topics.wanted(samples or topics.needs_samples()))
        with tqdm(total=total, unit='msg', desc='reading', file=sys.stderr, disable=None,
                  leave=False) as bar:
            def progress(read: int) -> None:
                bar.update(read - bar.n)

            analysis = analyze(args.bag, node=args.node, joint=args.joint,
                               periods=args.periods, settle_tol=args.settle_tol,
                               min_periods=args.min_periods, samples=samples,
                               skip_bad_chunks=args.skip_bad_chunks, progress=progress)
    except (AnalysisError, ValueError) as err:
        sys.stderr.write(f'flapper analyze: error: {err}\n')
        return 1
    for warning in analysis.warnings:
        sys.stderr.write(f'flapper analyze: warning: {warning}\n')
    stdout = analysis.table()
    if args.csv == STDOUT:
        stdout = analysis.to_csv()
    elif args.json == STDOUT:
        stdout = analysis.to_json()
    files = outputs(analysis, csv=args.csv, json=args.json, plot=args.plot, report=args.report)
    if not write_files(files, 'flapper analyze', plot=args.plot):
        return 1
    sys.stdout.write(stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
