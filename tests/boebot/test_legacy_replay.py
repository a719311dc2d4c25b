"""Logs from before issue 10 replay with the behaviour they ran with (gpibot/replay)."""

from pathlib import Path

import numpy as np
import yaml

from gpibot.config import to_dict
from gpibot.control.trajectory import rose
from gpibot.control.unicycle import LEGACY_CONTROLLER, UnicycleConfig, UnicycleController
from gpibot.log import schemas as topics
from gpibot.loop.config import RunConfig
from gpibot.replay.rerun import session_config

DATA = Path(__file__).resolve().parents[1] / "data" / "controller_41f2a56.npz"


class _OldLog:
    """What replay reads of a session log: its config and its events."""

    path = Path("old.mcap")

    def __init__(self, config: dict, events: list[dict]) -> None:
        self._text, self._events = yaml.safe_dump(config), events

    def config_text(self) -> str:
        return self._text

    def topic(self, name: str) -> list[dict]:
        return self._events if name == topics.EVENT else []


def _old_config_dict() -> dict:
    # What 41f2a56 attached: every key of the time, and none of issue 10's.
    data = to_dict(RunConfig())
    for key in ("saturation", "saturation_tracking_s", "gains", "conditions", "gain_rule"):
        del data["controller"][key]
    data["controller"]["wheel_speed_limit_rad_s"] = 4.4
    return data


def test_a_log_without_the_new_keys_gets_the_old_behaviour():
    cfg = session_config(_OldLog(_old_config_dict(), []))
    assert cfg.controller.saturation == "shift" and cfg.controller.gains == "fixed"
    assert cfg.controller.wheel_speed_limit_rad_s == 4.4
    assert {k: getattr(cfg.controller, k) for k in LEGACY_CONTROLLER} == LEGACY_CONTROLLER


SETTLED_STEPS = 250
"""The old run's steps before its end, where both wheels saturate in turn and the last bits
of rounding grow to 0.08 rad/s within 20 steps."""
ROUNDING_RAD_S = 1e-5
"""How far the same controller's commands may differ on another CPU: numpy's SIMD paths and
OpenBLAS's kernels round differently (at most 1.9e-7 rad/s over the first 250 steps on an
AVX2 machine against the recording's)."""


def test_the_old_controller_is_reproduced():
    # The commands 41f2a56 gave on a saturating run (tests/data/README.md), replayed from
    # its inputs by today's controller with the old log's config: bit for bit where numpy
    # rounds as on the recording machine, elsewhere to the CPU's rounding.
    data = np.load(DATA)
    cfg = session_config(_OldLog(_old_config_dict(), [])).controller

    def replayed(config: UnicycleConfig) -> np.ndarray:
        ctrl = UnicycleController(config, rose())
        return np.array([ctrl.step(float(t), None if np.isnan(x) else np.array([x, y]),
                                   float(age)).wheel_speeds
                         for t, x, y, age in data["inputs"][:SETTLED_STEPS]])

    old = data["wheels"][:SETTLED_STEPS]
    np.testing.assert_allclose(replayed(cfg), old, rtol=0, atol=ROUNDING_RAD_S)
    # And the new defaults would have commanded otherwise on the same inputs, by far more
    # than the rounding.
    assert np.max(np.abs(replayed(UnicycleConfig()) - old)) > 1000 * ROUNDING_RAD_S


def test_a_logged_gains_event_sets_the_measured_conditions():
    measured = {"frame_interval_s": 0.1, "latency_s": 0.25, "noise_m": 0.003}
    cfg = session_config(_OldLog(to_dict(RunConfig()),
                                 [{"kind": "gains", "data": {"conditions": measured}}]))
    # A log from before the command delay was measured ran without predicting over it.
    assert to_dict(cfg.controller.conditions) == {**measured, "command_delay_s": 0.0}
