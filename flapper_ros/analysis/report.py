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
Figures and an HTML page of an analysis, drawn with matplotlib's Agg backend only.

:func:`figures` renders, as PNG bytes, an overview of the whole run (theta's range, the
instantaneous thrust's range and the mean thrust per period against the model) and one figure
per segment (theta and the thrust over its last periods, and its period means against the
model), and ``convergence.png`` when the bag is a stiffness search (an ``optimizer`` run; see
:mod:`flapper_ros.analysis.convergence` for when): the stiffness and the measured mean thrust
of each segment against time, and those means on the model's ``F(K)`` with its maximum.
:func:`html_report` puts the table and those figures in one self-contained page.
Figures are made as ``Figure`` objects, never through pyplot, so no GUI backend is loaded
(PNGs go through Agg); nothing here writes files.
"""

from __future__ import annotations

import base64
import html
import io
import math

from flapper_ros.analysis.convergence import Convergence, convergence
from flapper_ros.analysis.results import Analysis, Segment
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullFormatter
import numpy as np

DPI = 110
STEADY, TRANSIENT, MODEL, THETA, BAND = '#1f5fa8', '#909090', '#d62728', '#2a7f3f', '#7fb2d9'
THRUST_LABEL = 'thrust $-F_x$ [N]'
TIME_LABEL = 'time $t$ [s] (message stamps)'
# The convergence panel cuts a first or last stretch longer than this many median segments.
CUT_FACTOR = 3.0
# Points of panel (b) nearer than this fraction of its width and height share a label.
NEAR = 0.05


def _legend(ax) -> None:
    # Outside the axes, on the right: a legend inside would hide the data it explains.
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              fontsize='small')


def figures(analysis: Analysis) -> dict[str, bytes]:
    """
    Return ``{file name: PNG bytes}``.

    ``overview.png``, ``segment_N.png`` per segment, and ``convergence.png`` if the bag is a
    stiffness search.
    """
    pngs = {'overview.png': _png(_overview(analysis))}
    for segment in analysis.segments:
        pngs[f'segment_{segment.index}.png'] = _png(segment_figure(analysis, segment))
    search = convergence(analysis)
    if search is not None:
        pngs['convergence.png'] = _png(convergence_figure(search))
    return pngs


def _png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format='png', dpi=DPI)
    return buffer.getvalue()


def _describe(segment: Segment) -> str:
    config = segment.config
    if config is None:
        return f'segment {segment.index}: parameters unknown'
    return (f'segment {segment.index}: b = {config.b:.3g}, {segment.k_name} = {config.K:.3g} '
            f'({config.medium}, {config.frequency:g} Hz)')


def _times(analysis: Analysis, values: list[float], shift: float = 0.0) -> np.ndarray:
    return np.asarray(values, dtype=float) + analysis.time_origin + shift


def _shifts(analysis: Analysis) -> dict[int, float]:
    """
    Return how far the overview moves each run's times [s]: one run after another.

    Each run of the simulator has its own clock from 0; the overview puts the next run
    where the last one ended, so that their periods do not lie over one another.
    """
    shifts, end = {}, 0.0
    for run in analysis.runs:
        shifts[run.index] = end - (run.t_start or 0.0) if run.index else 0.0
        if run.t_end is not None:
            end = run.t_end + shifts[run.index]
    return shifts


def _overview(analysis: Analysis) -> Figure:
    periods = analysis.periods
    has_thrust = any(math.isfinite(p.thrust_min) for p in periods)
    has_theta = any(math.isfinite(p.theta_min) for p in periods)
    rows = 1 + has_thrust + has_theta
    figure = Figure(figsize=(10.0, 2.6 * rows + 0.8), layout='constrained')
    axes = list(figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0])
    runs = f', {len(analysis.runs)} runs' if analysis.several_runs else ''
    figure.suptitle(f'Whole run: {len(analysis.segments)} segment(s), {len(periods)} '
                    f'periods{runs}')
    shifts = _shifts(analysis)
    # Each run's periods follow one another; runs are drawn apart (see _shifts).
    by_run = [[p for s in analysis.segments if s.run == run.index for p in s.periods]
              for run in analysis.runs]

    def stairs(ax, value, color, label, **style):
        for run, own in zip(analysis.runs, by_run):
            if not own:
                continue
            edges = _times(analysis, [p.start for p in own] + [own[-1].end], shifts[run.index])
            values = np.asarray([value(p) for p in own], dtype=float)
            values[~np.isfinite(values)] = np.nan  # a period with no sample of this signal
            ax.stairs(values, edges, baseline=None, color=color, label=label, **style)
            label = None

    ax_iter = iter(axes)
    if has_theta:
        ax = next(ax_iter)
        stairs(ax, lambda p: p.theta_max, THETA, r'largest $\theta$ in the period')
        stairs(ax, lambda p: p.theta_min, THETA, r'smallest $\theta$ in the period',
               linestyle='--')
        ax.axhline(0.0, color='k', linewidth=0.5)
        ax.set_ylabel(r'hinge angle $\theta$ [rad]')
        _legend(ax)
    if has_thrust:
        ax = next(ax_iter)
        stairs(ax, lambda p: p.thrust_max, BAND, 'largest thrust in the period')
        stairs(ax, lambda p: p.mean_thrust, STEADY, 'mean thrust of the period',
               linewidth=1.5)
        stairs(ax, lambda p: p.thrust_min, BAND, 'smallest thrust in the period',
               linestyle='--')
        ax.axhline(0.0, color='k', linewidth=0.5)
        ax.set_ylabel(THRUST_LABEL)
        _legend(ax)
    ax = next(ax_iter)
    for segment in analysis.segments:
        _period_means(analysis, ax, segment, label=segment.index == 0,
                      shift=shifts[segment.run])
    previous = analysis.segments[0]
    for segment in analysis.segments[1:]:
        start = segment.t_start + analysis.time_origin + shifts[segment.run]
        restart = segment.run != previous.run
        previous = segment
        for a in axes:
            a.axvline(start, color='k', linestyle='-' if restart else ':',
                      linewidth=1.2 if restart else 0.8)
        change = ', '.join(f'{k} = {v:g}' if isinstance(v, float) else f'{k} = {v}'
                           for k, v in segment.changed.items())
        if restart:
            change = f'run {segment.run}' + (f': {change}' if change else '')
        ax.annotate(change, (start, 1.0),
                    xycoords=('data', 'axes fraction'), xytext=(3, -3),
                    textcoords='offset points', va='top', fontsize='small')
    ax.set_ylabel('mean thrust per period [N]')
    ax.set_xlabel(TIME_LABEL + ('; each run from where the last ended'
                                if analysis.several_runs else ''))
    ax.ticklabel_format(axis='y', useOffset=False)
    _legend(ax)
    return figure


def _period_means(analysis: Analysis, ax, segment: Segment, *, label: bool = True,
                  shift: float = 0.0) -> None:
    """Plot a segment's period means (steady and transient) and the model's ``F``."""
    steady, transient = segment.steady, segment.periods[:segment.transient]
    ax.plot(_times(analysis, [p.end for p in transient], shift),
            [p.mean_thrust for p in transient],
            'o', markerfacecolor='none', color=TRANSIENT, markersize=4,
            label='transient period (dropped)' if label else None)
    ax.plot(_times(analysis, [p.end for p in steady], shift), [p.mean_thrust for p in steady],
            'o', color=STEADY, markersize=3.5, label='steady period' if label else None)
    span = _times(analysis, [segment.t_start, segment.t_end], shift)
    if segment.mean_thrust is not None and segment.mean_thrust_std is not None:
        ax.fill_between(span, segment.mean_thrust - segment.mean_thrust_std,
                        segment.mean_thrust + segment.mean_thrust_std, color=STEADY,
                        alpha=0.15, linewidth=0,
                        label='steady mean ± 1 std' if label else None)
    if segment.model_mean_thrust is not None:
        ax.plot(span, [segment.model_mean_thrust] * 2, '--', color=MODEL, linewidth=1.5,
                label='model (periodic steady state)' if label else None)


def _periods_shown(segment: Segment) -> int:
    """Return how many of the segment's whole periods its detail trace covers."""
    t = segment.theta.t if segment.theta is not None else np.array([])
    if len(t) < 2:
        return 0
    eps = 1e-9 * max(1.0, abs(float(t[-1])))
    return sum(p.start >= t[0] - eps and p.end <= t[-1] + eps for p in segment.periods)


def segment_figure(analysis: Analysis, segment: Segment) -> Figure:
    has_theta = segment.theta is not None and len(segment.theta.t) > 1
    has_thrust = segment.thrust is not None and len(segment.thrust.t) > 1
    rows = 1 + has_theta + has_thrust
    figure = Figure(figsize=(10.0, 2.6 * rows + 0.8), layout='constrained')
    axes = list(figure.subplots(rows, 1, squeeze=False)[:, 0])
    if has_theta and has_thrust:
        axes[1].sharex(axes[0])
    mean, model = segment.mean_thrust, segment.model_mean_thrust
    summary = _describe(segment)
    if analysis.several_runs:
        summary += f', of run {segment.run} (its own clock)'
    if mean is not None:
        summary += f'\nmean thrust {mean:.5g} N from the bag'
        if model is not None:
            summary += f', {model:.5g} N from the model ({100 * (mean / model - 1):+.2g} %)'
    figure.suptitle(summary)
    ax_iter = iter(axes)
    if has_theta and segment.theta is not None:
        ax = next(ax_iter)
        ax.plot(segment.theta.t + analysis.time_origin, segment.theta.value, color=THETA,
                linewidth=1.2, label=r'$\theta(t)$')
        ax.axhline(0.0, color='k', linewidth=0.5)
        ax.set_ylabel(r'hinge angle $\theta$ [rad]')
        ax.set_xlabel(TIME_LABEL)
        ax.set_title(f'the last {_periods_shown(segment)} periods of the segment',
                     fontsize='medium')
        _legend(ax)
    if has_thrust and segment.thrust is not None:
        ax = next(ax_iter)
        ax.plot(segment.thrust.t + analysis.time_origin, segment.thrust.value, color=STEADY,
                linewidth=1.0, label='instantaneous thrust')
        if mean is not None:
            # Wide and pale, so that the model's dashed line stays visible on top of it.
            ax.axhline(mean, color=STEADY, linestyle='-', linewidth=4.0, alpha=0.3,
                       label='steady mean (bag)')
        if model is not None:
            ax.axhline(model, color=MODEL, linestyle='--', linewidth=1.2,
                       label='model mean')
        ax.axhline(0.0, color='k', linewidth=0.5)
        ax.set_ylabel(THRUST_LABEL)
        ax.set_xlabel(TIME_LABEL)
        _legend(ax)
    ax = next(ax_iter)
    _period_means(analysis, ax, segment)
    ax.set_title(f'mean thrust per period ({len(segment.steady)} steady, '
                 f'{segment.transient} dropped)', fontsize='medium')
    ax.set_ylabel('mean thrust per period [N]')
    ax.set_xlabel('end of the period, ' + TIME_LABEL)
    # Plain tick labels: an offset ("1e-5 + 1.7076") is easy to misread.
    ax.ticklabel_format(axis='y', useOffset=False)
    _legend(ax)
    return figure


def _view(search: Convergence) -> tuple[float, float, list[tuple[float, str]]]:
    """
    Return the time span of the convergence panel, and notes for the ends it cuts.

    The stretches before the first change and after the last one can be far longer than a
    probe (the target ran before the search began, the recording after it ended): one that
    is over :data:`CUT_FACTOR` times the median segment's duration is cut to that, so that
    the probes keep the width of the panel, and a note at that end says where it goes on.
    """
    starts, ends = search.t_start, search.t_end
    longest = CUT_FACTOR * float(np.median(ends - starts))
    lo, hi = float(starts[0]), float(ends[-1])
    notes = []
    if starts[1] - lo > longest:
        lo = float(starts[1]) - longest
        notes.append((lo, f'\u2190 from {starts[0]:.4g} s'))
    if hi - starts[-1] > longest:
        hi = float(starts[-1]) + longest
        notes.append((hi, f'to {ends[-1]:.4g} s \u2192'))
    return lo, hi, notes


def label_groups(stiffness: np.ndarray, thrust: np.ndarray) -> list[list[int]]:
    """
    Group the segments whose points would overlap in panel (b); return their indices.

    Points are near when they lie within :data:`NEAR` of the panel's width and height of
    each other (log stiffness, linear thrust): one label names them all.
    """
    finite = [i for i in range(len(stiffness)) if math.isfinite(thrust[i])]
    if not finite:
        return []
    x = np.log(stiffness[finite])
    y = np.asarray(thrust)[finite]
    x = (x - x.min()) / max(float(np.ptp(x)), 1e-12)
    y = (y - y.min()) / max(float(np.ptp(y)), 1e-12)
    groups: list[list[int]] = []
    centres: list[tuple[float, float]] = []
    for j, index in enumerate(finite):
        for group, (cx, cy) in zip(groups, centres):
            if abs(x[j] - cx) < NEAR and abs(y[j] - cy) < NEAR:
                group.append(index)
                break
        else:
            groups.append([index])
            centres.append((float(x[j]), float(y[j])))
    return groups


def index_ranges(indices: list[int]) -> str:
    """Return ``[1, 3, 4, 5]`` as ``1, 3-5``."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ', '.join(str(r[0]) if len(r) == 1 else f'{r[0]}\u2013{r[-1]}' for r in runs)


def convergence_figure(search: Convergence) -> Figure:
    """
    Draw a stiffness search in two panels, from the numbers of ``search`` alone.

    (a) Each segment's stiffness and measured mean thrust against time; (b) those means on
    the model's ``F(K)``, with the model's maximum.
    """
    figure = Figure(figsize=(10.0, 8.8), layout='constrained')
    top, bottom = figure.subplots(2, 1)
    config, scale = search.config, search.torque_scale
    k_name = '$' + search.k_name + '$'
    figure.suptitle(f'Stiffness search: {len(search.stiffness)} segments; b = {config.b:.3g}, '
                    f'{config.medium}, {config.waveform} drive, {config.frequency:g} Hz')
    best = search.best
    optimum = search.optimum

    # (a) against time: the stiffness (log, left) and the measured mean thrust (right).
    edges = np.append(search.t_start, search.t_end[-1])
    top.stairs(search.stiffness, edges, baseline=None, color=THETA, linewidth=1.8,
               label='stiffness in force (the probe)')
    if optimum is not None:
        top.axhline(optimum[0], color=MODEL, linestyle='--', linewidth=1.0,
                    label=f"model's optimum, {optimum[0]:.4g} N·m/rad")
    for start in search.t_start[1:]:
        top.axvline(start, color='k', linestyle=':', linewidth=0.6)
    top.set_yscale('log')
    top.set_ylabel('stiffness [N·m/rad] (log scale)', color=THETA)
    top.set_xlabel('simulated time $t$ [s] (segment starts: the parameter changes)')
    lo, hi, cuts = _view(search)
    top.set_xlim(lo, hi)
    for t, note in cuts:
        top.annotate(note, (t, 0.0), xycoords=('data', 'axes fraction'), xytext=(0, 3),
                     textcoords='offset points', fontsize='x-small',
                     ha='left' if t == lo else 'right', va='bottom')
    top.set_title('(a) probes and the thrust measured at each', fontsize='medium')
    thrust = top.twinx()
    middle = 0.5 * (search.t_start + search.t_end)
    thrust.hlines(search.mean_thrust, search.t_start, search.t_end, color=STEADY,
                  linewidth=2.5)
    thrust.plot(middle, search.mean_thrust, 'o', color=STEADY, markersize=4,
                label='measured mean thrust of the segment (steady periods)')
    if best is not None:
        thrust.plot(middle[best], search.mean_thrust[best], '*', color='gold',
                    markeredgecolor='k', markersize=15, linestyle='none',
                    label=f'best measured: {search.stiffness[best]:.4g} N·m/rad, '
                          f'{search.mean_thrust[best]:.5g} N')
    thrust.set_ylabel('mean thrust $-F_x$ [N]', color=STEADY)
    thrust.margins(y=0.12)  # the best segment's star clear of the frame
    thrust.ticklabel_format(axis='y', useOffset=False)
    _log_ticks(top.yaxis, search.stiffness)
    handles = [h for ax in (top, thrust) for h in ax.get_legend_handles_labels()[0]]
    _legend_below(top, handles)

    # (b) against the stiffness: the model's curve, the measured means, the optimum.
    bottom.plot(search.curve_stiffness, search.curve_thrust, '-', color=MODEL, linewidth=1.5,
                label=f'model: steady mean thrust F({k_name})')
    bottom.plot(search.stiffness, search.mean_thrust, 'o', color=STEADY, markersize=5,
                label='measured segment means (numbered in time order)')
    # One label for the segments whose points overlap, a probe of the value in force
    # (which comes back through the search's logarithm) among them.
    # A group's label is centred above the group (the best one's star among them), on a
    # pale box so that the optimum's dashed line does not run through it.
    for indices in label_groups(search.stiffness, search.mean_thrust):
        group = np.asarray(indices)
        where = (float(np.exp(np.mean(np.log(search.stiffness[group])))),
                 float(np.max(search.mean_thrust[group])))
        bottom.annotate(index_ranges(indices), where,
                        xytext=(7, 5) if len(indices) == 1 else (0, 14),
                        textcoords='offset points', fontsize='x-small',
                        ha='left' if len(indices) == 1 else 'center', color=STEADY, zorder=5,
                        bbox={'boxstyle': 'round,pad=0.15', 'facecolor': 'white',
                              'edgecolor': 'none', 'alpha': 0.8})
    if best is not None:
        bottom.plot(search.stiffness[best], search.mean_thrust[best], '*', color='gold',
                    markeredgecolor='k', markersize=15, linestyle='none', label='best measured')
    if optimum is not None:
        bottom.axvline(optimum[0], color=MODEL, linestyle='--', linewidth=1.0)
        bottom.plot(*optimum, 'D', color=MODEL, markersize=7, linestyle='none',
                    label=f"model's optimum: {k_name} = {optimum[0] / scale:.4g}, "
                          f'F = {optimum[1]:.5g} N')
    bottom.margins(y=0.18)  # room above the peak for its label
    bottom.set_xscale('log')
    _log_ticks(bottom.xaxis, search.curve_stiffness)
    bottom.set_xlabel('stiffness [N·m/rad] (log scale)')
    bottom.set_ylabel('mean thrust $-F_x$ [N]')
    bottom.ticklabel_format(axis='y', useOffset=False)
    dimensionless = bottom.secondary_xaxis('top', functions=(lambda k: k / scale,
                                                             lambda x: x * scale))
    _log_ticks(dimensionless.xaxis, search.curve_stiffness / scale)
    dimensionless.set_xlabel(f'{k_name} = stiffness / {scale:.4g} N·m/rad')
    bottom.set_title("(b) the measured means on the model's curve" + (
        '' if optimum is not None else ' (its maximum lies outside this span)'),
        fontsize='medium')
    _legend_below(bottom, bottom.get_legend_handles_labels()[0])
    return figure


def _log_ticks(axis, values: np.ndarray) -> None:
    """Label a log axis at 1, 2 and 5 times the powers of ten (finer over a short span)."""
    low, high = float(np.nanmin(values)), float(np.nanmax(values))
    decades = range(math.floor(math.log10(low)) - 1, math.ceil(math.log10(high)) + 1)
    for mantissas in ((1, 2, 5), (1, 1.5, 2, 3, 5, 7), (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8),
                      tuple(np.arange(1.0, 10.0, 0.1))):
        ticks = [m * 10.0 ** e for e in decades for m in mantissas]
        if sum(low / 1.05 <= t <= high * 1.05 for t in ticks) >= 3:
            break
    inside = [t for t in ticks if low / 1.5 <= t <= high * 1.5]
    axis.set_major_locator(FixedLocator(inside))
    axis.set_major_formatter(FormatStrFormatter('%g'))
    axis.set_minor_formatter(NullFormatter())


def _legend_below(ax, handles) -> None:
    # Below the axes: panels with and without a second y axis keep the same width.
    ax.legend(handles=handles, loc='upper center', bbox_to_anchor=(0.5, -0.14), ncol=2,
              fontsize='small')


def html_report(analysis: Analysis, pngs: dict[str, bytes]) -> str:
    """Return a self-contained HTML page: the sources, the segment table and the figures."""
    esc = html.escape
    rows = []
    for s in analysis.segments:
        d = s.to_dict(analysis.time_origin)

        def num(value, spec='.6g'):
            return '&ndash;' if value is None else format(value, spec)

        rows.append(
            '<tr>' + ''.join(f'<td>{cell}</td>' for cell in (
                *((s.run,) if analysis.several_runs else ()), s.index,
                f'{num(d["t_start"], ".3f")} &ndash; {num(d["t_end"], ".3f")}',
                f'{d["periods"]} / {len(s.periods)}', num(d['b'], '.4g'),
                f'{esc(s.k_name)} = {num(d["K"], ".4g")}', num(d['mean_thrust']),
                num(d['mean_thrust_std'], '.2e'), num(d['model_mean_thrust']),
                num(None if d['relative_difference'] is None
                    else 100 * d['relative_difference'], '+.2g'),
                'yes' if d['settled'] else 'no',
                esc(', '.join(f'{k} = {v}' for k, v in s.changed.items())))) + '</tr>')
    images = ''.join(
        f'<figure><img alt="{esc(name)}" src="data:image/png;base64,'
        f'{base64.b64encode(data).decode()}"><figcaption>{esc(name)}</figcaption></figure>'
        for name, data in pngs.items())
    header = ''.join(f'<th>{h}</th>' for h in (
        *(('run',) if analysis.several_runs else ()), 'segment', 't [s]',
        'periods (steady / all)', 'b', 'K', 'mean thrust [N]', 'std [N]', 'model [N]',
        'difference [%]', 'settled', 'change at start'))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>Thrust analysis of {esc(analysis.bag)}</title>
<style>
body {{ font-family: sans-serif; max-width: 1100px; margin: 2em auto; }}
table {{ border-collapse: collapse; }}
td, th {{ border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }}
img {{ max-width: 100%; }}
</style></head><body>
<h1>Thrust analysis</h1>
<p>Bag: <code>{esc(analysis.bag)}</code></p>
<ul>
<li>Periods from {esc(analysis.period_source)}.</li>
<li>Mean thrust from {esc(analysis.thrust_source)}; thrust is the propulsive force
<i>F</i> = &minus;&lang;force.x&rang; in newtons.</li>
<li>Parameters: {esc(analysis.parameters_source)}.</li>
<li>Transient criterion: {esc(analysis.criterion)}.</li>
{''.join(f'<li>{esc(line.strip())}</li>' for line in analysis.run_lines())}
</ul>
<table><tr>{header}</tr>
{''.join(rows)}
</table>
{images}
</body></html>
"""
