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
The Foxglove layout drawn on a recorded bag, with matplotlib: a picture of what the app shows.

``python -m flapper_ros.live.snapshot BAG OUT.png [--layout foxglove/flapper.json]`` lays the
layout's panels out as its split tree does and fills each from the bag, at the bag's end:

- 3D: the last ``MarkerArray`` of each topic shown (line strips and arrows, seen from +z in
  the ``followTf`` frame, as the layout's top-down camera);
- Plot: each series' message path (fields and ``[i]`` indices) against the log time, over
  the panel's ``followingViewWidth`` seconds before the end (the app's receive time);
- Raw Messages: the last message at ``topicPath``, parameter lists as ``name = value``;
- Diagnostics: the last ``DiagnosticArray``'s statuses and values.

It is not the Foxglove app (none runs here); it reads the same layout file and the same
bag, so its topics, paths and arrangement are the layout's.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import re
import sys
from typing import Any

from flapper_ros.bag.reader import BagMessage, read_messages
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.live.layout import layout_topics, load_layout, topic_of_path

_STEP = re.compile(r'([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)')
DEFAULT_LAYOUT = Path(__file__).resolve().parents[2] / 'foxglove' / 'flapper.json'


def evaluate(message: Any, path: str) -> Any:
    """Return the value at a message path's fields (``wrench.force.x``, ``position[0]``)."""
    value = message
    for step in path.split('.'):
        found = _STEP.fullmatch(step)
        if found is None:
            raise ConfigurationError(f'message path step not supported here: {step!r}')
        value = getattr(value, found.group(1))
        for index in re.findall(r'\[(\d+)\]', found.group(2)):
            value = value[int(index)]
    return value


def rectangles(node: Any, box: tuple[float, float, float, float]) -> dict[str, tuple]:
    """Return each panel's ``(left, bottom, width, height)`` in figure fractions."""
    if isinstance(node, str):
        return {node: box}
    left, bottom, width, height = box
    share = float(node.get('splitPercentage', 50.0)) / 100.0
    if node.get('direction') == 'row':  # first on the left
        first = (left, bottom, width * share, height)
        second = (left + width * share, bottom, width * (1 - share), height)
    else:  # column: first on top
        first = (left, bottom + height * (1 - share), width, height * share)
        second = (left, bottom, width, height * (1 - share))
    return {**rectangles(node['first'], first), **rectangles(node['second'], second)}


