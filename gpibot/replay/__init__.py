"""Offline re-runs of session logs: `replay`, plots, CSV and MATLAB export."""

from gpibot.replay.rerun import ReplayResult, replay, session_config

__all__ = ["ReplayResult", "replay", "session_config"]
