"""Pinhole-with-distortion camera geometry shared by the renderer, the calibration and the
measurement pipeline.

Frames and units:

- The *floor frame* is metric, right-handed, Z up, with its origin and axes wherever the floor
  calibration put them (the first inner corner of a floor chessboard, or the frame in which
  the floor markers' positions were given). Floor coordinates are metres.
- The camera follows OpenCV: x right, y down, z along the optical axis. A pose is the
  floor-to-camera transform ``X_cam = R @ X_floor + t`` given as a Rodrigues vector ``rvec``
  (rad) and ``tvec`` (m).
- Pixel coordinates are those of the *distorted* (raw) image with (0, 0) at the centre of the
  top-left pixel, as OpenCV uses them.

The inverse mapping from a pixel to the floor goes through `cv2.undistortPoints` iterated to
convergence: its default of five fixed iterations leaves errors of 1e-4 px or more near the
image corners with webcam-strength distortion, which is a visible share of a millimetre budget.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from gpibot.config import ConfigError, bounds

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of one camera at one resolution: focal lengths and principal point (px),
    and OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``."""

    width: int = field(metadata=bounds(gt=0, doc="image width, px"))
    height: int = field(metadata=bounds(gt=0, doc="image height, px"))
    fx: float = field(metadata=bounds(gt=0, doc="focal length along x, px"))
    fy: float = field(metadata=bounds(gt=0, doc="focal length along y, px"))
    cx: float = field(metadata=bounds(doc="principal point x, px"))
    cy: float = field(metadata=bounds(doc="principal point y, px"))
    dist: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0),
                                    metadata=bounds(doc="OpenCV distortion coefficients"))

    def __post_init__(self) -> None:
        if len(self.dist) not in (4, 5, 8):
            raise ConfigError(f"dist: expected 4, 5 or 8 coefficients, got {len(self.dist)}")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_array(self) -> np.ndarray:
        """Distortion coefficients as a float64 array, shape (len(dist),)."""
        return np.asarray(self.dist, dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in px."""
        return (self.width, self.height)


@dataclass(frozen=True)
class Pose3D:
    """A floor-to-camera transform: ``X_cam = R(rvec) @ X_floor + tvec`` (rad, m)."""

    rvec: tuple[float, float, float] = field(metadata=bounds(doc="Rodrigues vector, rad"))
    tvec: tuple[float, float, float] = field(metadata=bounds(doc="translation, m"))

    @property
    def rotation(self) -> np.ndarray:
        """The 3x3 rotation matrix R."""
        rot, _ = cv2.Rodrigues(np.asarray(self.rvec, dtype=np.float64))
        return rot

    @property
    def camera_centre(self) -> np.ndarray:
        """The camera's optical centre in the floor frame, m, shape (3,)."""
        return -self.rotation.T @ np.asarray(self.tvec, dtype=np.float64)

    @staticmethod
    def looking_down(centre_xy: tuple[float, float], height_m: float, *, yaw: float = 0.0,
                     tilt_x: float = 0.0, tilt_y: float = 0.0) -> Pose3D:
        """A camera `height_m` above the floor point `centre_xy` (m), looking straight down
        with image x along floor +X and image y along floor -Y when all angles are zero;
        `yaw` turns it about the vertical, `tilt_x`/`tilt_y` tip it about its own x/y axes (rad).
        """
        down = np.diag([1.0, -1.0, -1.0])  # floor axes seen by a nadir camera
        rz, _ = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))
        tilt, _ = cv2.Rodrigues(np.array([tilt_x, tilt_y, 0.0]))
        rot = tilt @ down @ rz.T
        centre = np.array([centre_xy[0], centre_xy[1], height_m], dtype=np.float64)
        rvec, _ = cv2.Rodrigues(rot)
        tvec = -rot @ centre
        return Pose3D(tuple(float(v) for v in rvec.ravel()),  # type: ignore[arg-type]
                      tuple(float(v) for v in tvec))  # type: ignore[arg-type]


