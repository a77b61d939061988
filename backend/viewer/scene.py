"""The 3D view of one drive: a viser server with road, car, gauges and strip charts.

Coordinates: viser's world, +Z up, +X the driving direction, +Y to the left; metres, radians.
The car stays at the origin and the world scrolls under it (a *treadmill*): every piece of
scenery repeats with the period :data:`WORLD_PERIOD_M`, and the one ``/world`` frame is moved
to ``-(distance mod period)``, so the scene is finite yet endless and the chase camera needs no
per-frame updates. Moving nodes (3): ``/world``, the body's pitch frame ``/car/body`` (pitch
about the centre of gravity, positive pitch = nose up, plus heave) and the wheels' spokes, one
batched mesh whose eight instances turn with the wheel speed. Everything else is static: lane
markings (≤ 40 m pieces), roadside posts and trees are each one batched mesh.

Update rates: the scene at every :meth:`DriveViewer.update` (the drive's viewer feed calls it
at ``backend.drive.session.VIEWER_HZ``, 30 Hz, with the newest state), gauges every
:data:`GAUGE_PERIOD_S` of simulated time (10 Hz; the drive page shows speed and pedals at its
own frame rate), strip charts every :data:`CHART_PERIOD_S` (5 Hz, sampled every
:data:`CHART_SAMPLE_S`, 20 Hz) over the last :data:`CHART_WINDOW_S` s. Wheels turn by the
model's wheel speed times the simulated time since the previous update; they are drawn with
the vehicle's own rolling radius and wheelbase (``tire.radius_m`` and
``vehicle.wheelbase_m`` of its parameters, given when the viewer is built), so a wheel's rim
moves with the road under it. While no browser is connected an update keeps only the time
history (wheel angle, chart samples) and sends nothing: a drive nobody watches in 3D (the
evaluator's page shows its own driver's-eye view, or the tab is closed) costs the viewer host
next to nothing; the first update after a client connects shows the scene, gauges and charts
as they are then (viser has given the new client the scene as last sent).
Cameras: *chase* (behind and above, fixed relative to the car) or *driver's eye* (moves with
the body, so pitch tilts the view), selected in the panel. In the driver's eye the cabin and
roof boxes are hidden and a dashboard silhouette shown: the view is from the seat over the
bonnet, not from inside a box. (Sessions with visual motion cueing draw their own driver's-eye
view in the evaluator page, frontend/drive/eyeview.js, at the display's frame rate.)

Panel: the speedometer and the pedals always, and for a conventional car its tachometer with
the engaged gear (what its driver sees); with ``engineering_readouts`` (admin replays, or a
session that shows them) also the objective readouts of the vehicle's powertrain
(acceleration, jerk and, for the fuel cell vehicle, motor torque, fuel cell and battery power,
state of charge; for the conventional one engine torque, converter slip and fuel flow) and the
speed, acceleration and jerk strip charts. Readouts of the other powertrain are never shown.
Without engineering readouts the panel shows what a driver sees, so a blinded evaluator asked
to rate jerk cannot read it off a gauge.
"""

from __future__ import annotations

import contextlib
import logging
import math
import secrets
import threading
from collections.abc import Iterator

import numpy as np
import viser
import viser.uplot

from sim_core.layout import STATE_INDEX

log = logging.getLogger(__name__)

