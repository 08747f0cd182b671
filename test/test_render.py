"""Pictures and videos: from a live World and from a bag, with the frame counts a viewer would see."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import particle_sim
from particle_sim import Scene, World
from particle_sim.bag import BagWriter
from particle_sim.render import Picture, render_video, world_frame
from particle_sim.ros.markers import describe, to_cdr

FOUNTAIN = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'fountain.yaml'


def fountain(frames=60):
    world = World(Scene.from_yaml(FOUNTAIN))
    world.step(frames)
    return world


def test_plot_draws_a_live_world_to_a_png(tmp_path):
    world = fountain()
    path = particle_sim.plot(world, tmp_path / 'frame.png')
    with Image.open(path) as image:
        assert image.format == 'PNG' and image.size[0] > 1000 and image.size[1] > 500
        pixels = np.asarray(image.convert('RGB'), float)
    assert pixels.std() > 10  # something was drawn, not a blank canvas


@pytest.mark.slow
@pytest.mark.parametrize('suffix', ['.gif', '.mp4'])
def test_a_video_has_one_frame_per_frame_given(tmp_path, suffix):
    world = World(Scene.from_yaml(FOUNTAIN))
    frames = []
    for _ in range(12):
        world.step(3)
        frames.append(world_frame(world, 2.0))
    out = tmp_path / f'run{suffix}'
    assert render_video(frames, out, fps=10.0, scene='fountain', width=6) == 12
    if suffix == '.gif':
        with Image.open(out) as image:
            assert image.n_frames == 12
    else:
        import imageio_ffmpeg

        count, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
        assert count == 12 and seconds == pytest.approx(1.2, abs=0.15)
        reader = imageio_ffmpeg.read_frames(str(out))
        width, height = next(reader)['size']
        first = np.frombuffer(next(reader), np.uint8).reshape(height, width, 3)
        reader.close()
        assert (width, height) == (480, 240)  # the figure's own even size at 80 dpi: nothing padded
        assert first[-1].mean() > 100  # the bottom row is the figure's white, not a black pad


@pytest.mark.slow
def test_render_command_writes_the_picture_and_the_video_of_a_bag(tmp_path):
    world = World(Scene.from_yaml(FOUNTAIN))
    writer = BagWriter(tmp_path / 'bag', 'zstd')
    channel = writer.add_topic('/particles', 'visualization_msgs/msg/MarkerArray', [])
    for frame in range(20):
        world.step(1)
        writer.write(channel, frame * 33_333_333, to_cdr(describe(world), 'world', 0, frame * 33_333_333))
    writer.close()
    render = str(Path(sys.executable).with_name('render'))
    result = subprocess.run([render, str(tmp_path / 'bag'), '--video', str(tmp_path / 'v.gif'), '--every', '2',
                             '--width', '6'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'v.gif: 10 frames at 15.0 fps' in result.stdout, result.stdout
    assert (tmp_path / 'bag' / 'last_frame.png').is_file()
    with Image.open(tmp_path / 'v.gif') as image:
        assert image.n_frames == 10
    bad = subprocess.run([render, str(tmp_path / 'bag'), '--video', str(tmp_path / 'v.avi')], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 1 and 'a video is .mp4 or .gif' in bad.stderr


def test_world_arrays_are_read_only_copies():
    world = fountain(30)
    positions = world.positions
    with pytest.raises(ValueError, match='read-only'):
        positions[0, 0] = 1.0
    with pytest.raises(ValueError, match='read-only'):
        world.velocities[:] = 0.0
    assert not np.shares_memory(positions, world.particles.pos)


@pytest.mark.slow
def test_the_readme_python_snippet_runs_and_prints(tmp_path):
    root = Path(__file__).resolve().parents[1]
    readme = (root / 'README.md').read_text()
    snippet = readme.split('```python\n', 1)[1].split('```', 1)[0]
    snippet = snippet.replace("'/tmp/frame.png'", repr(str(tmp_path / 'f.png')))
    result = subprocess.run([sys.executable, '-c', snippet], cwd=root, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert 'particles at t = 2.00 s' in result.stdout and (tmp_path / 'f.png').is_file()
    assert "'/tmp/frame.png'" in readme  # the snippet writes nothing into the clone


@pytest.mark.slow
def test_render_names_a_missing_bag_plainly(tmp_path):
    render = str(Path(sys.executable).with_name('render'))
    missing = subprocess.run([render, str(tmp_path / 'nope')], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and missing.stderr.strip() == f'error: {tmp_path / "nope"}: no such bag folder'
    (tmp_path / 'cut').mkdir()
    cut = subprocess.run([render, str(tmp_path / 'cut')], capture_output=True, text=True, timeout=60)
    assert cut.returncode == 1 and 'reindex' in cut.stderr and 'PosixPath' not in cut.stderr


def test_the_legend_sits_below_the_views_and_a_dict_scene_is_titled_scene():
    world = World(Scene.from_yaml(FOUNTAIN))
    world.step(30)
    picture = Picture([world_frame(world, 2.0)], world.scene.name, 2.0, width=6)
    picture.show(world_frame(world, 2.0))
    renderer = picture.fig.canvas.get_renderer()
    picture.fig.draw(renderer)
    legend = picture.fig.legends[0].get_window_extent(renderer)
    assert not any(legend.overlaps(ax.get_window_extent(renderer)) for ax in picture.axes)
    assert picture.fig._suptitle.get_text().startswith('fountain: t = ')
    picture.close()
    assert Scene.from_dict({'effects': {'gravity': {}}}).name == 'scene'
