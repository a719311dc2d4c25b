"""`gpibot replay LOG --view`: a session log as the page's timeline, with its stored video.

The page gets every plot point at once (GET /api/timeline) and moves through them with its
slider; it asks for frame N's image (GET /api/frame.jpg?frame=N) when the log stored video
(`gpibot run --video`), and otherwise draws the paths on a map of the floor. A group's log
gives every robot's points (each with its `robot`, and `intervened` on the frames where the
safety layer changed its input).
"""

from __future__ import annotations

import base64
import math
import tempfile
from pathlib import Path
from typing import Any

from gpibot.log import schemas as topics
from gpibot.log.reader import Session
from gpibot.loop.metrics import ErrorStats, error_stats_mm
from gpibot.replay.rerun import session_config
from gpibot.view.snapshot import ViewFrame
from gpibot.vision.calibration import FloorCalibration, load_floor


class SessionReplay:
    """The `Replay` the server needs, made from a read `Session` (all topics)."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.floor = _floor(session)
        self.size = self.floor.camera.size if self.floor is not None else None
        cfg = session_config(session) if "config.yaml" in session.attachments else None
        self.arena_m = cfg.arena_m if cfg is not None else None
        self.robots = cfg.n_robots if cfg is not None else 1
        self._images: dict[int, str] = {}
        for msg in session.topic(topics.IMAGE):
            _, _, number = str(msg.get("frame_id", "")).rpartition("/")
            if number.isdigit():
                self._images[int(number)] = msg["data"]
        self.video = bool(self._images)
        self.frames = self._frames()
        t0 = self.frames[0].t if self.frames else 0.0
        for vf in self.frames:
            vf.t -= t0
        for vf in self.frames:
            vf.project_paths(self.floor)
        self._points = [vf.point() for vf in self.frames]

    def _frames(self) -> list[ViewFrame]:
        if self.robots == 1:
            return self._robot_frames(None)
        frames = [vf for k in range(1, self.robots + 1) for vf in self._robot_frames(k)]
        return sorted(frames, key=lambda vf: (vf.frame, vf.robot))

    def _robot_frames(self, robot: int | None) -> list[ViewFrame]:
        """The frames of robot `robot` of a group's log (None: the one robot's)."""
        s = self.session

        def topic(base: str) -> list[dict[str, Any]]:
            return s.topic(topics.robot_topic(base, robot))

        by_frame: dict[str, dict[int, dict[str, Any]]] = {
            name: {m["frame"]: m for m in topic(base) if isinstance(m.get("frame"), int)}
            for name, base in (("measurement", topics.MEASUREMENT),
                               ("estimate", topics.ESTIMATE), ("reference", topics.REFERENCE),
                               ("truth", topics.TRUTH), ("frame", topics.FRAME))}
        steered = {m["frame"] for m in topic(topics.ROBOT_SAFETY)} if robot else set()
        captured = {k: m["t_capture"] for k, m in by_frame["measurement"].items()}
        latency: dict[int, float] = {}
        for ack in topic(topics.LINK_ACK):
            k = ack.get("frame")
            if isinstance(k, int) and k in captured and k not in latency:
                latency[k] = 1e3 * (ack["t_ack"] - captured[k])
        frames, last_latency = [], None
        for cmd in topic(topics.COMMAND):
            k = cmd["frame"]
            m = by_frame["measurement"].get(k, {})
            vf = ViewFrame(frame=k, t=float(m.get("t_capture", cmd["t_ctrl"])), driving=True,
                           found=bool(m.get("found")), reason=m.get("reason", ""),
                           wheel_rad_s=(cmd["left_rad_s"], cmd["right_rad_s"]),
                           pulses=(cmd["left_pulse"], cmd["right_pulse"]),
                           robot=robot or 1, intervened=k in steered)
            if m.get("x") is not None:
                vf.measured = (m["x"], m["y"])
            for name in ("estimate", "reference", "truth"):
                rec = by_frame[name].get(k)
                if rec is not None:
                    setattr(vf, name, (rec["x"], rec["y"]))
            position = vf.truth or vf.measured
            if position is not None and vf.reference is not None:
                vf.tracking_error_mm = 1e3 * math.dist(position, vf.reference)
            last_latency = latency.get(k, last_latency)
            vf.latency_ms = last_latency
            host = by_frame["frame"].get(k)
            vf.host_ms = host["host_ms"] if host else None
            frames.append(vf)
        return frames

    def timeline(self) -> dict[str, Any]:
        """Every plot point, the time span (s, session clock) and whether there is video."""
        t0 = self._points[0]["t"] if self._points else 0.0
        t1 = self._points[-1]["t"] if self._points else 0.0
        return {"points": self._points, "t0": t0, "t1": t1, "video": self.video,
                "frames": len(self._points)}

    def jpeg(self, frame: int) -> bytes | None:
        """The stored JPEG of frame `frame`, or None."""
        data = self._images.get(frame)
        return base64.b64decode(data) if data is not None else None

    def summary(self) -> dict[str, Any]:
        """What the page shows under Summary: how the session ended and its figures."""
        stops = [e for e in self.session.topic(topics.EVENT) if e.get("kind") == "stop"]
        out = {"log": str(self.session.path), "ended": stops[-1]["message"] if stops else None,
               "frames": len({vf.frame for vf in self.frames}),
               "video_frames": len(self._images),
               "tracking_error_mm": _errors(self.frames), "log_problem": self.session.problem}
        if self.robots > 1:
            out["robots"] = [
                {"robot": k, "tracking_error_mm": _errors(mine),
                 "interventions": sum(vf.intervened for vf in mine)}
                for k in range(1, self.robots + 1)
                for mine in [[vf for vf in self.frames if vf.robot == k]]]
        return out


def _errors(frames: list[ViewFrame]) -> ErrorStats:
    """The tracking-error figures (mm) of `frames`."""
    return error_stats_mm([vf.tracking_error_mm * 1e-3 for vf in frames
                           if vf.tracking_error_mm is not None])


def _floor(session: Session) -> FloorCalibration | None:
    data = session.attachments.get("floor.yaml")
    if data is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "floor.yaml"
        path.write_bytes(data)
        return load_floor(path)

