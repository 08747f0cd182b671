"""Render the last recorded frame of a bag to a PNG: particles coloured by speed, obstacle and curve.

    render BAG [--out PICTURE.png] [--topic /particles]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .ros.markers import ADD, LINE_STRIP, SPHERE, SPHERE_LIST


def last_frame(bag: Path, topic: str = '/particles'):
    """(markers of the last MarkerArray on ``topic``, messages on it, last diagnostics values or {})."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        frames = [c for c in reader.connections if c.topic == topic]
        if not frames:
            raise ValueError(f'{bag}: no topic {topic} (topics: {sorted({c.topic for c in reader.connections})})')
        last, count = None, 0
        for connection, _, raw in reader.messages(connections=frames):
            last, count = (connection, raw), count + 1
        if last is None:
            raise ValueError(f'{bag}: {topic} has no messages')
        markers = reader.deserialize(last[1], last[0].msgtype).markers
        diagnostics = {}
        diag = [c for c in reader.connections if c.topic == '/diagnostics']
        for connection, _, raw in reader.messages(connections=diag):
            message = reader.deserialize(raw, connection.msgtype)
            diagnostics = {kv.key: kv.value for status in message.status for kv in status.values}
    return markers, count, diagnostics


def render(markers, out: Path, title: str = ''):
    """Two views (front x-y, top x-z) of the markers, saved as a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    count = 0
    for ax, (a, b), label in zip(axes, ((0, 1), (0, 2)), ('front (x, y)', 'top (x, z)')):
        for m in markers:
            if m.action != ADD:  # the DELETEALL that opens every frame
                continue
            if m.type == SPHERE_LIST and len(m.points):
                pts = np.array([[p.x, p.y, p.z] for p in m.points])
                colors = np.array([[c.r, c.g, c.b, c.a] for c in m.colors])
                ax.scatter(pts[:, a], pts[:, b], s=max(4.0, 400 * m.scale.x), c=colors, edgecolors='none')
                count += len(pts) if a == 0 and b == 1 else 0
            elif m.type == SPHERE:
                centre = (m.pose.position.x, m.pose.position.y, m.pose.position.z)
                ax.add_patch(Circle((centre[a], centre[b]), m.scale.x / 2, color=(m.color.r, m.color.g, m.color.b),
                                    alpha=max(m.color.a, 0.25), zorder=0))
            elif m.type == LINE_STRIP and len(m.points):
                pts = np.array([[p.x, p.y, p.z] for p in m.points])
                ax.plot(pts[:, a], pts[:, b], color=(m.color.r, m.color.g, m.color.b), lw=2)
        ax.set_aspect('equal')
        ax.autoscale_view()
        ax.set_title(label)
        ax.set_xlabel('xyz'[a] + ' [m]')
        ax.set_ylabel('xyz'[b] + ' [m]')
    fig.suptitle(title or f'{count} particles (colour: speed, blue slow to red fast)')
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return count


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='render', description='Render the last frame of a particle_sim bag.')
    parser.add_argument('bag', type=Path, help='bag folder written by the recorder')
    parser.add_argument('--out', type=Path, help='PNG to write (default BAG/last_frame.png)')
    parser.add_argument('--topic', default='/particles')
    args = parser.parse_args(argv)
    try:
        markers, frames, _ = last_frame(args.bag, args.topic)
    except (ValueError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    out = args.out or args.bag / 'last_frame.png'
    count = render(markers, out)
    print(f'{out}: last of {frames} frames, {count} particles')
    return 0


if __name__ == '__main__':
    sys.exit(main())
