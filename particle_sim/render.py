"""Pictures and videos of particle_sim frames, from a bag or from a live World.

    render BAG [--out PICTURE.png] [--video OUT.mp4|OUT.gif] [--every N] [--topic /particles]

Two views (front x-y, top x-z), particles drawn at their true size and coloured by speed with a colour
bar in m/s, obstacle, generator and field curve in the legend (generator and curve drawn over the
particles), scene, simulated time and count in the title. ``plot(world, 'frame.png')`` draws a World
the same way without a bag or ROS.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .colors import SPEED_COLOR_STOPS, speed_colormap, speed_colors

OBSTACLE_COLOR, GENERATOR_COLOR, CURVE_COLOR = (0.6, 0.6, 0.65), (1.0, 0.65, 0.0), (0.1, 0.75, 0.9)


@dataclass
class Frame:
    """What a picture shows: particles (n, 3) [m] with radii (n,) and RGBA colours, the scene's parts, the time."""

    positions: np.ndarray
    radii: np.ndarray
    colors: np.ndarray
    time: float
    obstacle: tuple | None = None  # (centre (3,), radius)
    generator: tuple | None = None
    curve: np.ndarray | None = None


def world_frame(world, color_scale: float) -> Frame:
    """The current state of a World (core only: no ROS)."""
    obstacle, generator, field = world.scene.obstacle(), world.effect('generator'), world.effect('field')
    return Frame(world.positions, world.radii, speed_colors(world.velocities, color_scale), world.time,
                 (obstacle[0], obstacle[1]) if obstacle is not None else None,
                 (generator.center, generator.radius) if generator is not None else None,
                 field.vertices if field is not None else None)


def marker_frame(markers, seconds: float) -> Frame:
    """A recorded MarkerArray (rosbags message objects) as a Frame."""
    positions, radii, colors, obstacle, generator, curve = [], [], [], None, None, None
    for m in markers:
        if m.action != m.ADD:  # the DELETEALL that opens every frame
            continue
        if m.type == m.SPHERE_LIST and len(m.points):
            positions.append([[p.x, p.y, p.z] for p in m.points])
            radii.append(np.full(len(m.points), m.scale.x / 2))
            colors.append([[c.r, c.g, c.b, c.a] for c in m.colors])
        elif m.type == m.SPHERE:
            part = (np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]), m.scale.x / 2)
            if m.ns == 'obstacle':
                obstacle = part
            elif m.ns == 'generator':
                generator = part
        elif m.type == m.LINE_STRIP and len(m.points):
            curve = np.array([[p.x, p.y, p.z] for p in m.points])
    return Frame(np.concatenate(positions) if positions else np.zeros((0, 3)),
                 np.concatenate(radii) if radii else np.zeros(0),
                 np.concatenate(colors) if colors else np.zeros((0, 4)), seconds, obstacle, generator, curve)


