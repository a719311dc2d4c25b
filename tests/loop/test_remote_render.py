"""The synthetic camera rendered in a child process gives the same frames."""

from __future__ import annotations

import numpy as np

from gpibot.loop.remote_render import RemoteCamera
from gpibot.vision.render import RenderConfig, SyntheticCamera


def test_remote_frames_equal_local_frames() -> None:
    local = SyntheticCamera(RenderConfig(supersample=1, marker_supersample=2, seed=3))
    remote = RemoteCamera(local)
    try:
        for k, pose in enumerate([(0.1, 0.0, 0.2), (0.12, 0.01, 0.25)]):
            a = local.render(pose, k / 30, frame_index=k)
            b = remote.render(pose, k / 30, frame_index=k)
            assert np.array_equal(a.image, b.image) and a.pose == b.pose
        assert remote.config == local.config and remote.intrinsics == local.intrinsics
    finally:
        remote.close()
    assert not remote.alive
