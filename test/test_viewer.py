"""The viewer: its page's panel from descriptors (a viser server, no browser), and the whole page in headless
Chromium against a running simulator: particles on the screenshot, changes made in the page reaching the
simulator, values set elsewhere reaching the page, the simulator's restart."""
import os
import re
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from std_srvs.srv import Trigger
from support import call, interrupt, ros2_param_get, ros2_param_set, start_node

from particle_sim import Scene, World
from particle_sim.bench.common import free_port
from particle_sim.colors import SPEED_COLOR_STOPS
from particle_sim.ros.descriptors import descriptor, runtime_params, to_ros
from particle_sim.ros.markers import LINE_STRIP, SPHERE, SPHERE_LIST, MarkerSpec
from particle_sim.ros.page import (
    MAX_RADIUS_GROUPS,
    Page,
    marker_particles,
    parse_list,
    radius_groups,
    scene_points,
    slider_step,
    unit_of,
)

FOUNTAIN = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'fountain.yaml'


def test_units_steps_and_lists_as_the_panel_reads_them():
    assert unit_of('point gravity strength [m^3/s^2]; allowed: [0, 1e6]') == 'm^3/s^2'
    assert unit_of('blend of field and own velocity; allowed: [0, 1]') == ''
    assert slider_step(0.0, 1.0) == pytest.approx(0.001) and slider_step(0, 64) == pytest.approx(0.01)
    assert parse_list('[[0, 1, 2], [3, 4, 5]]', 'field_curve', 8) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    with pytest.raises(ValueError, match='field_curve: expected a list'):
        parse_list('3', 'field_curve', 8)
    with pytest.raises(ValueError, match='field_curve: expected numbers'):
        parse_list('[1, a]', 'field_curve', 8)


def test_radius_groups_one_size_each_at_most_eight():
    assert radius_groups(np.full(10, 0.05), 0.02) == [(0.05, None)]
    assert radius_groups(None, 0.02) == [(0.02, None)]
    three = radius_groups(np.array([0.1, 0.2, 0.1, 0.3]), 0.02)
    assert [(r, list(rows)) for r, rows in three] == [(0.1, [0, 2]), (0.2, [1]), (0.3, [3])]
    many = np.random.default_rng(0).uniform(0.01, 0.05, 1000)
    groups = radius_groups(many, 0.02)
    rows = np.concatenate([rows for _, rows in groups])
    assert len(groups) == MAX_RADIUS_GROUPS and sorted(rows) == list(range(1000))
    assert all(many[r].min() <= radius <= many[r].max() for radius, r in groups)


def test_particles_from_markers_and_the_scene_extent():
    specs = [MarkerSpec('particles', 0, SPHERE_LIST, (0.1,) * 3, (1, 1, 1, 1), points=np.zeros((3, 3)),
                        colors=np.ones((3, 4), np.float32)),
             MarkerSpec('obstacle', 0, SPHERE, (2.0,) * 3, (0.6, 0.6, 0.65, 1.0), position=(5.0, 0.0, 0.0)),
             MarkerSpec('field_curve', 0, LINE_STRIP, (0.02, 0, 0), (0, 1, 1, 1), points=np.array([[0, 9, 0.]] * 2))]
    positions, colors, radii = marker_particles(specs)
    assert positions.shape == (3, 3) and colors.dtype == np.uint8 and np.all(colors == 255)
    np.testing.assert_array_equal(radii, 0.05)
    extent = scene_points(specs, positions)
    assert extent.max(axis=0).tolist() == [6.0, 9.0, 1.0] and extent.min(axis=0).tolist() == [0.0, -1.0, -1.0]
    assert marker_particles(specs[1:]) is None


@pytest.fixture
def fountain_page():
    """A page with the fountain simulator's panel: (page, requests it handed on, scene)."""
    scene = Scene.from_yaml(FOUNTAIN)
    requests = []
    page = Page('127.0.0.1', free_port(), 'test', lambda name, value: requests.append((name, value)),
                lambda name: requests.append((name, None)))
    params = runtime_params(scene)
    read_only = ParameterDescriptor(name='scene', type=ParameterType.PARAMETER_STRING, read_only=True)
    values = {p.ros_name: to_ros(p, scene.get(p.path)) for p in params}
    page.build_panel([descriptor(p) for p in params] + [read_only], {**values, 'scene': 'fountain'})
    yield page, requests, scene
    page.close()


def user_event(value):
    return SimpleNamespace(client=object(), target=SimpleNamespace(value=value))