def undistort_normalized(pixels: np.ndarray, cam: CameraIntrinsics) -> np.ndarray:
    """Raw pixel coordinates, shape (N, 2), to ideal normalised image coordinates (N, 2)."""
    pts = np.ascontiguousarray(np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2))
    if pts.shape[0] == 0:
        return np.zeros((0, 2))
    out = cv2.undistortPoints(pts, cam.matrix, cam.dist_array, None, np.eye(3), np.eye(3),
                              _UNDISTORT_CRITERIA)
    return out.reshape(-1, 2)


def pixels_to_plane(pixels: np.ndarray, cam: CameraIntrinsics, pose: Pose3D,
                    z_m: float = 0.0) -> np.ndarray:
    """Intersect the rays through raw `pixels` (N, 2) with the horizontal plane Z = `z_m` (m).

    Returns floor (X, Y) in m, shape (N, 2); rays that do not meet the plane in front of the
    camera give NaN.
    """
    norm = undistort_normalized(pixels, cam)
    return rays_to_plane(norm, pose, z_m)


def rays_to_plane(normalized: np.ndarray, pose: Pose3D, z_m: float = 0.0) -> np.ndarray:
    """Intersect rays given by normalised image coordinates (N, 2) with the plane Z = `z_m`.

    Returns (X, Y) in m, shape (N, 2), NaN where the ray misses the plane.
    """
    rot = pose.rotation
    centre = -rot.T @ np.asarray(pose.tvec, dtype=np.float64)
    x, y = normalized[:, 0], normalized[:, 1]
    # The ray direction in the floor frame is R^T (x, y, 1), written out to stay fast on the
    # millions of rays the renderer casts.
    dz = rot[0, 2] * x + rot[1, 2] * y + rot[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (z_m - centre[2]) / dz
    s[~(s > 0)] = np.nan
    out = np.empty((len(x), 2))
    out[:, 0] = centre[0] + s * (rot[0, 0] * x + rot[1, 0] * y + rot[2, 0])
    out[:, 1] = centre[1] + s * (rot[0, 1] * x + rot[1, 1] * y + rot[2, 1])
    return out


def plane_to_pixels(points_xy: np.ndarray, cam: CameraIntrinsics, pose: Pose3D,
                    z_m: float = 0.0) -> np.ndarray:
    """Project floor points (N, 2) on the plane Z = `z_m` (m) into raw pixels, shape (N, 2)."""
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    obj = np.column_stack([pts, np.full(len(pts), z_m)]).reshape(-1, 1, 3)
    img, _ = cv2.projectPoints(obj, np.asarray(pose.rvec, dtype=np.float64),
                               np.asarray(pose.tvec, dtype=np.float64), cam.matrix,
                               cam.dist_array)
    return img.reshape(-1, 2)


def floor_homography(cam: CameraIntrinsics, pose: Pose3D, z_m: float = 0.0) -> np.ndarray:
    """The 3x3 homography from *undistorted* pixels (K applied, no distortion) to floor (X, Y)
    in m on the plane Z = `z_m`, normalised so that H[2, 2] = 1."""
    rot = pose.rotation
    t = np.asarray(pose.tvec, dtype=np.float64)
    # Plane points X = (x, y, z_m) map to K (x r1 + y r2 + z_m r3 + t): a homography in (x, y, 1).
    to_image = cam.matrix @ np.column_stack([rot[:, 0], rot[:, 1], z_m * rot[:, 2] + t])
    h = np.linalg.inv(to_image)
    return h / h[2, 2]


def mean_side_px(quad: np.ndarray) -> float:
    """The mean length (px) of the four sides of a quadrilateral (4, 2) px."""
    d = quad - quad[[1, 2, 3, 0]]
    return float(np.sqrt((d * d).sum(axis=1)).mean())
