"""The benches behind `gpibot.loop.bench.Bench`: what each gives the loop."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from gpibot.clock import now
from gpibot.errors import GpibotError
from gpibot.loop.bench import RealBench
from gpibot.loop.config import load_run_config
from gpibot.loop.session import bench_for, open_bench
from gpibot.loop.simulated_bench import SimBench, SimTimeBench
from gpibot.vision.calibration import FloorCalibration, save_floor
from gpibot.vision.camera import DeviceSource, ImageSource
from gpibot.vision.render import RenderConfig, SyntheticCamera
from gpibot.vision.sim_webcam import SimWebcam


def test_a_file_camera_is_paced_a_live_one_paces_itself(tmp_path: Path) -> None:
    camera = SyntheticCamera(RenderConfig(supersample=1, clutter=0))
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(3):
        cv2.imwrite(str(frames / f"{k:04d}.png"), camera.render((0.1, 0.0, 0.0), k / 30).image)
    floor = tmp_path / "floor.yaml"
    save_floor(floor, FloorCalibration(camera.intrinsics, camera.pose))
    cfg = load_run_config(None, (f"camera.source='{frames}'", f"camera.floor='{floor}'",
                                 "link.url=fakebot://"))
    kind = bench_for(cfg)
    assert kind is RealBench and kind.error_basis == "measurement" and kind.label == "robot"
    bench = open_bench(cfg, cfg.trajectory.build())
    assert isinstance(bench, RealBench) and bench.url == "fakebot://"
    got = bench.camera(print)
    try:
        assert isinstance(got.source, ImageSource) and got.paced
        assert got.floor_origin == str(floor) and got.tracker is None
    finally:
        got.source.close()
    assert DeviceSource.live and not ImageSource.live


def test_the_simulated_bench_films_its_own_robot() -> None:
    cfg = load_run_config(None, ("sim.calibration=exact", "sim.render_process=false"))
    kind = bench_for(cfg)
    assert kind is SimBench and kind.error_basis == "truth"
    bench = SimBench(cfg, cfg.trajectory.build(), now)
    try:
        said: list[str] = []
        got = bench.camera(said.append)
        assert bench.url.startswith("fakebot://gpibot-bench-")  # one robot: in this process
        # A live webcam that holds each frame back itself, and stamps it on arrival.
        assert isinstance(got.source, SimWebcam) and got.source.live and not got.paced
        assert not said
        assert got.source.faults.frame_delay_s == cfg.sim.frame_delay_s
        assert got.tracker is not None
        assert got.tracker.marker == got.source.sim.camera.config.marker
        frame = got.source.read()
        assert frame is not None and frame.truth is not None and frame.t_exposure is not None
        assert frame.t - frame.t_exposure >= cfg.sim.frame_delay_s
        got.source.close()
    finally:
        bench.close()


def test_the_simulated_time_bench_moves_its_clock_instead_of_waiting() -> None:
    """Frames are exposed every 1 / fps s and reach the host `sim.frame_delay_s` later,
    stamped then, on the bench's own clock, which only waiting moves on."""
    cfg = load_run_config(None, ("sim.calibration=exact", "camera.fps=10",
                                 "sim.frame_delay_s=0.15"))
    bench = open_bench(cfg, cfg.trajectory.build(), simulated_time=True)
    assert isinstance(bench, SimTimeBench) and bench.now() == 0.0
    try:
        camera = bench.camera(print)
        link = bench.open_link()
        assert link.handshake() == 3
        t0 = bench.now()
        assert t0 > 0.0  # the handshake took simulated time
        frames = bench.frames(camera)
        # The first frame waited in the driver's queue during the handshake; then each
        # frame is read as it arrives.
        got = [frames.take(0.0) for _ in range(5)][1:]
        exposed = []
        for d in got:
            assert d is not None and d.skipped == 0 and d.frame.truth is not None
            # Stamped on arrival, as a webcam's frames are; only t_exposure knows the delay.
            assert d.frame.t == d.t_available > t0 and d.frame.t_exposure is not None
            assert abs(d.frame.t - d.frame.t_exposure - 0.15) < 1e-9
            exposed.append(d.frame.t_exposure)
        assert np.allclose(np.diff(exposed), 0.1)
        assert bench.now() == got[-1].t_available
        with bench.scheduling() as scheduling:
            assert scheduling == "normal (simulated time)"
        link.close()
        camera.source.close()
    finally:
        bench.close()


def test_simulated_time_needs_the_simulated_bench() -> None:
    base = load_run_config(None, ())
    cfg = replace(base, camera=replace(base.camera, source="0"))
    assert not cfg.simulated
    with pytest.raises(GpibotError, match="simulated time needs the simulated bench"):
        open_bench(cfg, cfg.trajectory.build(), simulated_time=True)