def test_the_panel_follows_the_descriptors_and_hands_on_typed_values(fountain_page):
    page, requests, scene = fountain_page
    widgets = page.widgets
    assert type(widgets['blend']).__name__ == 'GuiSliderHandle'
    assert (widgets['blend'].min, widgets['blend'].max) == (0, 1)
    assert type(widgets['k']).__name__ == 'GuiNumberHandle' and widgets['k'].max == 1e6  # too wide to slide
    assert widgets['scene'].disabled and not widgets['k'].disabled
    curve = scene.get('effects.field.curve')
    assert page.curve_name == 'field_curve' and len(page.curve_handles) == len(curve)
    page._changed(user_event(5), name='k')  # a whole number typed into a double's field: sent as a double
    page._changed(user_event('[[0, 0, 0], [1, 1, 1]]'), name='field_curve')
    page._changed(user_event('[0, 0'), name='field_curve')  # refused on the page, with its reason; nothing sent
    assert requests == [('k', 5.0), ('field_curve', [0.0, 0.0, 0.0, 1.0, 1.0, 1.0])]
    assert 'field_curve: not a YAML list' in page.message.content
    page.show_value('k', 7.5)  # a change made elsewhere shows, and is not sent back
    assert widgets['k'].value == 7.5 and len(requests) == 2


def test_releasing_a_dragged_curve_point_sets_the_whole_curve(fountain_page):
    page, requests, scene = fountain_page
    curve = np.array(scene.get('effects.field.curve'), float)
    page.curve_handles[1].position = (9.0, 8.0, 7.0)
    page._dragged(SimpleNamespace(phase='update'), index=1)
    assert page.dragging and requests == []
    page._dragged(SimpleNamespace(phase='end'), index=1)
    moved = curve.copy()
    moved[1] = (9.0, 8.0, 7.0)
    assert not page.dragging and requests == [('field_curve', moved.reshape(-1).tolist())]
    page.show_value('field_curve', curve.reshape(-1).tolist())  # the simulator's answer moves the handles
    np.testing.assert_allclose([h.position for h in page.curve_handles], curve)


