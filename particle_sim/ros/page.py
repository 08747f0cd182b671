"""The viewer's web page on viser: the scene (particles, obstacle, generator, field curve), a parameter panel
built from a node's parameter descriptors, the control buttons and a status line.

The page knows no rclpy: the viewer node hands it plain values and descriptors, and it hands back what the
user asked for through ``on_set(name, value)`` and ``on_control(name)``. viser calls those from its own
threads; the node takes them up on its executor.
"""
from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import yaml

from .markers import LINE_STRIP, SPHERE, SPHERE_LIST, MarkerSpec

CONTROLS = ('pause', 'resume', 'step', 'reset', 'clear')
HIDDEN = {'use_sim_time', 'start_type_description_service'}  # rclpy's own, nothing to tune in a simulation
MAX_SLIDER_SPAN = 100.0  # a wider range (k: 0 to 1e6) gets a number field: a slider could not hit 5 in it
MAX_CURVE_HANDLES = 64  # a longer curve is drawn but has no draggable points (say so on the page)
MAX_RADIUS_GROUPS = 8  # viser draws one size per cloud: more distinct radii are drawn at their groups' medians
FLOAT16_ABOVE = 20_000  # particles beyond which positions travel as float16 (1 mm in 1 m, 8 mm at 10 m)
VIEW_DIRECTION = np.array([0.3, 0.25, 1.0])  # the camera looks from the front (+z), a little right and above
POINTS_NOTE = '(flat x, y, z triples)'  # the descriptors of curve parameters end so (descriptors.descriptor)
# rcl_interfaces ParameterType codes
BOOL, INTEGER, DOUBLE, STRING, DOUBLE_ARRAY, STRING_ARRAY = 1, 2, 3, 4, 8, 9


def unit_of(description: str) -> str:
    """The unit a descriptor's text names ('... [m/s]; allowed: ...'), or ''."""
    found = re.search(r'\[([^\]]+)\]; allowed', description)
    return found.group(1) if found else ''


def slider_step(low: float, high: float) -> float:
    """A round step of about a thousandth of the range (0.001 for [0, 1])."""
    return 10.0 ** math.floor(math.log10((high - low) / 1000.0))


