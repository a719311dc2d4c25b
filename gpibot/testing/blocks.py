"""Seeded blocks of rendered frames with their truth, for the tracker benchmark and tests.

A block is `n` frames of one scene, each with the robot at an independent random pose in
view, moving at `speed_mps` (m/s) and turning at a rate drawn uniformly in
+-`max_turn_radps` (rad/s), so that an exposure (`RenderConfig.exposure_s`) smears it as a
real moving robot is smeared. Each frame carries the renderer's truth at the frame's time
stamp (mid-exposure): the marker centre and corners in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpibot.vision.marker import MarkerConfig
from gpibot.vision.render import (
    Pose,
    RenderConfig,
    SyntheticCamera,
    camera_preset,
    unicycle_path,
)


@dataclass(frozen=True)
class Shot:
    """One frame of a block: the image ((H, W, 3) uint8 BGR), the true pose at its time stamp
    (x m, y m, theta rad), turn rate (rad/s), and the true marker centre (px) and, for
    fiducials, outer corners (4, 2) px in OpenCV's order."""

    image: np.ndarray
    pose: Pose
    turn_radps: float
    centre_px: tuple[float, float]
    corners_px: np.ndarray | None


def render_block(config: RenderConfig, n: int, seed: int, *, speed_mps: float = 0.17,
                 max_turn_radps: float = 2.0, margin_m: float = 0.12) -> list[Shot]:
    """`n` frames of `config`'s scene with the robot at seeded random poses at least
    `margin_m` (m) inside the view's nadir footprint, moving as the module describes."""
    cam = SyntheticCamera(config)
    rng = np.random.default_rng([seed, 0x5B])
    half_w = config.field_of_view_m / 2 - margin_m
    half_h = config.field_of_view_m / 2 * config.height / config.width - margin_m
    offsets = np.linspace(-0.5, 0.5, config.exposure_samples) * config.exposure_s
    fiducial = config.marker.kind == "aruco"
    shots = []
    for k in range(n):
        pose = (config.camera_xy_m[0] + rng.uniform(-half_w, half_w),
                config.camera_xy_m[1] + rng.uniform(-half_h, half_h),
                rng.uniform(-math.pi, math.pi))
        turn = float(rng.uniform(-max_turn_radps, max_turn_radps))
        path = (unicycle_path(pose, speed_mps, turn, offsets) if config.exposure_s > 0
                else [])
        shot = cam.render(pose, k / config.fps, frame_index=k, path=path)
        shots.append(Shot(shot.image, shot.pose, turn, shot.marker_px,
                          cam.marker_corners_px(pose) if fiducial else None))
    return shots


def scene(width: int, height: int, marker: MarkerConfig, preset: str = "default",
          seed: int = 0) -> RenderConfig:
    """The benchmark's scene: the default 1.5 m view at `width` x `height` px with `marker`
    under the camera conditions `preset`."""
    return camera_preset(RenderConfig(width=width, height=height, marker=marker, seed=seed),
                         preset)


@dataclass(frozen=True)
class GroupShot:
    """One frame of a group block: the image ((H, W, 3) uint8 BGR) and, per robot in order,
    its marker id, true pose at the frame's time stamp (x m, y m, theta rad) and true
    marker centre (px)."""

    image: np.ndarray
    ids: tuple[int, ...]
    poses: tuple[Pose, ...]
    centres_px: tuple[tuple[float, float], ...]


def render_group_block(config: RenderConfig, n: int, seed: int, ids: list[int], *,
                       separation_m: float = 0.2, speed_mps: float = 0.17,
                       max_turn_radps: float = 2.0, margin_m: float = 0.12) -> list[GroupShot]:
    """`n` frames of `config`'s scene with a robot per marker id of `ids`, each frame at
    seeded random poses at least `margin_m` (m) inside the view's nadir footprint and
    `separation_m` (m) apart centre to centre, each robot moving as the module describes."""
    cam = SyntheticCamera(config)
    rng = np.random.default_rng([seed, len(ids), 0x6B])
    half_w = config.field_of_view_m / 2 - margin_m
    half_h = config.field_of_view_m / 2 * config.height / config.width - margin_m
    offsets = np.linspace(-0.5, 0.5, config.exposure_samples) * config.exposure_s
    shots = []
    for k in range(n):
        spots: list[tuple[float, float]] = []
        while len(spots) < len(ids):
            spot = (config.camera_xy_m[0] + rng.uniform(-half_w, half_w),
                    config.camera_xy_m[1] + rng.uniform(-half_h, half_h))
            if all(math.dist(spot, s) >= separation_m for s in spots):
                spots.append(spot)
        poses = [(x, y, rng.uniform(-math.pi, math.pi)) for x, y in spots]
        turns = rng.uniform(-max_turn_radps, max_turn_radps, len(ids))
        paths = ([unicycle_path(p, speed_mps, float(w), offsets)
                  for p, w in zip(poses, turns, strict=True)]
                 if config.exposure_s > 0 else [[] for _ in poses])
        shot = cam.render(poses[0], k / config.fps, frame_index=k, path=paths[0],
                          marker_id=ids[0], others=poses[1:], other_ids=ids[1:],
                          other_paths=paths[1:] if paths[0] else ())
        shots.append(GroupShot(shot.image, tuple(ids), tuple(poses), shot.markers_px))
    return shots