def test_the_viewer_draws_the_cloud_or_else_the_markers_thinned_beyond_max_points(ros_context):
    from rclpy.parameter import Parameter

    from particle_sim.ros.cloud import cloud_cdr, cloud_from_cdr, read_points
    from particle_sim.ros.markers import describe, to_cdr
    from particle_sim.ros.viewer import ViewerNode

    world = World(Scene.from_yaml(FOUNTAIN))
    world.step(60)  # two seconds: some hundred particles out of the generator
    n = world.count_alive
    viewer = ViewerNode(context=ros_context, parameter_overrides=[
        Parameter('port', value=free_port()), Parameter('max_points', value=n // 2 + 1)])
    try:
        viewer._markers(to_cdr(describe(world), 'world', 0, 0))  # markers only: a simulator without the cloud
        viewer._draw()
        shown = viewer.page.particle_nodes[0]
        assert len(shown.points) == -(-n // 2) and shown.point_size == pytest.approx(0.1)  # radius 0.05
        assert f'1 in 2 of {n} particles shown' in viewer.frame_note
        assert set(viewer.page.marker_keys) == {'obstacle', 'generator', 'field_curve'}
        cloud = cloud_cdr(world, 'world', 0, 0)
        viewer._cloud(cloud)  # the cloud, once it comes, carries the particles
        viewer._draw()
        np.testing.assert_allclose(shown.points, np.float32(world.positions[::2]))
        rgb = read_points(cloud_from_cdr(cloud), ('rgb',), (), 10**6)['rgb'].view(np.uint32)[::2]
        np.testing.assert_array_equal(shown.colors, np.column_stack([rgb >> 16, rgb >> 8 & 255, rgb & 255]))
    finally:
        viewer.destroy_node()


def test_the_viewer_parameters_take_yaml_integers_and_refuse_out_of_range_naming_the_parameter(ros_context):
    from rclpy.parameter import Parameter

    from particle_sim.ros.viewer import ViewerNode

    with pytest.raises(ValueError, match=r'parameter max_rate: 0 is outside \(0, 240\]'):
        ViewerNode(context=ros_context, parameter_overrides=[Parameter('max_rate', value=0.0)])
    viewer = ViewerNode(context=ros_context, parameter_overrides=[  # `-p max_rate:=20` is an INTEGER
        Parameter('max_rate', value=20), Parameter('port', value=free_port())])
    try:
        assert viewer.period == pytest.approx(0.05)
        assert viewer.describe_parameter('max_rate').read_only
    finally:
        viewer.destroy_node()


def viridis_pixels(path: Path) -> int:
    """Pixels within a small distance of the speed colour map (its stops interpolated), as particles show."""
    grid = np.linspace(0, 1, len(SPEED_COLOR_STOPS))
    ramp = np.column_stack([np.interp(np.linspace(0, 1, 64), grid, SPEED_COLOR_STOPS[:, c]) for c in range(3)]) * 255
    pixels = np.asarray(Image.open(path).convert('RGB'), float).reshape(-1, 3)
    near = np.zeros(len(pixels), bool)
    for color in ramp:
        near |= np.sum((pixels - color) ** 2, axis=1) < 20.0 ** 2
    return int(near.sum())


def status(browser) -> str:
    return browser.evaluate('document.body.innerText')


def shown_particles(browser) -> int:
    found = re.search(r'(\d+) particles', status(browser))
    return int(found.group(1)) if found else -1


@pytest.mark.slow
def test_the_page_in_headless_chromium_shows_and_tunes_a_running_simulator(client_node, tmp_path):
    from particle_sim.bench.browser import INSTALL_HINT, Browser, chromium_path

    assert chromium_path(), INSTALL_HINT  # make test installs it as root: a missing browser is a red test
    port = free_port()
    simulator = start_node('simulator', '-p', 'scene:=fountain')
    viewer = start_node('viewer', '-p', f'port:={port}')
    try:
        with Browser(1280, 800, timeout=60.0) as browser:
            browser.open(f'http://127.0.0.1:{port}')
            browser.wait_for("document.body.innerText.includes('/simulator running')", timeout=90.0)
            deadline = time.monotonic() + 60.0
            while shown_particles(browser) < 150 and time.monotonic() < deadline:
                time.sleep(0.5)
            browser.evaluate("[...document.querySelectorAll('.mantine-Notification-closeButton')]"
                             ".forEach(b => b.click())")  # the software-WebGL notice
            deadline = time.monotonic() + 30.0  # the page fades the scene in over its first seconds
            while (running_pixels := viridis_pixels(browser.screenshot(tmp_path / 'viewer.png'))) < 2000:
                assert time.monotonic() < deadline, f'{running_pixels} pixels of particle colours'
                time.sleep(1.0)
            if os.environ.get('PARTICLE_SIM_SCREENSHOT'):  # the README's picture: this screenshot
                shutil.copy(tmp_path / 'viewer.png', os.environ['PARTICLE_SIM_SCREENSHOT'])

            browser.fill('blend', '0.25')  # a change in the page reaches the simulator
            deadline = time.monotonic() + 20.0
            while ros2_param_get(client_node, '/simulator', 'blend') != 0.25:
                assert time.monotonic() < deadline, 'blend never became 0.25'
                time.sleep(0.2)
            browser.fill('k [m^3/s^2]', '-3')  # a refusal comes back with its reason
            browser.wait_for("document.body.innerText.includes('k refused: Parameter k out of range')")
            assert ros2_param_get(client_node, '/simulator', 'k') >= 0
            assert ros2_param_set(client_node, '/simulator', 'blend', '0.5').successful  # set elsewhere
            browser.wait_for("[...document.querySelectorAll('input')].some(i => i.value === '0.5')")

            browser.click('pause')
            browser.wait_for("document.body.innerText.includes('pause: paused')")
            assert call(client_node, Trigger, '/simulator/pause', Trigger.Request()).message == 'already paused'
            browser.click('clear')
            browser.wait_for("document.body.innerText.includes('clear: removed')")
            deadline = time.monotonic() + 20.0
            while shown_particles(browser) != 0:
                assert time.monotonic() < deadline, status(browser)
                time.sleep(0.3)
            time.sleep(1.0)
            cleared_pixels = viridis_pixels(browser.screenshot(tmp_path / 'cleared.png'))
            assert cleared_pixels < running_pixels / 10, (cleared_pixels, running_pixels)

            interrupt(simulator)  # the simulator goes: the page says so, then finds its next run
            browser.wait_for("document.body.innerText.includes('/simulator: not found')", timeout=30.0)
            simulator = start_node('simulator', '-p', 'scene:=fountain')
            browser.wait_for("document.body.innerText.includes('/simulator running')", timeout=90.0)
            browser.click('pause')
            browser.wait_for("document.body.innerText.includes('pause: paused')")
    finally:
        code, output = interrupt(viewer)
        interrupt(simulator)
    assert code == 0 and 'new instance' in output and 'refused k' in output, output
