"""A synthetic overhead camera: renders the robot's marker on a floor through a full camera
model (intrinsics, distortion, a slightly tilted pose) with blur, noise, lighting changes and
clutter, and returns each frame with the true pose that produced it.

Rendering is by ray casting: every image sample is a ray through the distorted camera model,
intersected with the plane of the robot's top (where the body, the marker card and the marker
are) and, if it misses the robot, with the floor. Pixels are box-filtered averages of
``s x s`` supersamples (``marker_supersample`` inside the robot's footprint, ``supersample``
for the static floor, which is rendered once and cached), so edges carry their true fractional
coverage and sub-pixel estimates of the marker are meaningful. The optics blur and the sensor
noise are applied after that, at the output resolution.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import cv2
import numpy as np

from gpibot.config import bounds
from gpibot.errors import GpibotError
from gpibot.vision.cache import cache_dir, content_key, write_whole
from gpibot.vision.geometry import (
    CameraIntrinsics,
    Pose3D,
    plane_to_pixels,
    rays_to_plane,
    undistort_normalized,
)
from gpibot.vision.marker import (
    FloorMarker,
    MarkerConfig,
    disc_bgr,
    load_marker_layout,
    marker_cells,
)

Pose = tuple[float, float, float]
"""A planar robot pose (x m, y m, theta rad) in the floor frame."""

OUT_OF_VIEW: Pose = (1e3, 1e3, 0.0)
"""A robot pose far outside any view: renders an empty floor."""

_WHITE = 235.0
_CHUNK = 1 << 18  # samples per ray-casting batch: bounds memory at 1280x720 x 16


@dataclass(frozen=True)
class FloorBoard:
    """A chessboard lying on the floor, for floor calibration. ``cols`` x ``rows`` inner
    corners; inner corner (0, 0) sits at ``origin_m`` and the board's x axis points along
    ``yaw_deg``. The square beyond corner (0, 0) on the diagonal is black. ``cols = 0``: none."""

    cols: int = field(default=0, metadata=bounds(ge=0, doc="inner corners along x"))
    rows: int = field(default=0, metadata=bounds(ge=0, doc="inner corners along y"))
    square_m: float = field(default=0.1, metadata=bounds(gt=0, doc="square side, m"))
    origin_m: tuple[float, float] = field(default=(0.0, 0.0),
                                          metadata=bounds(doc="corner (0, 0) on the floor, m"))
    yaw_deg: float = field(default=0.0, metadata=bounds(doc="board x axis direction, deg"))


@dataclass(frozen=True)
class HeldBoard:
    """A chessboard held up in front of the camera, for camera calibration: ``cols`` x
    ``rows`` inner corners, in a new seeded pose every frame (tilted up to ``tilt_deg``
    about both its axes, turned at random, its centre ``distance_m`` from the lens and placed
    so that, untilted, its paper would stay in view). ``cols = 0``: none."""

    cols: int = field(default=0, metadata=bounds(ge=0, doc="inner corners along x"))
    rows: int = field(default=0, metadata=bounds(ge=0, doc="inner corners along y"))
    square_m: float = field(default=0.03, metadata=bounds(gt=0, doc="square side, m"))
    distance_m: float = field(default=0.7, metadata=bounds(gt=0, doc="from the lens, m"))
    tilt_deg: float = field(default=35.0, metadata=bounds(ge=0, lt=80, doc="largest tilt"))


@dataclass(frozen=True)
class RenderConfig:
    """The synthetic camera and the scene it looks at.

    The focal length follows from `field_of_view_m`, the floor width that the image width
    spans when looking straight down from `camera_height_m`. The small default tilts, principal
    point offset and distortion are there so a pipeline that ignores any of them shows it.
    """

    width: int = field(default=352, metadata=bounds(gt=0, doc="image width, px"))
    height: int = field(default=288, metadata=bounds(gt=0, doc="image height, px"))
    fps: float = field(default=30.0, metadata=bounds(gt=0, doc="frame rate, Hz"))
    field_of_view_m: float = field(default=1.5, metadata=bounds(
        gt=0, doc="floor width across the image at nadir, m"))
    camera_height_m: float = field(default=1.3, metadata=bounds(gt=0, doc="lens height, m"))
    camera_xy_m: tuple[float, float] = field(default=(0.0, 0.0), metadata=bounds(
        doc="floor point under the lens, m"))
    yaw_deg: float = field(default=0.0, metadata=bounds(doc="camera yaw about vertical, deg"))
    tilt_deg: tuple[float, float] = field(default=(1.2, -0.8), metadata=bounds(
        doc="camera tilt about its x and y axes, deg"))
    principal_offset_px: tuple[float, float] = field(default=(2.7, -1.9), metadata=bounds(
        doc="principal point minus image centre, px"))
    dist: tuple[float, ...] = field(default=(-0.12, 0.035, 0.0006, -0.0004, 0.0),
                                    metadata=bounds(doc="OpenCV distortion coefficients"))
    marker: MarkerConfig = field(default_factory=MarkerConfig)
    body_size_m: tuple[float, float] = field(default=(0.13, 0.105), metadata=bounds(
        doc="robot top plate length and width, m"))
    body_offset_m: tuple[float, float] = field(default=(0.015, 0.0), metadata=bounds(
        doc="plate centre in the robot frame, m"))
    body_grey: float = field(default=55.0, metadata=bounds(ge=0, le=255, doc="plate grey"))
    card_margin: float = field(default=0.25, metadata=bounds(
        ge=0, doc="white margin around the marker, fraction of its size"))
    floor_grey: float = field(default=150.0, metadata=bounds(ge=0, le=255, doc="floor grey"))
    floor_texture: float = field(default=0.06, metadata=bounds(
        ge=0, lt=1, doc="relative amplitude of the floor's low-frequency mottling"))
    clutter: int = field(default=8, metadata=bounds(ge=0, doc="objects strewn on the floor"))
    board: FloorBoard = field(default_factory=FloorBoard)
    held_board: HeldBoard = field(default_factory=HeldBoard)
    floor_markers: str = field(default="", metadata=bounds(
        doc="marker layout file (see marker.load_marker_layout) to lay on the floor"))
    blur_sigma_px: float = field(default=0.6, metadata=bounds(ge=0, doc="optics blur, px"))
    noise_sigma: float = field(default=2.0, metadata=bounds(ge=0, doc="sensor noise, DN"))
    light_gradient: float = field(default=0.15, metadata=bounds(
        ge=0, lt=1, doc="brightness fall-off from one side of the image to the other"))
    light_change: float = field(default=0.1, metadata=bounds(
        ge=0, lt=1, doc="amplitude of the slow change of overall brightness"))
    light_period_s: float = field(default=7.0, metadata=bounds(gt=0, doc="its period, s"))
    flicker: float = field(default=0.02, metadata=bounds(
        ge=0, lt=1, doc="frame-to-frame random brightness change"))
    exposure_s: float = field(default=0.0, metadata=bounds(
        ge=0, doc="exposure time for motion blur, s (0: instantaneous); see `render`'s path"))
    exposure_samples: int = field(default=5, metadata=bounds(
        ge=2, le=64, doc="robot poses averaged over the exposure"))
    supersample: int = field(default=4, metadata=bounds(ge=1, le=16, doc="floor AA factor"))
    marker_supersample: int = field(default=4, metadata=bounds(
        ge=1, le=32, doc="AA factor inside the robot's footprint"))
    seed: int = field(default=0, metadata=bounds(ge=0, doc="seed for clutter and noise"))

    def intrinsics(self) -> CameraIntrinsics:
        """The true camera model of this scene."""
        f = self.width * self.camera_height_m / self.field_of_view_m
        return CameraIntrinsics(
            width=self.width, height=self.height, fx=f, fy=f,
            cx=(self.width - 1) / 2 + self.principal_offset_px[0],
            cy=(self.height - 1) / 2 + self.principal_offset_px[1], dist=self.dist)

    def camera_pose(self) -> Pose3D:
        """The true floor-to-camera transform of this scene."""
        return Pose3D.looking_down(self.camera_xy_m, self.camera_height_m,
                                   yaw=math.radians(self.yaw_deg),
                                   tilt_x=math.radians(self.tilt_deg[0]),
                                   tilt_y=math.radians(self.tilt_deg[1]))


CAMERA_PRESETS: dict[str, dict[str, float | int]] = {
    "default": {},
    "hard": {"noise_sigma": 6.0, "blur_sigma_px": 1.0, "light_gradient": 0.5,
             "light_change": 0.3, "flicker": 0.05, "exposure_s": 0.0333,
             "exposure_samples": 9},
}
"""Named camera conditions, as `RenderConfig` overrides. "hard" is an ordinary indoor
webcam: sensor noise 6 DN, 1 px optics blur, light falling by half across the image and
changing by 30 % over time with 5 % flicker, and a full 1/30 s exposure."""


def camera_preset(config: RenderConfig, preset: str) -> RenderConfig:
    """`config` with the camera conditions of `preset` (a key of `CAMERA_PRESETS`)."""
    if preset not in CAMERA_PRESETS:
        raise GpibotError(f"unknown camera preset {preset!r}; known: "
                          f"{', '.join(CAMERA_PRESETS)}")
    return replace(config, **CAMERA_PRESETS[preset])  # type: ignore[arg-type]


def unicycle_path(pose: Pose, speed_mps: float, turn_radps: float,
                  offsets_s: np.ndarray) -> list[Pose]:
    """Poses of a unicycle at `pose` at time 0 moving at `speed_mps` and `turn_radps`, at
    the times `offsets_s` (s) from then (exact arcs)."""
    x, y, th = pose
    out = []
    for dt in offsets_s:
        a = th + turn_radps * dt
        if abs(turn_radps) < 1e-9:
            dx, dy = speed_mps * dt * math.cos(th), speed_mps * dt * math.sin(th)
        else:
            r = speed_mps / turn_radps
            dx, dy = r * (math.sin(a) - math.sin(th)), -r * (math.cos(a) - math.cos(th))
        out.append((x + dx, y + dy, a))
    return out


@dataclass(frozen=True)
class Rendered:
    """One synthetic image, (H, W, 3) uint8 BGR, with the truth behind it: the robot's pose
    (x m, y m, theta rad) and the exact pixel position of the marker centre (px).
    `markers_px` holds the marker centre of every robot drawn (px): the robot first, then
    the `others` in their order."""

    image: np.ndarray
    pose: Pose
    marker_px: tuple[float, float]
    markers_px: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class _Clutter:
    kind: str  # "rect" or "disc"
    centre: tuple[float, float]
    half: tuple[float, float]
    angle: float
    bgr: tuple[float, float, float]


class Renderer(Protocol):
    """What a synthetic camera source renders with: a `SyntheticCamera`, or one rendering in
    another process (`gpibot.loop.remote_render.RemoteCamera`)."""

    config: RenderConfig
    intrinsics: CameraIntrinsics
    pose: Pose3D

    def render(self, pose: Pose, t: float = 0.0, *, frame_index: int = 0,
               others: Sequence[Pose] = (), path: Sequence[Pose] = (),
               marker_id: int | None = None, other_ids: Sequence[int] = (),
               other_paths: Sequence[Sequence[Pose]] = ()) -> Rendered:
        """As `SyntheticCamera.render`."""
        ...


class SyntheticCamera:
    """Renders `RenderConfig` scenes. The floor is rendered once, on construction; each call to
    `render` redraws only the robots' footprints, then applies light, blur and noise."""

    MAX_RENDERED_PX = 100_000_000
    """The most pixels the supersampled floor may have (about 1 GB while rendering)."""

    def __init__(self, config: RenderConfig | None = None) -> None:
        self.config = config or RenderConfig()
        c = self.config
        if c.width * c.height * c.supersample ** 2 > self.MAX_RENDERED_PX:
            raise GpibotError(f"a {c.width}x{c.height} synthetic image with supersample "
                              f"{c.supersample} is too large to render (at most "
                              f"{self.MAX_RENDERED_PX / 1e6:g} Mpx after supersampling); "
                              f"lower the size or supersample")
        self.intrinsics = self.config.intrinsics()
        self.pose = self.config.camera_pose()
        self._clutter = self._strew_clutter()
        self._floor_markers: tuple[FloorMarker, ...] = ()
        self._floor_dictionary = ""
        if self.config.floor_markers:
            layout = load_marker_layout(self.config.floor_markers)
            self._floor_markers, self._floor_dictionary = layout.markers, layout.dictionary
        self._floor = _cached_floor(self)
        self._tiles: dict[tuple[int, int], np.ndarray] = {}
        self._ring = self._reach_ring()
        self._noise_bank: np.ndarray | None = None

    def render(self, pose: Pose, t: float = 0.0, *, frame_index: int = 0,
               others: Sequence[Pose] = (), path: Sequence[Pose] = (),
               marker_id: int | None = None, other_ids: Sequence[int] = (),
               other_paths: Sequence[Sequence[Pose]] = ()) -> Rendered:
        """Render the robot at `pose` (x m, y m, theta rad) at time `t` (s), plus robots at
        `others` (several robots, or ambiguous frames). `frame_index` seeds this frame's
        noise and flicker, so a frame is the same whichever order frames are rendered in.

        `marker_id` is the fiducial id the robot carries (None: the configured
        `marker.marker_id`), `other_ids` those of the `others` in their order (empty: all
        carry the robot's id, which makes copies of one marker).

        `path`, if given, is where the robot was during the exposure (evenly spaced poses):
        the image is their average, i.e. motion blur; `pose` stays the truth (the pose at
        `t`, normally mid-exposure). `other_paths`, if given, are the others' paths (one
        each, as long as `path`); without them the others stand still during the exposure.
        """
        cfg = self.config
        own = cfg.marker.marker_id if marker_id is None else marker_id
        ids = tuple(other_ids) if other_ids else (own,) * len(others)
        if len(ids) != len(others):
            raise GpibotError(f"render: {len(others)} other robots but {len(ids)} marker ids")
        if other_paths and (len(other_paths) != len(others)
                            or any(len(q) != len(path) for q in other_paths)):
            raise GpibotError("render: other_paths needs one path per other robot, each as "
                              "long as path")
        robots = list(zip((own, *ids), (pose, *others), strict=True))
        if path:
            img = np.zeros_like(self._floor)
            still = [tuple(others)] * len(path)
            others_then = zip(*other_paths, strict=True) if other_paths else still
            for p, q in zip(path, others_then, strict=True):
                img += self._scene_at(list(zip((own, *ids), (p, *q), strict=True)))
            img /= len(path)
        else:
            img = self._scene_at(robots)
        if cfg.held_board.cols > 0 and cfg.held_board.rows > 0:
            self._paint_held_board(img, frame_index)
        rng = np.random.default_rng([cfg.seed, frame_index])
        gain = (1.0 + cfg.light_change * math.sin(2 * math.pi * t / cfg.light_period_s)
                + cfg.flicker * rng.standard_normal())
        ramp = 1.0 - cfg.light_gradient * np.linspace(-0.5, 0.5, cfg.width)
        img *= (gain * ramp)[None, :, None]
        if cfg.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma_px)
        if cfg.noise_sigma > 0:
            img += self._noise(rng, img.size).reshape(img.shape)
        np.rint(img, out=img)
        out = np.clip(img, 0, 255, out=img).astype(np.uint8)
        centres = np.array([self._marker_centre(p) for _, p in robots])
        px = plane_to_pixels(centres, self.intrinsics, self.pose, cfg.marker.height_m)
        markers = tuple((float(u), float(v)) for u, v in px)
        return Rendered(out, (float(pose[0]), float(pose[1]), float(pose[2])), markers[0],
                        markers)

    def _noise(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """`n` samples (float32, DN) of the sensor noise, N(0, noise_sigma^2) each: a window,
        at an offset drawn from the frame's `rng`, into a bank of 2 n seeded samples drawn
        once per camera. Drawing n normals a frame would cost more than painting eight
        robots; a frame's noise is still independent from pixel to pixel, and two frames
        share a pattern only if they draw the same offset (1 in n + 1)."""
        bank = self._noise_bank
        if bank is None or len(bank) < 2 * n:
            bank = np.random.default_rng([self.config.seed, 0x4E]).standard_normal(
                2 * n, np.float32)
            bank *= np.float32(self.config.noise_sigma)
            self._noise_bank = bank
        start = int(rng.integers(0, len(bank) - n + 1))
        return bank[start:start + n]

    def _scene_at(self, robots: Sequence[tuple[int, Pose]]) -> np.ndarray:
        """The floor with the robots (marker id, pose) painted on it, (H, W, 3) float32."""
        img = self._floor.copy()
        for marker_id, p in robots:
            self._paint_robot(img, p, marker_id)
        return img

    def marker_corners_px(self, pose: Pose) -> np.ndarray:
        """The true pixel positions of the fiducial's outer corners, in OpenCV's order
        (top-left, top-right, bottom-right, bottom-left of the printed marker), shape (4, 2)."""
        half = self.config.marker.size_m / 2
        local = np.array([[-half, half], [half, half], [half, -half], [-half, -half]])
        pts = self._robot_to_floor(pose, local + np.asarray(self.config.marker.offset_m))
        return plane_to_pixels(pts, self.intrinsics, self.pose, self.config.marker.height_m)

    # -- scene -------------------------------------------------------------------------------

    def _strew_clutter(self) -> list[_Clutter]:
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, 0xC1])
        # Spread over the visible floor, roughly: the nadir footprint plus a margin.
        half_w = cfg.field_of_view_m / 2
        half_h = half_w * cfg.height / cfg.width
        items = []
        for _ in range(cfg.clutter):
            # Muted colours: saturation kept low so no object passes for a coloured disc.
            hsv = np.array([[[rng.integers(0, 180), rng.integers(0, 70),
                              rng.integers(40, 230)]]], dtype=np.uint8)
            bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0].astype(float)
            items.append(_Clutter(
                kind=str(rng.choice(["rect", "disc"])),
                centre=(float(cfg.camera_xy_m[0] + rng.uniform(-half_w, half_w)),
                        float(cfg.camera_xy_m[1] + rng.uniform(-half_h, half_h))),
                half=(float(rng.uniform(0.01, 0.08)), float(rng.uniform(0.01, 0.05))),
                angle=float(rng.uniform(0, math.pi)),
                bgr=(float(bgr[0]), float(bgr[1]), float(bgr[2]))))
        return items

    def _floor_colour(self, xy: np.ndarray) -> np.ndarray:
        """BGR (N, 3) of the floor at floor points `xy` (N, 2), m; NaN rows give black."""
        cfg = self.config
        x, y = xy[:, 0], xy[:, 1]
        mottle = 1.0 + cfg.floor_texture * (np.sin(7.1 * x + 1.3) * np.sin(5.3 * y + 0.4)
                                            + 0.5 * np.sin(17.0 * x - 11.0 * y))
        col = cfg.floor_grey * mottle[:, None] * np.array([0.94, 1.0, 1.04])
        for c in self._clutter:
            dx, dy = x - c.centre[0], y - c.centre[1]
            ca, sa = math.cos(c.angle), math.sin(c.angle)
            u, v = ca * dx + sa * dy, -sa * dx + ca * dy
            if c.kind == "rect":
                inside = (np.abs(u) <= c.half[0]) & (np.abs(v) <= c.half[1])
            else:
                inside = u * u + v * v <= c.half[0] ** 2
            col[inside] = c.bgr
        b = cfg.board
        if b.cols > 0 and b.rows > 0:
            yaw = math.radians(b.yaw_deg)
            dx, dy = x - b.origin_m[0], y - b.origin_m[1]
            bx = (math.cos(yaw) * dx + math.sin(yaw) * dy) / b.square_m
            by = (-math.sin(yaw) * dx + math.cos(yaw) * dy) / b.square_m
            # Squares span [-1, cols] x [-1, rows] in square units, with one square of white
            # margin around them as on a printed board.
            on_paper = (bx >= -2) & (bx < b.cols + 2) & (by >= -2) & (by < b.rows + 2)
            on_squares = (bx >= -1) & (bx < b.cols) & (by >= -1) & (by < b.rows)
            black = on_squares & ((np.floor(bx) + np.floor(by)) % 2 == 0)
            col[on_paper] = _WHITE
            col[black] = 20.0
        for fm in self._floor_markers:
            self._paint_floor_marker(col, x, y, fm)
        col[np.isnan(x)] = 0.0
        return col

    def _paint_floor_marker(self, col: np.ndarray, x: np.ndarray, y: np.ndarray,
                            fm: FloorMarker) -> None:
        a = math.radians(fm.yaw_deg)
        dx, dy = x - fm.x_m, y - fm.y_m
        u = math.cos(a) * dx + math.sin(a) * dy
        v = -math.sin(a) * dx + math.cos(a) * dy
        half = fm.size_m / 2
        card = half * (1 + 2 * self.config.card_margin)
        col[(np.abs(u) <= card) & (np.abs(v) <= card)] = _WHITE
        _paint_cells(col, u, v, fm.size_m, marker_cells(self._floor_dictionary, fm.marker_id))

    def _robot_to_floor(self, pose: Pose, local: np.ndarray) -> np.ndarray:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return np.column_stack([pose[0] + c * local[:, 0] - s * local[:, 1],
                                pose[1] + s * local[:, 0] + c * local[:, 1]])

    def _marker_centre(self, pose: Pose) -> np.ndarray:
        return self._robot_to_floor(pose, np.asarray(self.config.marker.offset_m)[None])[0]

    def _robot_colour(self, local: np.ndarray, marker_id: int
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Colour (N, 3) and membership (N,) of robot-frame points `local` (N, 2) on the top
        plane: the plate, the white card and the marker `marker_id` (-1 draws id 0);
        membership False means floor."""
        cfg, m = self.config, self.config.marker
        a, b = local[:, 0], local[:, 1]
        bx, by = cfg.body_size_m
        on_body = ((np.abs(a - cfg.body_offset_m[0]) <= bx / 2)
                   & (np.abs(b - cfg.body_offset_m[1]) <= by / 2))
        col = np.full((len(a), 3), cfg.body_grey)
        ma, mb = a - m.offset_m[0], b - m.offset_m[1]
        card = m.size_m / 2 * (1 + 2 * cfg.card_margin)
        on_card = (np.abs(ma) <= card) & (np.abs(mb) <= card)
        col[on_card] = _WHITE
        if m.kind == "disc":
            col[ma * ma + mb * mb <= (m.size_m / 2) ** 2] = disc_bgr(m.disc_hsv)
        else:
            _paint_cells(col, ma, mb, m.size_m, marker_cells(m.dictionary, max(marker_id, 0)))
        return col, on_body | on_card

    # -- ray casting -------------------------------------------------------------------------

    def _samples(self, x0: int, y0: int, w: int, h: int, s: int) -> np.ndarray:
        """Supersample positions (h*s*w*s, 2) in raw pixels, row-major over an (h*s, w*s) grid."""
        xs = x0 + (np.arange(w * s) + 0.5) / s - 0.5
        ys = y0 + (np.arange(h * s) + 0.5) / s - 0.5
        gx, gy = np.meshgrid(xs, ys)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def _render_floor(self) -> np.ndarray:
        cfg = self.config
        s = cfg.supersample
        out = np.empty((cfg.height, cfg.width, 3), np.float32)
        rows_per_chunk = max(1, _CHUNK // (cfg.width * s * s))
        for y0 in range(0, cfg.height, rows_per_chunk):
            h = min(rows_per_chunk, cfg.height - y0)
            pts = self._samples(0, y0, cfg.width, h, s)
            xy = rays_to_plane(undistort_normalized(pts, self.intrinsics), self.pose, 0.0)
            out[y0:y0 + h] = _box_mean(self._floor_colour(xy), h, cfg.width, s)
        return out

    def _reach_ring(self) -> np.ndarray:
        """16 robot-frame points (16, 2), m, on a circle round everything a robot paints
        (its body, card and marker, with a margin): their pixels bound its footprint."""
        cfg, m = self.config, self.config.marker
        reach = np.hypot(*cfg.body_size_m) / 2 + np.hypot(*cfg.body_offset_m)
        reach = max(reach, np.hypot(*m.offset_m) + m.size_m * (0.5 + cfg.card_margin) * 1.5)
        a = np.linspace(0, 2 * math.pi, 16, endpoint=False)
        return reach * np.column_stack([np.cos(a), np.sin(a)])

    def _paint_robot(self, img: np.ndarray, pose: Pose, marker_id: int) -> None:
        cfg = self.config
        m = cfg.marker
        px = plane_to_pixels(self._robot_to_floor(pose, self._ring), self.intrinsics,
                             self.pose, m.height_m)
        if not np.isfinite(px).all():
            return
        t = _TILE
        tx0 = max(int(np.floor(px[:, 0].min())) - 2, 0) // t
        ty0 = max(int(np.floor(px[:, 1].min())) - 2, 0) // t
        tx1 = -(-min(int(np.ceil(px[:, 0].max())) + 3, cfg.width) // t)
        ty1 = -(-min(int(np.ceil(px[:, 1].max())) + 3, cfg.height) // t)
        if tx1 <= tx0 or ty1 <= ty0:
            return
        s = cfg.marker_supersample
        tiles = np.concatenate([np.concatenate([self._tile(i, j) for i in range(tx0, tx1)],
                                               axis=1) for j in range(ty0, ty1)], axis=0)
        x0, y0 = tx0 * t, ty0 * t
        h, w = tiles.shape[0] // s, tiles.shape[1] // s
        tiles = tiles.reshape(-1, 5)
        top, floor = tiles[:, :2], tiles[:, 2:]
        c, sn = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = top[:, 0] - pose[0], top[:, 1] - pose[1]
        local = np.column_stack([c * dx + sn * dy, -sn * dx + c * dy])
        col, on_robot = self._robot_colour(local, marker_id)
        # Pixels the robot does not touch keep the cached floor; only the robot's own pixels
        # and the mixed ones along its outline are recomputed.
        touched = _box_mean(on_robot.astype(np.float32)[:, None], h, w, s)[..., 0] > 0
        if not touched.any():
            return
        need = ~on_robot & np.repeat(np.repeat(touched, s, axis=0), s, axis=1).ravel()
        col[need] = floor[need]
        patch = _box_mean(col, h, w, s)
        view = img[y0:y0 + h, x0:x0 + w]
        view[touched] = patch[touched]

    def held_board_pose(self, frame_index: int) -> tuple[np.ndarray, np.ndarray]:
        """The held board's board-to-camera rotation (3, 3) and translation (3,) (m) in frame
        `frame_index`; its inner corner (0, 0) is the board frame's origin."""
        b = self.config.held_board
        rng = np.random.default_rng([self.config.seed, 0xB0, frame_index])
        tilt = np.radians(b.tilt_deg) * rng.uniform(-1, 1, 2)
        # Untilted and unturned, the board's axes are the camera's (x right, y down, z away
        # from the lens), so it reads unmirrored; it is turned in its plane, then tilted.
        turn, _ = cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)]))
        tip, _ = cv2.Rodrigues(np.array([tilt[0], tilt[1], 0.0]))
        rot = tip @ turn
        centre_local = np.array([(b.cols - 1) * b.square_m / 2, (b.rows - 1) * b.square_m / 2,
                                 0.0])
        k = self.intrinsics
        half = (b.cols + 3) * b.square_m / 2 * k.fx / b.distance_m  # px, the paper's reach
        u = rng.uniform(min(half, k.width / 2), max(k.width - half, k.width / 2))
        v = rng.uniform(min(half, k.height / 2), max(k.height - half, k.height / 2))
        ray = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        centre = ray * b.distance_m
        return rot, centre - rot @ centre_local

    def held_board_corners_px(self, frame_index: int) -> np.ndarray:
        """The true pixel positions of the held board's inner corners in frame `frame_index`,
        row by row, shape (cols*rows, 2)."""
        b = self.config.held_board
        rot, t = self.held_board_pose(frame_index)
        grid = np.mgrid[0:b.cols, 0:b.rows].T.reshape(-1, 2) * b.square_m
        obj = np.column_stack([grid, np.zeros(len(grid))])
        img, _ = cv2.projectPoints(obj, cv2.Rodrigues(rot)[0], t, self.intrinsics.matrix,
                                   self.intrinsics.dist_array)
        return img.reshape(-1, 2)

    def _paint_held_board(self, img: np.ndarray, frame_index: int) -> None:
        cfg, b = self.config, self.config.held_board
        rot, t = self.held_board_pose(frame_index)
        sq = b.square_m
        paper = np.array([[-2, -2, 0], [b.cols + 1, -2, 0], [b.cols + 1, b.rows + 1, 0],
                          [-2, b.rows + 1, 0]], dtype=np.float64) * sq
        px, _ = cv2.projectPoints(paper, cv2.Rodrigues(rot)[0], t, self.intrinsics.matrix,
                                  self.intrinsics.dist_array)
        px = px.reshape(-1, 2)
        x0, y0 = max(int(px[:, 0].min()) - 2, 0), max(int(px[:, 1].min()) - 2, 0)
        x1 = min(int(np.ceil(px[:, 0].max())) + 3, cfg.width)
        y1 = min(int(np.ceil(px[:, 1].max())) + 3, cfg.height)
        if x1 <= x0 or y1 <= y0:
            return
        s = cfg.supersample
        w, h = x1 - x0, y1 - y0
        norm = undistort_normalized(self._samples(x0, y0, w, h, s), self.intrinsics)
        rays = np.column_stack([norm, np.ones(len(norm))])
        n = rot[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = (n @ t) / (rays @ n)
        local = (rays * depth[:, None] - t) @ rot  # rows: R^T (X - t)
        bx, by = local[:, 0] / sq, local[:, 1] / sq
        on_paper = (depth > 0) & (bx >= -2) & (bx < b.cols + 1) & (by >= -2) & (by < b.rows + 1)
        touched = _box_mean(on_paper.astype(np.float32)[:, None], h, w, s)[..., 0] > 0
        if not touched.any():
            return
        black = ((bx >= -1) & (bx < b.cols) & (by >= -1) & (by < b.rows)
                 & ((np.floor(bx) + np.floor(by)) % 2 == 0))
        grey = np.where(black, 20.0, _WHITE)
        # Samples off the paper show what is behind it: the floor as already rendered.
        behind = np.repeat(np.repeat(img[y0:y1, x0:x1], s, axis=0), s, axis=1).reshape(-1, 3)
        col = np.where(on_paper[:, None], grey[:, None], behind)
        patch = _box_mean(col, h, w, s)
        view = img[y0:y1, x0:x1]
        view[touched] = patch[touched]

    def _tile(self, i: int, j: int) -> np.ndarray:
        """What a robot's painting needs of the supersamples of tile column i, row j, as
        (th*s, tw*s, 5): where each sample's ray meets the robots' top plane (x, y, m) and
        the floor's colour there (B, G, R), for the samples the robot does not cover. The
        camera and the floor never move, so each tile is cast once."""
        key = (i, j)
        tile = self._tiles.get(key)
        if tile is None:
            cfg, t, s = self.config, _TILE, self.config.marker_supersample
            w, h = min(t, cfg.width - i * t), min(t, cfg.height - j * t)
            rays = undistort_normalized(self._samples(i * t, j * t, w, h, s), self.intrinsics)
            top = rays_to_plane(rays, self.pose, cfg.marker.height_m)
            floor = self._floor_colour(rays_to_plane(rays, self.pose, 0.0))
            tile = np.column_stack([top, floor]).reshape(h * s, w * s, 5)
            self._tiles[key] = tile
        return tile


_TILE = 8
"""px; the unit in which the robot's footprint's samples are cast and cached (`_tile`), and
to which its box is rounded out (a pixel's samples are the same in any tile: smaller tiles
paint fewer of the floor's samples again)."""


def _box_mean(samples: np.ndarray, h: int, w: int, s: int) -> np.ndarray:
    """The (h, w, C) pixels that box-filter row-major supersamples `samples` (h*s*w*s, C)
    of an (h*s, w*s) grid: OpenCV's area resampling, the mean of each s x s block for an
    integer factor (a tenth of the time of numpy's mean over two strided axes)."""
    grid = np.ascontiguousarray(samples.reshape(h * s, w * s, -1))
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_AREA).reshape(h, w, -1)


