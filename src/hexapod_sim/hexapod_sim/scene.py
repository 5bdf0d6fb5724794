"""The machine as Foxglove's 3D panel draws it, rendered from a log: the plant's
``visualization/markers`` (MarkerArray in ``hexapod_base``: base and platform outlines as line
strips, the legs' cylinders and rods as line lists) at a few instants, with matplotlib's 3D axes.

    report run.mcap --markers scene.png [--markers-at 1.0,3.5,6.0]

Only the marker types the plant publishes are drawn (LINE_STRIP, LINE_LIST; others are
skipped), each in its colour, the line width from ``scale.x`` (m). No ROS import.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hexapod_sim.mcap_log import LogError, LogReader, decoded_messages

LINE_STRIP, LINE_LIST = 4, 5  # visualization_msgs/Marker types
_PANEL_IN = 4.2  # inches per view


def marker_frames(
    path: str | Path, times_s: Sequence[float] | None, namespace: str = 'hexapod', count: int = 3
) -> list[tuple[float, list]]:
    """``(t, markers)`` of the MarkerArrays nearest to ``times_s`` (default: ``count`` spread
    over the run); t in s from the log's first message."""
    ns = namespace.strip('/')
    topic = f'/{ns}/visualization/markers' if ns else '/visualization/markers'
    with LogReader(path) as reader:
        if topic not in reader.topics or not reader.topics[topic].message_count:
            raise LogError(f'{path}: no {topic} in the log')
        t0 = reader.start_time_ns
        frames = [
            ((m.log_time_ns - t0) * 1e-9, msg.markers)
            for m, msg in decoded_messages(reader, topic)
        ]
    stamps = np.array([t for t, _ in frames])
    if times_s is None:
        times_s = np.linspace(stamps[0], stamps[-1], count)
    return [frames[int(np.argmin(np.abs(stamps - t)))] for t in times_s]


def _draw(ax, markers, points_per_metre: float) -> None:
    for mk in markers:
        if mk.type not in (LINE_STRIP, LINE_LIST):
            continue
        pts = np.array([(p.x, p.y, p.z) for p in mk.points])
        if len(pts) < 2:
            continue
        color = (mk.color.r, mk.color.g, mk.color.b, mk.color.a or 1.0)
        width = max(0.5, mk.scale.x * points_per_metre)
        if mk.type == LINE_STRIP:
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=color, lw=width)
        else:
            for a, b in zip(pts[0::2], pts[1::2], strict=False):
                ax.plot(*zip(a, b, strict=True), color=color, lw=width, solid_capstyle='butt')


def render(
    path: str | Path,
    out: str | Path,
    times_s: Sequence[float] | None = None,
    namespace: str = 'hexapod',
) -> Path:
    """Write a PNG of the markers at ``times_s`` (one 3D view each, equal axes, metres)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    frames = marker_frames(path, times_s, namespace)
    fig = plt.figure(figsize=(_PANEL_IN * len(frames), 4.6))
    every = np.array(
        [(p.x, p.y, p.z) for _, markers in frames for mk in markers for p in mk.points]
    )
    lo, hi = every.min(axis=0), every.max(axis=0)
    centre, half = (lo + hi) / 2, float(np.max(hi - lo)) / 2 * 1.05
    # line widths at about the drawing's scale (a 3D box fills ~60 % of its panel)
    points_per_metre = 0.6 * _PANEL_IN * 72.0 / (2.0 * half) * 0.8
    for i, (t, markers) in enumerate(frames):
        ax = fig.add_subplot(1, len(frames), i + 1, projection='3d')
        _draw(ax, markers, points_per_metre)
        for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            set_lim(c - half, c + half)
        ax.set_box_aspect((1, 1, 1), zoom=0.88)
        ax.view_init(elev=22, azim=-60 + 10 * i)
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_zlabel('z [m]')
        ax.tick_params(labelsize=7)
        frame = markers[0].header.frame_id if markers else ''
        ax.set_title(f't = {t:.2f} s  ({frame})', fontsize=10)
    fig.suptitle(f'{Path(path).name}: visualization/markers', fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.95))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
