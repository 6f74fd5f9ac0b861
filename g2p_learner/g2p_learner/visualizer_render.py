"""Render the robot's markers from a bag to a PNG, as a 3D viewer would show them.

    python -m g2p_learner.visualizer_render BAG --out docs/markers.png [--time S] [--title TEXT]

Reads ``/quad/markers`` (``visualization_msgs/MarkerArray``) from a bag, applies the messages
in order as Foxglove and RViz do (a marker stays until replaced by the same ``ns``/``id`` or
deleted), and draws the state at one moment with matplotlib: a perspective view and a side
view (x forward, z up). The drawing follows the markers' own types, points, colours and
scales (CUBE, LINE_LIST with per-vertex colours, LINE_STRIP, SPHERE_LIST), not the robot's
geometry, so it shows what the message holds.

The moment is ``--time`` seconds of robot time after the first marker message; by default the
moment one second of robot time before the desired foot paths last grew (near the end of the
last trial), or the last message if no trial ran. Exit status: 0 on success, 1 if the bag cannot be read or holds no
markers.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from visualization_msgs.msg import Marker

from g2p_common.timeutil import stamp_to_ns
from g2p_learner.bag_reader import Bag, BagError, decode
from g2p_learner.markers import NS_DESIRED, tension_rgba

MARKERS_TOPIC = "/quad/markers"
TRIAL_GAP_NS = 2_000_000_000
"""Desired paths that stop growing for longer than this (robot time) belong to two trials."""
BEFORE_END_NS = 1_000_000_000
"""The default moment: this long (robot time) before the desired paths last grew."""
_PT_PER_M = 600.0  # line widths and sphere sizes: marker scale (m) to points at the figure's size


class RenderError(ValueError):
    """The bag cannot be rendered; the message says why."""


@dataclass
class Snapshot:
    """The markers a viewer shows at ``stamp_ns``, by (ns, id)."""

    stamp_ns: int
    markers: dict[tuple[str, int], Any]

    def desired_ends(self) -> tuple | None:
        """The last point of each desired foot path shown, or None if none is shown."""
        ends = tuple((m.points[-1].x, m.points[-1].y, m.points[-1].z) for (ns, _), m in sorted(self.markers.items())
                     if ns == NS_DESIRED and m.action == Marker.ADD and len(m.points) >= 2)
        return ends or None


def snapshot(bag_path: Path, time_s: float | None = None) -> Snapshot:
    """The viewer's state at ``time_s`` s after the first marker message (see the module docstring).

    Raises:
        RenderError: if the bag cannot be read or holds no markers.
    """
    try:
        bag = Bag(bag_path)
        messages = bag.messages([MARKERS_TOPIC])
        shown: dict[tuple[str, int], Any] = {}
        first_ns = None
        growing: list[Snapshot] = []
        last: Snapshot | None = None
        prev_ends = None
        for raw in messages:
            msg = decode(raw)
            if not msg.markers:
                continue
            stamp_ns = stamp_to_ns(msg.markers[0].header.stamp)
            if first_ns is None:
                first_ns = stamp_ns
            if time_s is not None and stamp_ns - first_ns > time_s * 1e9 and last is not None:
                break
            for m in msg.markers:
                key = (m.ns, int(m.id))
                if m.action == Marker.DELETEALL:
                    shown.clear()
                elif m.action == Marker.DELETE:
                    shown.pop(key, None)
                else:
                    shown[key] = m
            last = Snapshot(stamp_ns, dict(shown))
            if time_s is None:
                ends = last.desired_ends()
                if ends is not None and ends != prev_ends:  # the desired paths still grow: a trial runs
                    if growing and stamp_ns - growing[-1].stamp_ns > TRIAL_GAP_NS:
                        growing = []  # a later trial
                    growing.append(last)
                prev_ends = ends
    except BagError as exc:
        raise RenderError(str(exc)) from None
    if last is None:
        raise RenderError(f"{bag_path} holds no {MARKERS_TOPIC} messages: record them (the experiment does unless "
                          "--no-markers), or replay the bag's joint states through the visualizer and record that")
    if not growing:
        return last
    # Shortly before the end of the last trial: the legs still track, the tendons still pull.
    want_ns = growing[-1].stamp_ns - BEFORE_END_NS
    return min(growing, key=lambda snap: abs(snap.stamp_ns - want_ns))


def _rgba(c: Any) -> tuple[float, float, float, float]:
    return (float(c.r), float(c.g), float(c.b), float(c.a))


def _points(m: Any) -> np.ndarray:
    return np.array([[p.x, p.y, p.z] for p in m.points], dtype=np.float64).reshape(-1, 3)


def _box_faces(m: Any) -> list[np.ndarray]:
    c = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
    h = np.array([m.scale.x, m.scale.y, m.scale.z]) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h + c
    faces = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [corners[list(f)] for f in faces]


_ORDER = {Marker.CUBE: 0, Marker.LINE_STRIP: 1, Marker.LINE_LIST: 2, Marker.SPHERE_LIST: 3}


def _draw(ax: Any, markers: dict[tuple[str, int], Any], three_d: bool) -> list[np.ndarray]:
    """Draw every marker on ``ax``; return the points drawn (for the axis limits)."""
    from matplotlib.collections import LineCollection
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    seen = []
    for m in sorted(markers.values(), key=lambda m: _ORDER.get(m.type, 9)):
        pts = _points(m)
        xy = pts if three_d else pts[:, [0, 2]]
        width_pt = max(0.6, _PT_PER_M * float(m.scale.x))  # metres to points at the figure's scale
        if m.type == Marker.CUBE:
            faces = _box_faces(m)
            seen.extend(faces)
            if three_d:
                ax.add_collection3d(Poly3DCollection(faces, facecolor=_rgba(m.color), edgecolor=(0.3, 0.3, 0.35, 0.8),
                                                     linewidth=0.5))
            else:
                f = faces[2][:, [0, 2]]
                ax.fill(f[:, 0], f[:, 1], color=_rgba(m.color), zorder=0)
        elif m.type == Marker.LINE_LIST and len(pts) >= 2:
            seg = xy[: len(xy) // 2 * 2].reshape(-1, 2, xy.shape[1])
            colours = [_rgba(c) for c in m.colors[0::2]] if len(m.colors) == len(pts) else [_rgba(m.color)] * len(seg)
            coll = (Line3DCollection if three_d else LineCollection)(seg, colors=colours, linewidths=width_pt,
                                                                     capstyle="round")
            (ax.add_collection3d if three_d else ax.add_collection)(coll)
            seen.append(pts)
        elif m.type == Marker.LINE_STRIP and len(pts) >= 2:
            ax.plot(*xy.T, color=_rgba(m.color), linewidth=width_pt, solid_capstyle="round")
            seen.append(pts)
        elif m.type == Marker.SPHERE_LIST and len(pts):
            extra = {"depthshade": False} if three_d else {}
            ax.scatter(*xy.T, s=(_PT_PER_M * float(m.scale.x)) ** 2 / 2, color=_rgba(m.color), zorder=5, **extra)
            seen.append(pts)
    return seen


def render(snap: Snapshot, out: Path, title: str | None = None) -> Path:
    """Write the snapshot as a PNG: a perspective view and a side view.

    Returns:
        the path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig = plt.figure(figsize=(10.0, 4.6), dpi=150)
    grid = fig.add_gridspec(1, 2, width_ratios=(1.3, 1.0))
    ax3 = fig.add_subplot(grid[0], projection="3d")
    seen = np.concatenate([np.asarray(p).reshape(-1, 3) for p in _draw(ax3, snap.markers, True)])
    lo, hi = seen.min(axis=0), seen.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax3.set_xlim(centre[0] - half, centre[0] + half)
    ax3.set_ylim(centre[1] - half, centre[1] + half)
    ax3.set_zlim(centre[2] - half, centre[2] + half)
    ax3.set_box_aspect((1, 1, 1))
    ax3.view_init(elev=18, azim=-62)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.tick_params(labelsize=6)
    ax2 = fig.add_subplot(grid[1])
    _draw(ax2, snap.markers, False)
    ax2.set_aspect("equal")
    ax2.set_xlim(lo[0] - 0.03, hi[0] + 0.03)
    ax2.set_ylim(lo[2] - 0.03, hi[2] + 0.03)
    ax2.set_xlabel("x (m), front to the right")
    ax2.set_ylabel("z (m)")
    ax2.set_title("side view (left and right legs overlap)")
    ax2.grid(alpha=0.3)
    legend = [Line2D([], [], color=(0.85, 0.55, 0.2), lw=4, label="fore legs"),
              Line2D([], [], color=(0.2, 0.55, 0.85), lw=4, label="hind legs"),
              *(Line2D([], [], color=tension_rgba(u, 1.0), lw=1.5, label=f"tendon at {label}")
                for u, label in ((0.0, "0 N"), (0.5, "max_tension_n / 2"), (1.0, "max_tension_n"))),
              Line2D([], [], color=(0.1, 0.7, 0.25), lw=1.5, label="desired foot path (last cycle)"),
              Line2D([], [], color=(0.85, 0.55, 0.2), lw=1.5, alpha=0.7, label="measured foot trail (last cycle)")]
    fig.legend(handles=legend, loc="lower center", ncol=4, fontsize=7, frameon=False, bbox_to_anchor=(0.5, 0.0))
    stamp_s = snap.stamp_ns / 1e9
    fig.suptitle(title or f"/quad/markers at {stamp_s:.2f} s of robot time (frame "
                 f"'{next(iter(snap.markers.values())).header.frame_id}')", fontsize=9)
    fig.subplots_adjust(left=0.0, right=0.98, top=0.93, bottom=0.15, wspace=0.05)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="bag folder (metadata.yaml + MCAP) or .mcap file")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--time", type=float, default=None, metavar="S",
                        help="s of robot time after the first marker message (default: the end of the last trial)")
    parser.add_argument("--title", default=None, help="figure title")
    args = parser.parse_args(argv)
    if args.time is not None and not args.time >= 0:
        parser.error("--time must be >= 0 s")
    try:
        snap = snapshot(args.bag, args.time)
    except RenderError as exc:
        print(f"visualizer_render: {exc}", file=sys.stderr)
        return 1
    print(render(snap, args.out, args.title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