GAUGE_PERIOD_S = 0.1
CHART_PERIOD_S = 0.2
CHART_SAMPLE_S = 0.05  # strip charts sampled at 20 Hz
CHART_WINDOW_S = 10.0
WORLD_PERIOD_M = 240.0
SCENERY_FROM_M = -300.0
SCENERY_TO_M = 1100.0
LANE_WIDTH_M = 3.75
MARKING_WIDTH_M = 0.15
DASH_M, DASH_PERIOD_M = 4.0, 12.0
EDGE_PIECE_M = 40.0
POST_SPACING_M = 20.0
TREE_SPACING_M = 30.0
CG_HEIGHT_M = 0.55  # visual pitch pivot above the road
# the grass lies this far below the road's surface (z = 0): with a few centimetres the depth
# buffer of some GPUs (and software WebGL) drew the grass over the whole road at some view
# sizes; posts and tree trunks reach down to it
GROUND_DROP_M = 0.3
TRACK_M = 1.58
CHASE_EYE = (-7.5, 0.0, 2.7)
CHASE_TARGET = (5.0, 0.0, 0.9)
DRIVER_EYE_BODY = (-0.35, 0.38, 0.72)  # relative to the pitch pivot, in the body frame
DRIVER_LOOK_BODY = (30.0, 0.38, -0.2)
CAMERAS = ("Chase", "Driver's eye")
POWERTRAINS = ("fcv", "conventional")
TACHO_MAX_RPM = 8000.0
SKY_RGB = (186, 214, 240)
_I = STATE_INDEX
_rich_lock = threading.Lock()


@contextlib.contextmanager
def _quiet_viser() -> Iterator[None]:
    """Silence viser's rich banners ("HTTP … Websocket …", "Server stopped") for this block."""
    import rich

    with _rich_lock:  # get_console() makes the global console on first use: not twice at once
        console = rich.get_console()
        before = console.quiet
        console.quiet = True
        try:
            yield
        finally:
            console.quiet = before