def render(bag: str | Path, out: str | Path, layout_path: str | Path = DEFAULT_LAYOUT) -> None:
    """Draw ``layout_path``'s panels on ``bag`` into the PNG ``out``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    layout = load_layout(layout_path)
    by_topic: dict[str, list[BagMessage]] = {}
    for message in read_messages(bag, sorted(layout_topics(layout)), decode=True):
        by_topic.setdefault(message.topic, []).append(message)
    end = max((m[-1].log_time for m in by_topic.values() if m), default=0)
    figure = plt.figure(figsize=(16, 9), dpi=100)
    figure.suptitle(f'{Path(layout_path).name} drawn with matplotlib on the bag {Path(bag).name} '
                    '(not a Foxglove screenshot)', fontsize=11)
    pad = 0.035
    for panel, (left, bottom, width, height) in rectangles(
            layout['layout'], (0.0, 0.0, 1.0, 0.95)).items():
        kind = panel.split('!', 1)[0]
        config = layout['configById'][panel]
        axes = figure.add_axes((left + pad, bottom + pad, width - 1.6 * pad,
                                height - 2.0 * pad))
        axes.set_title(config.get('title', kind), fontsize=9)
        if kind == '3D':
            _three_d(axes, config, by_topic)
        elif kind == 'Plot':
            _plot(axes, config, by_topic, end)
        elif kind == 'RawMessages':
            _raw(axes, config, by_topic)
        elif kind == 'DiagnosticSummary':
            _diagnostics(axes, config, by_topic)
    figure.savefig(out)
    plt.close(figure)


def _three_d(axes: Any, config: dict, by_topic: dict[str, list[BagMessage]]) -> None:
    for topic in config.get('topics', {}):
        if not by_topic.get(topic):
            continue
        for marker in by_topic[topic][-1].message.markers:
            color = (marker.color.r, marker.color.g, marker.color.b, marker.color.a or 1.0)
            xs, ys = [p.x for p in marker.points], [p.y for p in marker.points]
            if marker.type == 4:  # LINE_STRIP
                axes.plot(xs, ys, color=color, linewidth=4, solid_capstyle='round')
            elif marker.type == 0 and len(xs) == 2:  # ARROW from points
                axes.annotate('', xy=(xs[1], ys[1]), xytext=(xs[0], ys[0]),
                              arrowprops={'arrowstyle': '-|>', 'color': color, 'lw': 2},
                              annotation_clip=False)
    axes.set_aspect('equal')
    # About what the layout's camera (orthographic, 0.5 m away) frames around the rod.
    axes.set_xlim(-0.2, 0.2)
    axes.set_ylim(-0.2, 0.2)
    axes.grid(True, alpha=0.3)
    axes.set_xlabel(f'x [m] ({config.get("followTf", "")})', fontsize=8)
    axes.set_ylabel('y [m]', fontsize=8)


def _plot(axes: Any, config: dict, by_topic: dict[str, list[BagMessage]], end: int) -> None:
    width = float(config.get('followingViewWidth', 10.0))
    for series in config.get('paths', ()):
        topic = topic_of_path(series['value'])
        field = series['value'][len(topic) + 1:]
        points = []
        for m in by_topic.get(topic, ()):
            if (end - m.log_time) / 1e9 <= width:
                try:
                    points.append(((m.log_time - end) / 1e9, evaluate(m.message, field)))
                except (IndexError, AttributeError):
                    pass  # not in this message (a chain's joints ...): no point, as in the app
        if points:
            times, values = zip(*points)
            axes.plot(times, values, label=series.get('label', series['value']),
                      linewidth=series.get('lineSize', 1.5),
                      drawstyle='steps-post' if len(points) < 50 else 'default')
    axes.set_xlim(-width, 0.0)
    axes.set_xlabel('log (receive) time before the end of the bag [s]', fontsize=8)
    axes.grid(True, alpha=0.3)
    if axes.lines:
        axes.legend(fontsize=8, loc='upper left')


def _text(axes: Any, lines: list[str]) -> None:
    axes.set_axis_off()
    axes.text(0.0, 1.0, '\n'.join(lines) or '(no message)', va='top', family='monospace',
              fontsize=7, transform=axes.transAxes)


def _raw(axes: Any, config: dict, by_topic: dict[str, list[BagMessage]]) -> None:
    topic = topic_of_path(config['topicPath'])
    messages = by_topic.get(topic)
    if not messages:
        _text(axes, [])
        return
    value = evaluate(messages[-1].message, config['topicPath'][len(topic) + 1:])
    lines = []
    for item in value:
        if hasattr(item, 'value') and hasattr(item, 'name'):
            v = item.value
            shown = {1: v.bool_value, 2: v.integer_value, 3: v.double_value, 4: v.string_value,
                     8: list(v.double_array_value)}.get(v.type, '')
            lines.append(f'{item.name} = {shown}')
        else:
            lines.append(str(item))
    _text(axes, lines)


def _diagnostics(axes: Any, config: dict, by_topic: dict[str, list[BagMessage]]) -> None:
    messages = by_topic.get(config.get('topicToRender', '/diagnostics'))
    lines = []
    for status in (messages[-1].message.status if messages else ()):
        level = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}.get(int(status.level), '?')
        lines.append(f'[{level}] {status.name}: {status.message}')
        lines.extend(f'  {kv.key}: {kv.value}' for kv in status.values)
    _text(axes, lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m flapper_ros.live.snapshot',
        description='Draw the Foxglove layout on a recorded bag, as a PNG (matplotlib).')
    parser.add_argument('bag', help='bag directory or .mcap file (record the layout topics, '
                                    '/flapper_sim/markers included)')
    parser.add_argument('out', help='PNG file to write')
    parser.add_argument('--layout', default=str(DEFAULT_LAYOUT), help='layout file')
    args = parser.parse_args(argv)
    render(args.bag, args.out, args.layout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