def read_bag(bag: Path, topic: str = '/particles', every: int = 1):
    """(every ``every``-th frame on ``topic``, the last frame, the count of frames on it, the simulator's
    last diagnostics, frames per second as recorded)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not Path(bag).is_dir() or not (Path(bag) / 'metadata.yaml').is_file():
        raise ValueError(f'{bag}: not a bag folder (no metadata.yaml; a recording cut short: reindex {bag})'
                         if Path(bag).is_dir() else f'{bag}: no such bag folder')
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise ValueError(f'{bag}: no topic {topic} (topics: {sorted({c.topic for c in reader.connections})})')
        raw_frames = [(t, raw, c.msgtype) for c, t, raw in reader.messages(connections=connections)]
        if not raw_frames:
            raise ValueError(f'{bag}: {topic} has no messages')
        def frame(raw, msgtype):
            markers = reader.deserialize(raw, msgtype).markers
            stamp = markers[0].header.stamp if markers else None
            return marker_frame(markers, stamp.sec + stamp.nanosec * 1e-9 if stamp else 0.0)

        frames = [frame(raw, msgtype) for _, raw, msgtype in raw_frames[::every]]
        last = frame(*raw_frames[-1][1:])
        diagnostics = {}
        diag = [c for c in reader.connections if c.topic == '/diagnostics']
        for connection, _, raw in reader.messages(connections=diag) if diag else ():  # [] would mean all
            message: Any = reader.deserialize(raw, connection.msgtype)  # a DiagnosticArray
            for status in message.status:
                if status.name.endswith('simulator'):
                    diagnostics = {kv.key: kv.value for kv in status.values}
    times = np.array([t for t, _, _ in raw_frames]) * 1e-9
    rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 30.0
    return frames, last, len(raw_frames), diagnostics, rate


class Picture:
    """A figure of two views whose artists are updated frame by frame (pictures and videos alike)."""

    VIEWS = (((0, 1), 'front (x, y)'), ((0, 2), 'top (x, z)'))

    def __init__(self, frames: list[Frame], scene: str, color_scale: float, width: float = 13.0, dpi: int = 100):
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        from matplotlib.cm import ScalarMappable
        from matplotlib.collections import EllipseCollection
        from matplotlib.colors import Normalize
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        self.plt, self.scene, self.dpi = plt, scene, dpi
        # Even pixel sides: H.264 in yuv420p needs them, and padding would add a black row to every video frame.
        pixels_wide, pixels_high = (2 * round(side * dpi / 2) for side in (width, width * 0.5))
        self.fig, self.axes = plt.subplots(1, 2, figsize=(pixels_wide / dpi, pixels_high / dpi),
                                           layout='constrained')
        limits = view_limits(frames)
        self.particles, self.lines = [], []
        first = frames[0]
        for ax, ((a, b), label) in zip(self.axes, self.VIEWS):
            if first.obstacle is not None:
                centre, radius = first.obstacle
                ax.add_patch(Circle((centre[a], centre[b]), radius, color=OBSTACLE_COLOR, zorder=1))
            collection = EllipseCollection([], [], [], units='xy', offsets=np.zeros((0, 2)),
                                           offset_transform=ax.transData, zorder=2)
            ax.add_collection(collection)
            self.particles.append(collection)
            if first.generator is not None:
                centre, radius = first.generator
                ax.add_patch(Circle((centre[a], centre[b]), radius, fill=False, lw=2, ec=GENERATOR_COLOR, zorder=4))
            line, = ax.plot([], [], color=CURVE_COLOR, lw=1.5, zorder=5)
            self.lines.append(line)
            ax.set_xlim(limits[a])
            ax.set_ylim(limits[b])
            ax.set_aspect('equal')
            ax.set_title(label)
            ax.set_xlabel(f'{"xyz"[a]} [m]')
            ax.set_ylabel(f'{"xyz"[b]} [m]')
            ax.grid(True, alpha=0.2)
        legend = [Line2D([], [], marker='o', ls='', color=tuple(SPEED_COLOR_STOPS[4]), label='particles (true size)')]
        if first.obstacle is not None:
            legend.append(Line2D([], [], marker='o', ls='', ms=10, color=OBSTACLE_COLOR, label='obstacle'))
        if first.generator is not None:
            legend.append(Line2D([], [], marker='o', ls='', ms=10, mfc='none', mew=2, color=GENERATOR_COLOR,
                                 label='generator'))
        if first.curve is not None:
            legend.append(Line2D([], [], color=CURVE_COLOR, lw=1.5, label='field curve'))
        # Below the views, never over the scene.
        self.fig.legend(handles=legend, loc='outside lower center', ncols=len(legend), fontsize=8)
        mappable = ScalarMappable(Normalize(0.0, color_scale), speed_colormap())
        self.fig.colorbar(mappable, ax=self.axes, shrink=0.85, label='speed [m/s]', extend='max')

    def show(self, frame: Frame):
        for collection, line, ((a, b), _) in zip(self.particles, self.lines, self.VIEWS):
            diameters = 2 * frame.radii
            collection.set_offsets(frame.positions[:, [a, b]])
            collection.set_widths(diameters)
            collection.set_heights(diameters)
            collection.set_angles(np.zeros(len(diameters)))
            collection.set_facecolor(frame.colors)  # type: ignore[arg-type]  # (n, 4) RGBA rows: taken, not in the stubs
            collection.set_edgecolor('none')
            if frame.curve is not None:
                line.set_data(frame.curve[:, a], frame.curve[:, b])
        self.fig.suptitle(f'{self.scene}: t = {frame.time:.2f} s simulated, {len(frame.positions)} particles '
                          '(colour: speed)')

    def save(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fig.savefig(path, dpi=self.dpi)

    def close(self):
        self.plt.close(self.fig)


def view_limits(frames: list[Frame]) -> np.ndarray:
    """(3, 2) axis limits of a cube that holds the scene's parts and nearly all particles of every frame."""
    points = [f.positions for f in frames if len(f.positions)]
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    if points:
        stacked = np.concatenate(points)
        low, high = np.percentile(stacked, 0.5, axis=0), np.percentile(stacked, 99.5, axis=0)
    for part in (frames[0].obstacle, frames[0].generator):
        if part is not None:
            low, high = np.minimum(low, part[0] - part[1]), np.maximum(high, part[0] + part[1])
    if frames[0].curve is not None:
        low, high = np.minimum(low, frames[0].curve.min(axis=0)), np.maximum(high, frames[0].curve.max(axis=0))
    if not np.all(np.isfinite(low)):
        low, high = np.full(3, -1.0), np.full(3, 1.0)
    half = 0.55 * (high - low).max() + 0.1  # one cube for all axes: both views square, on one scale
    centre = 0.5 * (low + high)
    return np.stack([centre - half, centre + half], axis=1)


