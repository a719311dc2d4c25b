"""The host's eyes: camera sources, the marker tracker, camera and floor calibration, the
synthetic overhead camera, and the pipeline from a frame to a floor position.

The bench loop needs only::

    from gpibot.vision import open_source, VisionMeasurer

    with open_source("/dev/video0") as camera:            # or "sim://", a file, a folder
        measurer = VisionMeasurer.from_files("floor.yaml", "configs/tracker_aruco.yaml")
        for frame in camera:
            m = measurer.measure(frame)                     # m.found, m.xy_m, m.theta_rad, m.t
"""

from gpibot.vision.calibration import (
    Board,
    CameraCalibration,
    FloorCalibration,
    calibrate_camera,
    calibrate_floor,
    load_camera,
    load_floor,
    save_camera,
    save_floor,
)
from gpibot.vision.camera import Frame, FrameSource, FrameStats, SimSource, open_source
from gpibot.vision.geometry import CameraIntrinsics, Pose3D
from gpibot.vision.group import GroupMeasurer, Prediction
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.pipeline import Measurement, VisionMeasurer, load_tracker
from gpibot.vision.render import RenderConfig, SyntheticCamera
from gpibot.vision.tracker import Detection, FrameError, Missing, Tracker, TrackerConfig

__all__ = [
    "Board",
    "CameraCalibration",
    "CameraIntrinsics",
    "Detection",
    "FloorCalibration",
    "Frame",
    "FrameError",
    "FrameSource",
    "FrameStats",
    "GroupMeasurer",
    "MarkerConfig",
    "Measurement",
    "Missing",
    "Pose3D",
    "Prediction",
    "RenderConfig",
    "SimSource",
    "SyntheticCamera",
    "Tracker",
    "TrackerConfig",
    "VisionMeasurer",
    "calibrate_camera",
    "calibrate_floor",
    "load_camera",
    "load_floor",
    "load_tracker",
    "open_source",
    "save_camera",
    "save_floor",
]