def parse_list(text: str, name: str, kind: int) -> list:
    """A text field's list, typed as the parameter is; ValueError names the parameter and what was expected."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f'{name}: not a YAML list ({error.__class__.__name__})') from None
    if not isinstance(value, list):
        raise ValueError(f'{name}: expected a list like [0.0, 1.0, 2.0], got {text!r}')
    if kind == STRING_ARRAY:
        return [str(v) for v in value]
    flat = np.ravel(np.asarray(value, dtype=object))  # [[x, y, z], ...] is taken as the flat triples too
    try:
        return [float(v) for v in flat]
    except (TypeError, ValueError):
        raise ValueError(f'{name}: expected numbers, got {text!r}') from None


def list_text(value: Any) -> str:
    """A list as a text field shows it: one YAML flow line, rounded to what a person reads."""
    return '[' + ', '.join(f'{v:.6g}' if isinstance(v, float) else str(v) for v in value) + ']'


class Page:
    """One viser server: what every browser connected to it sees, and the callbacks of what it asks."""

    def __init__(self, host: str, port: int, title: str, on_set: Callable[[str, Any], None],
                 on_control: Callable[[str], None]) -> None:
        try:
            import viser
        except ImportError:
            raise ImportError('the viewer needs viser: pip install -r requirements-pip.txt (or pip install viser)') \
                from None
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        self.server.scene.set_up_direction('+y')  # as render's front view (x, y): the shipped scenes rise in y
        self.on_set, self.on_control = on_set, on_control
        gui = self.server.gui
        self.status = gui.add_markdown('**starting**')
        self.curve_note = gui.add_markdown('')
        with gui.add_folder('Controls'):
            self.buttons = {name: gui.add_button(name) for name in CONTROLS}
        for name, button in self.buttons.items():
            button.on_click(functools.partial(self._clicked, name=name))
        self.message = gui.add_markdown('')
        self.panel_folder: Any = None
        self.widgets: dict[str, Any] = {}
        self.kinds: dict[str, int] = {}
        self.curve_name: str | None = None
        self.curve_handles: list[Any] = []
        self.dragging = False
        self.particle_nodes: list[Any] = []
        self.marker_keys: dict[str, tuple] = {}
        self.camera_set = False

    @property
    def port(self) -> int:
        return self.server.get_port()

    def close(self) -> None:
        self.server.stop()

    # -- status ----------------------------------------------------------------------------------------------

    def show_status(self, text: str) -> None:
        if self.status.content != text:
            self.status.content = text

    def show_message(self, text: str, error: bool = False) -> None:
        """The outcome of the last change or button, on the panel; an error also as a notification."""
        self.message.content = text
        if error:
            for client in self.server.get_clients().values():
                client.add_notification('refused', text, color='red', auto_close_seconds=8.0)

    def enable(self, enabled: bool) -> None:
        """Controls and panel usable only while the target is there."""
        for button in self.buttons.values():
            button.disabled = not enabled
        for name, widget in self.widgets.items():
            widget.disabled = not enabled or self.kinds.get(name) is None

    def _clicked(self, event: Any, *, name: str) -> None:
        if event.client is not None:
            self.on_control(name)

    # -- the parameter panel ---------------------------------------------------------------------------------

    def build_panel(self, descriptors: list, values: dict) -> None:
        """Widgets for the parameters, from their descriptors (type, range, unit, read-only): sliders within a
        narrow range, number fields within a wide one, a checkbox, a dropdown of the allowed strings, text for
        lists. ``values`` maps each name to its current value. Replaces the panel a previous target had."""
        if self.panel_folder is not None:
            self.panel_folder.remove()
        self._remove_curve_handles()
        self.widgets, self.kinds, self.curve_name = {}, {}, None
        gui = self.server.gui
        shown = sorted((d for d in descriptors if d.name not in HIDDEN and d.name in values),
                       key=lambda d: (d.read_only, d.name))
        self.panel_folder = gui.add_folder('Parameters')
        with self.panel_folder:
            for d in shown:
                widget = self._widget(d, values[d.name])
                if widget is None:
                    continue
                self.widgets[d.name] = widget
                if not d.read_only:
                    self.kinds[d.name] = d.type
                    widget.on_update(functools.partial(self._changed, name=d.name))
                if d.type == DOUBLE_ARRAY and d.description.endswith(POINTS_NOTE) and self.curve_name is None:
                    self.curve_name = d.name
        if self.curve_name is not None:
            self._add_curve_handles(values[self.curve_name])

    def _widget(self, d: Any, value: Any) -> Any:
        gui, unit = self.server.gui, unit_of(d.description)
        label = f'{d.name} [{unit}]' if unit else d.name
        hint = d.description or None
        options: dict[str, Any] = {'hint': hint, 'disabled': bool(d.read_only)}
        if d.type in (DOUBLE, INTEGER):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return None  # not set: nothing to show a number of
            ranges = list(d.floating_point_range) + list(d.integer_range)
            low, high = (ranges[0].from_value, ranges[0].to_value) if ranges else (None, None)
            integer = d.type == INTEGER
            if low is not None and high is not None and high - low <= MAX_SLIDER_SPAN and high > low:
                step = 1 if integer else slider_step(low, high)
                return gui.add_slider(label, low, high, step, value, **options)
            return gui.add_number(label, value, min=low, max=high, step=1 if integer else None, **options)
        if d.type == BOOL:
            return gui.add_checkbox(label, bool(value), **options)
        if d.type == STRING and d.additional_constraints.startswith('one of: '):
            choices = d.additional_constraints[len('one of: '):].split(', ')
            return gui.add_dropdown(label, choices, initial_value=value if value in choices else choices[0],
                                    **options)
        if d.type == STRING:
            return gui.add_text(label, str(value), **options)
        if isinstance(value, (list, tuple)):
            return gui.add_text(label, list_text(value), **options)
        return None

    def _changed(self, event: Any, *, name: str) -> None:
        """A change made in the page (not one this page showed from elsewhere): typed, then handed on."""
        if event.client is None:
            return
        kind, value = self.kinds[name], event.target.value
        try:
            if kind == DOUBLE:
                value = float(value)
            elif kind == INTEGER:
                value = int(round(value))
            elif kind not in (BOOL, STRING):
                value = parse_list(value, name, kind)
        except ValueError as error:
            self.show_message(str(error), error=True)
            return
        self.on_set(name, value)

    def show_value(self, name: str, value: Any) -> None:
        """A value the target has now (set here or elsewhere: the controller, param set)."""
        widget = self.widgets.get(name)
        if widget is None:
            return
        widget.value = list_text(value) if isinstance(value, (list, tuple)) else value
        if name == self.curve_name and not self.dragging:
            self._place_curve_handles(value)

    # -- the draggable curve ---------------------------------------------------------------------------------

    def _add_curve_handles(self, flat: list) -> None:
        points = np.reshape(np.asarray(flat, float), (-1, 3))
        if len(points) > MAX_CURVE_HANDLES:
            self.curve_note.content = (f'{self.curve_name}: {len(points)} points, more than the '
                                      f'{MAX_CURVE_HANDLES} that get handles: edit it in the panel')
            return
        size = float(np.ptp(points, axis=0).max()) if len(points) > 1 else 1.0
        for index, point in enumerate(points):
            handle = self.server.scene.add_transform_controls(
                f'/curve_handles/{index}', scale=max(0.15 * size, 0.1), position=tuple(point),
                disable_rotations=True, depth_test=False)
            handle.on_update(functools.partial(self._dragged, index=index))
            self.curve_handles.append(handle)

    def _remove_curve_handles(self) -> None:
        for handle in self.curve_handles:
            handle.remove()
        self.curve_handles = []

    def _place_curve_handles(self, flat: list) -> None:
        points = np.reshape(np.asarray(flat, float), (-1, 3))
        if len(points) != len(self.curve_handles):
            self._remove_curve_handles()
            self._add_curve_handles(flat)
            return
        for handle, point in zip(self.curve_handles, points):
            handle.position = tuple(point)

    def _dragged(self, event: Any, *, index: int) -> None:
        """While a point is dragged the curve follows on the page; its release sets the curve parameter."""
        self.dragging = event.phase != 'end'
        points = np.array([h.position for h in self.curve_handles], float)
        self._draw_curve(points, (51, 230, 255))
        if event.phase == 'end' and self.curve_name is not None:
            self.on_set(self.curve_name, [float(c) for c in points.reshape(-1)])

    # -- the scene -------------------------------------------------------------------------------------------

    def show_particles(self, positions: np.ndarray, colors: np.ndarray, radii: np.ndarray | None,
                       default_radius: float) -> None:
        """Particles as circles of their diameter, one point cloud per radius group, replaced at once."""
        groups = radius_groups(radii, default_radius)
        precision: Literal['float16', 'float32'] = 'float16' if len(positions) > FLOAT16_ABOVE else 'float32'
        with self.server.atomic():
            for index, (radius, rows) in enumerate(groups):
                points = positions if rows is None else positions[rows]
                point_colors = colors if rows is None or colors.ndim == 1 else colors[rows]
                if index < len(self.particle_nodes) and self.particle_nodes[index].precision == precision:
                    node = self.particle_nodes[index]
                    node.points, node.colors, node.point_size = points, point_colors, 2.0 * radius
                else:
                    node = self.server.scene.add_point_cloud(
                        f'/particles/{index}', points, point_colors, point_size=2.0 * radius, point_shape='circle',
                        precision=precision)
                    self.particle_nodes[index:index + 1] = [node]
            for node in self.particle_nodes[len(groups):]:
                node.remove()
            del self.particle_nodes[len(groups):]
        self.server.flush()  # out now, not after viser's 1/60 s window: a frame waiting there is replaced

    def aim(self, points: np.ndarray) -> None:
        """Point every camera (and a page opened later) at ``points`` from outside them, once: a person may
        move it afterwards."""
        low, high = np.percentile(points, [1, 99], axis=0)
        center, size = (low + high) / 2, float(max(np.max(high - low), 1.0))
        position = center + VIEW_DIRECTION * 1.4 * size
        self.server.initial_camera.look_at, self.server.initial_camera.position = tuple(center), tuple(position)
        for client in self.server.get_clients().values():
            client.camera.look_at, client.camera.position = tuple(center), tuple(position)
        self.camera_set = True

    def show_markers(self, specs: list[MarkerSpec]) -> None:
        """Obstacle, generator and curve from the scene markers; a marker that went away goes from the page."""
        seen = set()
        for spec in specs:
            if spec.type == SPHERE and spec.ns in ('obstacle', 'generator'):
                key = (tuple(spec.position), tuple(spec.scale), tuple(np.round(spec.color, 4)))
                seen.add(spec.ns)
                if self.marker_keys.get(spec.ns) != key:
                    self.marker_keys[spec.ns] = key
                    color = np.round(255 * np.asarray(spec.color[:3])).astype(np.uint8)
                    self.server.scene.add_icosphere(f'/{spec.ns}', radius=spec.scale[0] / 2, color=color,
                                                    position=tuple(spec.position),
                                                    opacity=None if spec.color[3] >= 1 else float(spec.color[3]))
            elif spec.type == LINE_STRIP and spec.ns == 'field_curve' and len(spec.points) > 1:
                seen.add(spec.ns)
                curve_key: tuple = (spec.points.tobytes(),)
                if self.marker_keys.get(spec.ns) != curve_key and not self.dragging:
                    self.marker_keys[spec.ns] = curve_key
                    self._draw_curve(np.array(spec.points), tuple(int(255 * c) for c in spec.color[:3]))
        for ns in set(self.marker_keys) - seen:
            del self.marker_keys[ns]
            self.server.scene.remove_by_name(f'/{ns}')

    def _draw_curve(self, points: np.ndarray, color: tuple) -> None:
        segments = np.stack([points[:-1], points[1:]], axis=1)
        self.server.scene.add_line_segments('/field_curve', segments, color, thickness=3.0,
                                            thickness_units='screen')


def radius_groups(radii: np.ndarray | None, default_radius: float) -> list[tuple[float, np.ndarray | None]]:
    """(radius, rows) to draw: one group (rows None: all) when all radii are equal, one per distinct radius up
    to MAX_RADIUS_GROUPS, else that many groups by quantile, each drawn at its median radius."""
    if radii is None or len(radii) == 0 or radii.min() == radii.max():
        return [(float(radii[0]) if radii is not None and len(radii) else default_radius, None)]
    distinct = np.unique(radii)
    if len(distinct) <= MAX_RADIUS_GROUPS:
        return [(float(r), np.flatnonzero(radii == r)) for r in distinct]
    edges = np.quantile(radii, np.linspace(0, 1, MAX_RADIUS_GROUPS + 1)[1:-1])
    group = np.searchsorted(edges, radii, side='right')
    return [(float(np.median(radii[group == g])), np.flatnonzero(group == g))
            for g in range(MAX_RADIUS_GROUPS) if np.any(group == g)]


def scene_points(specs: list[MarkerSpec], positions: np.ndarray | None) -> np.ndarray:
    """Points that span the scene: the spheres' extremes, the curve's vertices and the particles."""
    parts = [np.zeros((1, 3))] if positions is None or not len(positions) else [np.asarray(positions, float)]
    for spec in specs:
        if spec.type == SPHERE and spec.ns in ('obstacle', 'generator'):
            parts.append(np.asarray(spec.position) + np.vstack([np.eye(3), -np.eye(3)]) * spec.scale[0] / 2)
        elif spec.type == LINE_STRIP:
            parts.append(spec.points)
    return np.concatenate(parts)


def marker_particles(specs: list[MarkerSpec]) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Positions, uint8 colours and radii of the SPHERE_LIST particles in markers (a simulator publishing
    markers only), or None when they carry none."""
    lists = [s for s in specs if s.type == SPHERE_LIST and s.ns == 'particles']
    if not lists:
        return None
    positions = np.concatenate([s.points for s in lists]).astype(np.float32)
    colors = np.concatenate([np.clip(s.colors[:, :3] * 255 + 0.5, 0, 255) if len(s.colors) else
                             np.full((len(s.points), 3), 255.0 * np.asarray(s.color[:3])) for s in lists])
    radii = np.concatenate([np.full(len(s.points), s.scale[0] / 2) for s in lists])
    return positions, colors.astype(np.uint8), radii
