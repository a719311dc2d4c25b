"""The per-frame path on an injected clock: timestamps, quantised times, late frames."""

from __future__ import annotations

import numpy as np

from gpibot.control.unicycle import UnicycleController
from gpibot.loop.config import RunConfig
from gpibot.loop.simulated_bench import sim_tracker
from gpibot.loop.step import FrameProcessor
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import Frame
from gpibot.vision.pipeline import VisionMeasurer
from gpibot.vision.render import RenderConfig, SyntheticCamera


class _Ticks:
    """A clock that advances by `step` s on every read: each stage takes `step`."""

    def __init__(self, start: float, step: float) -> None:
        self.now, self.step = start, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def _processor(clock: _Ticks, sent: list[tuple[int, int, int]]) -> tuple[FrameProcessor,
                                                                         SyntheticCamera]:
    cfg = RunConfig()
    camera = SyntheticCamera(RenderConfig(supersample=1, clutter=0,
                                          field_of_view_m=cfg.sim.field_of_view_m,
                                          camera_xy_m=cfg.sim.camera_xy_m))
    measurer = VisionMeasurer(FloorCalibration(camera.intrinsics, camera.pose),
                              sim_tracker(cfg, camera.config.marker, camera.config.width))
    controller = UnicycleController(cfg.controller, cfg.trajectory.build())
    proc = FrameProcessor(measurer, controller, lambda a, b, k: sent.append((a, b, k)), clock,
                          quantum=cfg.time_quantum_s, camera_latency_s=0.01,
                          max_age_s=cfg.camera.max_age_s)
    return proc, camera


def test_a_frame_is_stamped_quantised_and_sent_with_its_number() -> None:
    clock, sent = _Ticks(100.0, 0.0003), []
    proc, camera = _processor(clock, sent)
    start = RunConfig().trajectory.build().start_pose()
    proc.go(100.0)
    image = camera.render(start, 0.0, frame_index=7).image
    step = proc.process(Frame(image, 100.0 + 0.001, 7), t_available=100.0)
    assert step.t_available <= step.t_start < step.t_tracked < step.t_controlled < step.t_sent
    q = 2.0 ** -10
    assert (step.t_ctrl / q).is_integer() and (step.age_s / q).is_integer()
    # age: from capture to control, plus the camera's own latency before the stamp.
    assert abs(step.age_s - (step.t_tracked - 100.001 + 0.01)) <= q / 2
    assert step.xy is not None and not step.late
    assert np.hypot(step.xy[0] - start[0], step.xy[1] - start[1]) < 0.003
    assert sent == [(*step.command.pulses, 7)]


def test_a_late_frame_is_not_applied_as_fresh() -> None:
    clock, sent = _Ticks(100.0, 0.0003), []
    proc, camera = _processor(clock, sent)
    start = RunConfig().trajectory.build().start_pose()
    proc.go(100.0)
    image = camera.render(start, 0.0, frame_index=1).image
    # Captured 0.4 s before it is processed: older than camera.max_age_s (0.25 s).
    step = proc.process(Frame(image, 99.6, 1), t_available=100.0)
    # The tracker found the robot, but the controller was given no measurement (xy is what
    # the step passed to it), so it predicts rather than take a 0.4 s old position as now.
    assert step.measurement.found and step.late and step.xy is None