def render(frame: Frame, out: Path, scene: str = 'particle_sim', color_scale: float = 2.0) -> int:
    """A PNG of one frame; returns the particle count."""
    picture = Picture([frame], scene, color_scale)
    picture.show(frame)
    picture.save(Path(out))
    picture.close()
    return len(frame.positions)


def render_video(frames: list[Frame], out: Path, fps: float, scene: str = 'particle_sim',
                 color_scale: float = 2.0, width: float = 13.0, dpi: int = 80) -> int:
    """An MP4 (H.264, ffmpeg from imageio-ffmpeg) or GIF of the frames at ``fps``; returns the frame count."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter, PillowWriter

    out = Path(out)
    # A frame rate of 7.5 (30 Hz, every 4th frame) is taken as it is; matplotlib's stubs say int.
    writer: PillowWriter | FFMpegWriter
    if out.suffix == '.gif':
        writer = PillowWriter(fps=fps)  # type: ignore[arg-type]
    elif out.suffix == '.mp4':
        import imageio_ffmpeg

        matplotlib.rcParams['animation.ffmpeg_path'] = imageio_ffmpeg.get_ffmpeg_exe()
        # H.264 in yuv420p wants even sides: Picture makes them so; the pad is a guard that then adds nothing.
        writer = FFMpegWriter(fps=fps, codec='libx264',  # type: ignore[arg-type]
                              extra_args=['-vf', 'pad=ceil(iw/2)*2:ceil(ih/2)*2', '-pix_fmt', 'yuv420p'])
    else:
        raise ValueError(f'{out}: a video is .mp4 or .gif')
    out.parent.mkdir(parents=True, exist_ok=True)
    picture = Picture(frames, scene, color_scale, width, dpi)
    with writer.saving(picture.fig, str(out), dpi):
        for frame in frames:
            picture.show(frame)
            writer.grab_frame()
    picture.close()
    return len(frames)


def plot(world, path, color_scale: float | None = None) -> Path:
    """Draw a live World as ``render`` draws a recorded frame; the colour scale fits its fastest particles
    unless given. Returns the path written."""
    if color_scale is None:
        speeds = np.linalg.norm(world.velocities, axis=1)
        color_scale = float(np.percentile(speeds, 95)) if len(speeds) and speeds.max() > 0 else 1.0
    render(world_frame(world, color_scale), Path(path), world.scene.name, color_scale)
    return Path(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='render', description='Render a particle_sim bag: a PNG of the last '
                                     'frame, and with --video an animation at the recorded rate.')
    parser.add_argument('bag', type=Path, help='bag folder written by the recorder')
    parser.add_argument('--out', type=Path, help='PNG to write (default BAG/last_frame.png)')
    parser.add_argument('--video', type=Path, help='also write an animation: .mp4 or .gif')
    parser.add_argument('--every', type=int, default=1, help='video: take every N-th frame (default 1)')
    parser.add_argument('--width', type=float, default=13.0, help='video: width in inches at 80 dpi (default 13)')
    parser.add_argument('--topic', default='/particles')
    args = parser.parse_args(argv)
    try:
        frames, last, count, diagnostics, rate = read_bag(args.bag, args.topic,
                                                          args.every if args.video else 10**9)
    except (ValueError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    scene, scale = diagnostics.get('scene', 'particle_sim'), float(diagnostics.get('color_scale', 2.0))
    out = args.out or args.bag / 'last_frame.png'
    particles = render(last, out, scene, scale)
    print(f'{out}: last of {count} frames, {particles} particles')
    if args.video:
        try:
            written = render_video(frames, args.video, rate / args.every, scene, scale, args.width)
        except ValueError as error:
            print(f'error: {error}', file=sys.stderr)
            return 1
        print(f'{args.video}: {written} frames at {rate / args.every:.1f} fps')
    return 0


if __name__ == '__main__':
    sys.exit(main())