# The floor is static and costs a second or more to ray-cast, so scenes with the same
# configuration share one rendering (read-only; `render` works on a copy), in the process
# and, through the cache folder, across runs (the simulated bench's render process too).
_FLOORS: dict[tuple[RenderConfig, tuple[FloorMarker, ...]], np.ndarray] = {}
_FLOORS_KEPT = 8


def _cached_floor(camera: SyntheticCamera) -> np.ndarray:
    key = (camera.config, camera._floor_markers)
    floor = _FLOORS.get(key)
    if floor is None:
        floor = _stored_floor(camera, repr(key))
        floor.setflags(write=False)
        if len(_FLOORS) >= _FLOORS_KEPT:
            _FLOORS.pop(next(iter(_FLOORS)))
        _FLOORS[key] = floor
    return floor


def _stored_floor(camera: SyntheticCamera, inputs: str) -> np.ndarray:
    """The floor of `camera` from the cache folder (`gpibot.vision.cache`) if a file of the
    right shape is there, else rendered and stored."""
    path = cache_dir() / f"floor-{content_key(inputs)}.npy"
    shape = (camera.config.height, camera.config.width, 3)
    try:
        floor = np.load(path, allow_pickle=False)
        if floor.shape == shape and floor.dtype == np.float32:
            return floor
    except (OSError, ValueError):
        pass
    floor = camera._render_floor()
    buffer = io.BytesIO()
    np.save(buffer, floor, allow_pickle=False)
    write_whole(path, buffer.getvalue())
    return floor


def _paint_cells(col: np.ndarray, u: np.ndarray, v: np.ndarray, size_m: float,
                 cells: np.ndarray) -> None:
    """Paint a fiducial's cells (True white) into `col` (N, 3) at marker-frame points `u`
    (right) and `v` (up), m, for a marker of side `size_m` centred on the origin."""
    n = cells.shape[0]
    half = size_m / 2
    inside = (np.abs(u) < half) & (np.abs(v) < half)
    ci = np.clip(((u[inside] + half) / size_m * n).astype(int), 0, n - 1)
    ri = np.clip(((half - v[inside]) / size_m * n).astype(int), 0, n - 1)
    col[inside] = np.where(cells[ri, ci], _WHITE, 15.0)[:, None]