def _about_y(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``angle_rad`` about +Y (moves +X towards -Z)."""
    return (math.cos(angle_rad / 2.0), 0.0, math.sin(angle_rad / 2.0), 0.0)


def _box_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit cube centred at the origin (vertices, faces), outward winding."""
    v = np.array(
        [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=np.float32
    )
    f = np.array(
        [
            [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
            [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
        ],
        dtype=np.uint32,
    )  # fmt: skip
    return v, f


def _cone_mesh(sides: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A unit cone: base radius 1 at z = 0, apex at z = 1 (vertices, faces)."""
    angles = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros(sides)], axis=1)
    v = np.vstack([ring, [[0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0]]]).astype(np.float32)
    apex, centre = sides, sides + 1
    faces = [[i, (i + 1) % sides, apex] for i in range(sides)]
    faces += [[(i + 1) % sides, i, centre] for i in range(sides)]
    return v, np.asarray(faces, dtype=np.uint32)


def _span(spacing_m: float, offset_m: float = 0.0) -> np.ndarray:
    """Positions along the road every ``spacing_m`` (a divisor of the period) over the scenery."""
    first = math.ceil((SCENERY_FROM_M - offset_m) / spacing_m)
    last = math.floor((SCENERY_TO_M - offset_m) / spacing_m)
    return offset_m + spacing_m * np.arange(first, last + 1, dtype=np.float64)


def _speed_dial_svg(speed_kph: float, cruise: bool) -> str:
    """A 0–200 km/h speedometer as inline SVG (needle sweeps 240° clockwise)."""
    value = min(max(speed_kph, 0.0), 200.0)
    angle = math.radians(210.0 - 240.0 * value / 200.0)
    nx, ny = 60 + 44 * math.cos(angle), 60 - 44 * math.sin(angle)
    ticks = []
    for k in range(0, 201, 20):
        a = math.radians(210.0 - 240.0 * k / 200.0)
        x1, y1 = 60 + 50 * math.cos(a), 60 - 50 * math.sin(a)
        x2, y2 = 60 + 56 * math.cos(a), 60 - 56 * math.sin(a)
        ticks.append(f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}"/>')
    badge = '<text x="60" y="100" class="c">CRUISE</text>' if cruise else ""
    return (
        '<svg viewBox="0 0 120 112" width="100%" height="150" role="img" '
        f'aria-label="speed {value:.0f} km/h" style="font-family:sans-serif">'
        "<style>.c{font-size:9px;fill:#1971c2;text-anchor:middle;font-weight:bold}</style>"
        '<circle cx="60" cy="60" r="57" fill="#1e1e24"/>'
        f'<g stroke="#ddd" stroke-width="2">{"".join(ticks)}</g>'
        f'<line x1="60" y1="60" x2="{nx:.1f}" y2="{ny:.1f}" stroke="#fa5252" stroke-width="3" '
        'stroke-linecap="round"/><circle cx="60" cy="60" r="4" fill="#fa5252"/>'
        f'<text x="60" y="86" fill="#fff" font-size="18" text-anchor="middle" '
        f'class="speed">{value:.0f}</text>'
        '<text x="60" y="96" fill="#aaa" font-size="7" text-anchor="middle">km/h</text>'
        f"{badge}</svg>"
    )


def _tachometer_svg(engine_rpm: float, gear: int, rpm_max: float = TACHO_MAX_RPM) -> str:
    """A 0–``rpm_max`` tachometer (×1000 rpm, needle sweeps 240° clockwise) with the engaged
    gear in its centre, as inline SVG."""
    value = min(max(engine_rpm, 0.0), rpm_max)
    angle = math.radians(210.0 - 240.0 * value / rpm_max)
    nx, ny = 60 + 44 * math.cos(angle), 60 - 44 * math.sin(angle)
    marks = []
    for k in range(0, int(rpm_max / 1000) + 1):
        a = math.radians(210.0 - 240.0 * k * 1000 / rpm_max)
        x1, y1 = 60 + 50 * math.cos(a), 60 - 50 * math.sin(a)
        x2, y2 = 60 + 56 * math.cos(a), 60 - 56 * math.sin(a)
        tx, ty = 60 + 40 * math.cos(a), 60 - 40 * math.sin(a) + 3
        marks.append(f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}"/>')
        marks.append(f'<text x="{tx:.1f}" y="{ty:.1f}" class="t">{k}</text>')
    return (
        '<svg viewBox="0 0 120 112" width="100%" height="130" role="img" '
        f'aria-label="engine {value:.0f} rpm, gear {gear}" style="font-family:sans-serif">'
        "<style>.t{font-size:7px;fill:#ccc;text-anchor:middle;stroke:none}</style>"
        '<circle cx="60" cy="60" r="57" fill="#1e1e24"/>'
        f'<g stroke="#ddd" stroke-width="2">{"".join(marks)}</g>'
        f'<line x1="60" y1="60" x2="{nx:.1f}" y2="{ny:.1f}" stroke="#fa5252" stroke-width="3" '
        'stroke-linecap="round"/><circle cx="60" cy="60" r="4" fill="#fa5252"/>'
        f'<text x="60" y="86" fill="#fff" font-size="14" text-anchor="middle" '
        f'class="rpm">{value:.0f} rpm</text>'
        f'<text x="60" y="100" fill="#aaa" font-size="9" text-anchor="middle" '
        f'class="gear">Gear {gear}</text></svg>'
    )


def _values_rows(x: np.ndarray, jerk_mps3: float, powertrain: str) -> list[tuple[str, str]]:
    """The engineering readouts of a ``powertrain`` vehicle: (name, value with unit)."""
    rows = [
        ("Acceleration", f"{x[_I['accel_mps2']]:+.2f} m/s²"),
        ("Jerk", f"{jerk_mps3:+.1f} m/s³"),
    ]
    if powertrain == "conventional":
        slip_rpm = x[_I["converter_slip_radps"]] * 30.0 / math.pi
        rows += [
            ("Engine torque", f"{x[_I['engine_torque_Nm']]:+.0f} N·m"),
            ("Converter slip", f"{slip_rpm:+.0f} rpm"),
            ("Fuel flow", f"{x[_I['fuel_flow_kgps']] * 1e3:.2f} g/s"),
        ]
    else:
        rows += [
            ("Motor torque", f"{x[_I['motor_torque_Nm']]:+.0f} N·m"),
            ("Fuel cell power", f"{x[_I['fc_power_W']] / 1e3:.1f} kW"),
            ("Battery power", f"{x[_I['battery_power_W']] / 1e3:+.1f} kW"),
            ("Battery SOC", f"{x[_I['battery_soc']] * 100:.1f} %"),
        ]
    return rows


def _values_html(x: np.ndarray, jerk_mps3: float, powertrain: str = "fcv") -> str:
    rows = _values_rows(x, jerk_mps3, powertrain)
    cells = "".join(
        f'<tr><td>{k}</td><td style="text-align:right;font-variant-numeric:tabular-nums">'
        f"{v}</td></tr>"
        for k, v in rows
    )
    return f'<table style="width:100%;font-size:0.85em">{cells}</table>'


class DriveViewer:
    """A viser server on a free loopback port showing one drive; :meth:`update` per frame.

    ``url_key`` is the random capability in the viewer's URL (``/viewer/<key>/``); the proxy
    maps it to :attr:`port`. Construct and stop it off the web event loop.
    """

    def __init__(
        self,
        title: str = "FCV drive",
        *,
        wheelbase_m: float,
        wheel_radius_m: float,
        engineering_readouts: bool = True,
        powertrain: str = "fcv",
    ) -> None:
        if powertrain not in POWERTRAINS:
            allowed = ", ".join(POWERTRAINS)
            raise ValueError(f"powertrain must be one of {allowed}, got {powertrain!r}")
        self.url_key = secrets.token_urlsafe(16)
        self.wheelbase_m = wheelbase_m
        self.wheel_radius_m = wheel_radius_m
        self.engineering_readouts = engineering_readouts
        self.powertrain = powertrain
        with _quiet_viser():
            self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.port = self.server.get_port()
        self._camera = CAMERAS[0]
        self._last_t: float | None = None
        self._next_sample_t = self._next_gauge_t = self._next_chart_t = 0.0
        self._wheel_angle = 0.0
        n = round(CHART_WINDOW_S / CHART_SAMPLE_S)
        self._chart = np.full((4, n), np.nan)
        self._chart_len = 0
        self._stopped = False
        self._build_scene()
        self._build_gui(title)
        self.server.on_client_connect(self._on_connect)
        # the browsers connected, counted by their websockets: viser's own get_clients() counts
        # a browser only from its first camera message, which its client sends once the view
        # has changed; a view waiting for that to send its updates would never be drawn.
        # (viser 1.1.1, pinned: the connection-level callbacks of its websocket server; they
        # run on viser's event loop, update() only reads the set)
        self._sockets: set[int] = set()
        sockets = self.server._websock_server
        sockets.on_client_connect(lambda conn: self._sockets.add(conn.client_id))
        sockets.on_client_disconnect(lambda conn: self._sockets.discard(conn.client_id))

    # ---- set-up -------------------------------------------------------------------------
    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        sky = np.linspace([120, 170, 225], [226, 236, 246], 64).astype(np.uint8)
        scene.set_background_image(np.repeat(sky[:, None, :], 4, axis=1))
        scene.configure_fog(150.0, 900.0, color=SKY_RGB)
        # shadow maps are the costliest part of a frame under software WebGL; off by default
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        self.server.initial_camera.position = CHASE_EYE
        self.server.initial_camera.look_at = CHASE_TARGET
        self.world = scene.add_frame("/world", show_axes=False)
        length = SCENERY_TO_M - SCENERY_FROM_M
        middle = (SCENERY_TO_M + SCENERY_FROM_M) / 2.0
        road_y = LANE_WIDTH_M / 2.0  # the car drives in the right lane at y = 0
        scene.add_box(
            "/world/ground",
            dimensions=(length, 400.0, 0.1),
            color=(118, 158, 92),
            position=(middle, 0.0, -GROUND_DROP_M - 0.05),
            cast_shadow=False,
        )
        scene.add_box(
            "/world/road",
            dimensions=(length, 2 * LANE_WIDTH_M + 1.0, 0.04),
            color=(72, 74, 80),
            position=(middle, road_y, -0.02),
            cast_shadow=False,
        )
        box_v, box_f = _box_mesh()
        dashes = _span(DASH_PERIOD_M)
        edges = _span(EDGE_PIECE_M, EDGE_PIECE_M / 2.0)
        left_edge, right_edge = road_y + LANE_WIDTH_M - 0.1, road_y - LANE_WIDTH_M + 0.1
        positions = np.concatenate(
            [
                np.stack([dashes, np.full_like(dashes, road_y), np.full_like(dashes, 0.003)], 1),
                np.stack([edges, np.full_like(edges, left_edge), np.full_like(edges, 0.003)], 1),
                np.stack([edges, np.full_like(edges, right_edge), np.full_like(edges, 0.003)], 1),
            ]
        )
        scales = np.concatenate(
            [
                np.tile([DASH_M, MARKING_WIDTH_M, 0.006], (len(dashes), 1)),
                np.tile([EDGE_PIECE_M - 0.3, MARKING_WIDTH_M, 0.006], (2 * len(edges), 1)),
            ]
        )
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (len(positions), 1))
        scene.add_batched_meshes_simple(
            "/world/markings",
            box_v,
            box_f,
            batched_wxyzs=identity,
            batched_positions=positions,
            batched_scales=scales,
            batched_colors=(245, 245, 240),
            lod="off",
            flat_shading=True,
            cast_shadow=False,
        )
        posts = _span(POST_SPACING_M)
        z = (1.0 - GROUND_DROP_M) / 2.0  # 1 m above the road, down to the grass
        post_pos = np.concatenate(
            [
                np.stack([posts, np.full_like(posts, right_edge - 1.2), np.full_like(posts, z)], 1),
                np.stack([posts, np.full_like(posts, left_edge + 1.2), np.full_like(posts, z)], 1),
            ]
        )
        post_colors = np.tile([[250, 250, 250], [230, 60, 50]], (len(post_pos) // 2 + 1, 1))
        scene.add_batched_meshes_simple(
            "/world/posts",
            box_v,
            box_f,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(post_pos), 1)),
            batched_positions=post_pos,
            batched_scales=np.tile([0.12, 0.12, 1.0 + GROUND_DROP_M], (len(post_pos), 1)),
            batched_colors=post_colors[: len(post_pos)].astype(np.uint8),
            lod="off",
            flat_shading=True,
        )
        self._add_trees(road_y)
        self._add_car()

    def _add_trees(self, road_y: float) -> None:
        """Two rows of trees each side, varied in size and set-back, periodic with the world."""
        scene = self.server.scene
        rng = np.random.default_rng(7)
        per_period = int(WORLD_PERIOD_M / TREE_SPACING_M)
        jitter = rng.uniform(-6.0, 6.0, (4, per_period))
        sizes = rng.uniform(0.7, 1.4, (4, per_period))
        setbacks = (-(LANE_WIDTH_M + 9.0), -(LANE_WIDTH_M + 22.0), 2 * LANE_WIDTH_M + 9.0, 40.0)
        xs = _span(TREE_SPACING_M)
        index = np.round(xs / TREE_SPACING_M).astype(int) % per_period
        crowns, trunks, scale_c, scale_t = [], [], [], []
        for row, setback in enumerate(setbacks):
            y = road_y + setback + jitter[row, index] * (0.5 if abs(setback) < 20 else 1.0)
            s = sizes[row, index]
            x = xs + jitter[(row + 1) % 4, index]
            crowns.append(np.stack([x, y, 1.6 * s], 1))
            trunks.append(np.stack([x, y, 0.8 * s - GROUND_DROP_M / 2], 1))
            scale_c.append(np.stack([1.8 * s, 1.8 * s, 5.0 * s], 1))
            scale_t.append(np.stack([0.35 * s, 0.35 * s, 1.6 * s + GROUND_DROP_M], 1))
        cone_v, cone_f = _cone_mesh()
        box_v, box_f = _box_mesh()
        crown_pos, trunk_pos = np.concatenate(crowns), np.concatenate(trunks)
        shades = rng.integers(0, 40, (len(crown_pos), 1))
        crown_colors = np.clip(np.array([[46, 110, 52]]) + shades - 20, 0, 255).astype(np.uint8)
        scene.add_batched_meshes_simple(
            "/world/tree_crowns",
            cone_v,
            cone_f,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(crown_pos), 1)),
            batched_positions=crown_pos,
            batched_scales=np.concatenate(scale_c),
            batched_colors=crown_colors,
            lod="off",
            flat_shading=True,
        )
        scene.add_batched_meshes_simple(
            "/world/tree_trunks",
            box_v,
            box_f,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(trunk_pos), 1)),
            batched_positions=trunk_pos,
            batched_scales=np.concatenate(scale_t),
            batched_colors=(101, 72, 46),
            lod="off",
            flat_shading=True,
        )

    def _add_car(self) -> None:
        scene = self.server.scene
        scene.add_frame("/car", show_axes=False)
        self.body = scene.add_frame("/car/body", show_axes=False, position=(0, 0, CG_HEIGHT_M))
        paint = (200, 30, 40)
        scene.add_box(
            "/car/body/lower", dimensions=(4.6, 1.8, 0.62), color=paint, position=(0, 0, 0.06)
        )
        cabin = scene.add_box(
            "/car/body/cabin",
            dimensions=(2.5, 1.6, 0.55),
            color=(40, 46, 58),
            position=(-0.25, 0, 0.64),
        )
        roof = scene.add_box(
            "/car/body/roof", dimensions=(2.0, 1.5, 0.06), color=paint, position=(-0.35, 0, 0.93)
        )
        dash = scene.add_box(  # the dashboard's silhouette, seen from the driver's seat only
            "/car/body/dash",
            dimensions=(0.3, 1.7, 0.35),
            color=(24, 26, 31),
            position=(0.05, 0, 0.33),
            visible=False,
        )
        self._outside = (cabin, roof)  # hidden in the driver's eye
        self._inside = (dash,)
        for side in (-1.0, 1.0):
            scene.add_box(
                f"/car/body/lamp_{'l' if side > 0 else 'r'}",
                dimensions=(0.05, 0.35, 0.12),
                color=(255, 60, 40),
                position=(-2.31, 0.62 * side, 0.22),
            )
        axle_to_wheel = (1.0 / math.sqrt(2), 1.0 / math.sqrt(2), 0.0, 0.0)  # cylinder Z -> Y
        hubs = []
        radius, half_base = self.wheel_radius_m, self.wheelbase_m / 2
        self.tyres: dict[str, viser.CylinderHandle] = {}
        for name, x, y in (
            ("fl", half_base, TRACK_M / 2),
            ("fr", half_base, -TRACK_M / 2),
            ("rl", -half_base, TRACK_M / 2),
            ("rr", -half_base, -TRACK_M / 2),
        ):
            self.tyres[name] = scene.add_cylinder(
                f"/car/tyre_{name}",
                radius=radius,
                height=0.24,
                color=(25, 25, 28),
                wxyz=axle_to_wheel,
                position=(x, y, radius),
                radial_segments=20,
            )
            outside = 0.125 if y > 0 else -0.125
            hubs += [(x, y + outside, radius)] * 2
        # the spokes of all four wheels (two crossed bars each) are one batched mesh: turning
        # the wheels is one message (their per-instance orientations)
        box_v, box_f = _box_mesh()
        self._spoke_base = np.tile([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]], (4, 1))
        self.spokes = scene.add_batched_meshes_simple(
            "/car/spokes",
            box_v,
            box_f,
            batched_wxyzs=self._spoke_base,
            batched_positions=np.asarray(hubs),
            batched_scales=np.tile([[0.5, 0.02, 0.09], [0.09, 0.02, 0.5]], (4, 1)),
            batched_colors=(205, 205, 210),
            lod="off",
            flat_shading=True,
            cast_shadow=False,
        )

    def _build_gui(self, title: str) -> None:
        gui = self.server.gui
        gui.configure_theme(
            control_layout="floating", control_width="small", show_logo=False,
            show_share_button=False, dark_mode=False,
        )  # fmt: skip
        gui.set_panel_label(title)
        self.camera_select = gui.add_dropdown("Camera", CAMERAS, initial_value=CAMERAS[0])
        self.camera_select.on_update(lambda _event: self._camera_changed())
        shadows = gui.add_checkbox("Shadows", initial_value=False)
        shadows.on_update(
            lambda _event: self.server.scene.configure_default_lights(
                enabled=True, cast_shadow=bool(shadows.value)
            )
        )
        self.speed_dial = gui.add_html(_speed_dial_svg(0.0, False))
        self.tachometer: viser.GuiHtmlHandle | None = None
        if self.powertrain == "conventional":  # a conventional car's driver sees rpm and gear
            self.tachometer = gui.add_html(_tachometer_svg(0.0, 1))
        gui.add_markdown("**Throttle**")
        self.throttle_bar = gui.add_progress_bar(0.0, color="green")
        gui.add_markdown("**Brake**")
        self.brake_bar = gui.add_progress_bar(0.0, color="red")
        self.values: viser.GuiHtmlHandle | None = None
        self.charts: list[viser.GuiUplotHandle] = []
        if not self.engineering_readouts:
            return  # what a driver sees: speed and pedals
        self.values = gui.add_html(_values_html(np.zeros(len(STATE_INDEX)), 0.0, self.powertrain))
        empty = (np.zeros(2), np.zeros(2))
        axis = viser.uplot.Axis(size=44)
        for label, colour in (
            ("speed km/h", "#1971c2"),
            ("accel m/s²", "#2f9e44"),
            ("jerk m/s³", "#e8590c"),
        ):
            self.charts.append(
                gui.add_uplot(
                    data=empty,
                    series=(
                        viser.uplot.Series(label="t s"),
                        viser.uplot.Series(label=label, stroke=colour, width=2),
                    ),
                    scales={"x": viser.uplot.Scale(time=False, auto=True)},
                    axes=(viser.uplot.Axis(), axis),
                    aspect=2.4,
                )
            )

    # ---- cameras ------------------------------------------------------------------------
    def _camera_changed(self) -> None:
        self._camera = str(self.camera_select.value)
        driver = self._camera == CAMERAS[1]
        with self.server.atomic():
            for node in self._outside:
                node.visible = not driver
            for node in self._inside:
                node.visible = driver
        if not driver:
            for client in self.server.get_clients().values():
                self._place_chase(client)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self._camera == CAMERAS[0]:
            self._place_chase(client)

    @staticmethod
    def _place_chase(client: viser.ClientHandle) -> None:
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = CHASE_EYE
            client.camera.look_at = CHASE_TARGET

    def _place_driver(self, pitch_rad: float, heave_m: float) -> None:
        c, s = math.cos(pitch_rad), math.sin(pitch_rad)

        def to_world(p: tuple[float, float, float]) -> tuple[float, float, float]:
            x, y, z = p  # nose-up pitch: +X tilts towards +Z
            return (x * c - z * s, y, CG_HEIGHT_M + heave_m + x * s + z * c)

        eye, target = to_world(DRIVER_EYE_BODY), to_world(DRIVER_LOOK_BODY)
        for client in self.server.get_clients().values():
            # AssertionError: no camera report from this client yet
            with contextlib.suppress(AssertionError), client.atomic():
                client.camera.up_direction = (-s, 0.0, c)
                client.camera.position = eye
                client.camera.look_at = target

    # ---- per frame ----------------------------------------------------------------------
    def rewind(self) -> None:
        """Forget the time history (charts, pacing): the next update may be at an earlier time,
        as after a seek in a replay."""
        self._last_t = None
        self._next_sample_t = self._next_gauge_t = self._next_chart_t = 0.0
        self._chart[:] = np.nan
        self._chart_len = 0

    @property
    def watched(self) -> bool:
        """Whether a browser is connected to this view now."""
        return bool(self._sockets)

    def update(
        self, row: np.ndarray, throttle: float, brake: float, cruise: bool, jerk_mps3: float
    ) -> None:
        """Show the newest state: ``row`` in ``STATE_FIELDS`` order, pedals in [0, 1],
        ``jerk_mps3`` the display jerk (filtered). Call it at the frame rate wanted. Sent to the
        browsers only while one is connected (the time history is kept either way)."""
        if self._stopped:
            return
        t_s = float(row[_I["time_s"]])
        dt_s = t_s - self._last_t if self._last_t is not None else 0.0
        self._last_t = t_s
        self._wheel_angle = (self._wheel_angle + row[_I["wheel_speed_radps"]] * dt_s) % (
            2.0 * math.pi
        )
        if self.charts and t_s >= self._next_sample_t:
            self._next_sample_t = max(self._next_sample_t + CHART_SAMPLE_S, t_s)
            self._chart = np.roll(self._chart, -1, axis=1)
            self._chart[:, -1] = (
                row[_I["time_s"]],
                row[_I["speed_mps"]] * 3.6,
                row[_I["accel_mps2"]],
                jerk_mps3,
            )
            self._chart_len = min(self._chart_len + 1, self._chart.shape[1])
        if not self.watched:
            return  # nobody watches: gauges and charts are due again when somebody does
        self._update_scene(row)
        if t_s >= self._next_gauge_t:
            self._next_gauge_t = max(self._next_gauge_t + GAUGE_PERIOD_S, t_s)
            self.speed_dial.content = _speed_dial_svg(row[_I["speed_mps"]] * 3.6, cruise)
            if self.tachometer is not None:
                engine_rpm = row[_I["engine_speed_radps"]] * 30.0 / math.pi
                self.tachometer.content = _tachometer_svg(engine_rpm, round(row[_I["gear"]]))
            # viser defines the ``value`` setter after another method, not right under its
            # getter, so mypy reads the property as read-only; it is assignable at run time.
            self.throttle_bar.value = round(throttle * 100.0, 1)  # type: ignore[misc]
            self.brake_bar.value = round(brake * 100.0, 1)  # type: ignore[misc]
        if t_s >= self._next_chart_t and self.values is not None:
            self._next_chart_t = max(self._next_chart_t + CHART_PERIOD_S, t_s)
            self.values.content = _values_html(row, jerk_mps3, self.powertrain)
            if self._chart_len >= 2:
                data = self._chart[:, -self._chart_len :]
                for k, chart in enumerate(self.charts):
                    chart.data = (data[0].copy(), data[k + 1].copy())

    def _update_scene(self, row: np.ndarray) -> None:
        pitch = float(row[_I["pitch_rad"]])
        heave = float(row[_I["heave_m"]])
        offset = -(float(row[_I["distance_m"]]) % WORLD_PERIOD_M)
        spin = np.tile(_about_y(self._wheel_angle), (len(self._spoke_base), 1))
        with self.server.atomic():
            self.world.position = (offset, 0.0, 0.0)
            self.body.position = (0.0, 0.0, CG_HEIGHT_M + heave)
            self.body.wxyz = _about_y(-pitch)  # nose up = rotation about -Y
            self.spokes.batched_wxyzs = spin
        if self._camera == CAMERAS[1]:
            self._place_driver(pitch, heave)

    def stop(self) -> None:
        """Stop the server (frees the port, ends its threads). Idempotent."""
        if self._stopped:
            return
        self._stopped = True
        with _quiet_viser():
            self.server.stop()
