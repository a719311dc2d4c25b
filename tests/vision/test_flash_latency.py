"""The screen-flash estimator on frame streams made up here (seeded noise, a known delay).

Tolerance: each flip's measurement errs by a uniform amount over one frame interval T
(gpibot/vision/flash_latency.py), so the median over N flips has a standard deviation of
about T / (2 sqrt(N)): 0.07 T at N = 50. The tests allow T / 4, 3.5 of those.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import yaml

from gpibot.vision.flash_latency import (
    SCREEN_FLASH,
    FlashError,
    changing_region,
    flash_latency,
    fragment_text,
    patch_levels,
    shrink,
)

LOW, HIGH = 40.0, 190.0


def flips(n: int, rng: np.random.Generator, start: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """`n` flips at random intervals of 0.45-0.75 s, alternately to white and to black."""
    painted = start + np.cumsum(rng.uniform(0.45, 0.75, n))
    return painted, np.arange(n) % 2 == 0


def stream(painted: np.ndarray, white: np.ndarray, delay_s: float, period_s: float,
           exposure_s: float, rng: np.random.Generator, noise: float = 3.0,
           jitter_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the patch: arrival stamps (K,) s and grey levels (K,). Each frame's level is
    the share of its exposure that saw white, between LOW and HIGH, plus noise; it arrives
    `delay_s` (plus jitter) after its exposure's middle."""
    middle = np.arange(painted[0] - 1.0, painted[-1] + 1.0, period_s) + rng.uniform(0, period_s)
    edges = np.concatenate([[-np.inf], painted, [np.inf]])
    states = np.concatenate([[not white[0]], white])
    sub = np.linspace(-exposure_s / 2, exposure_s / 2, 41)
    seen = states[np.searchsorted(edges, middle[:, None] + sub[None, :], side="right") - 1]
    level = LOW + (HIGH - LOW) * seen.mean(axis=1) + rng.normal(0, noise, middle.size)
    return middle + delay_s + rng.normal(0, jitter_s, middle.size), level


@pytest.mark.parametrize(("delay_s", "fps", "exposure_s"),
                         [(0.05, 30, 0.002), (0.12, 30, 0.030), (0.09, 15, 0.060),
                          (0.16, 60, 0.010)])
def test_fifty_flips_give_the_delay_within_a_quarter_frame(delay_s: float, fps: float,
                                                           exposure_s: float) -> None:
    rng = np.random.default_rng(int(1e3 * delay_s) + fps)
    painted, white = flips(50, rng)
    t, level = stream(painted, white, delay_s, 1 / fps, exposure_s, rng)
    got = flash_latency(painted, white, t, level)
    assert got.seen == 50 and got.flips == 50
    assert got.estimate.source == SCREEN_FLASH
    assert got.estimate.latency_s == pytest.approx(delay_s, abs=0.25 / fps)
    # The spread is the frame quantisation, T / sqrt(12), when the camera does not jitter.
    assert got.estimate.spread_s == pytest.approx(1 / fps / np.sqrt(12), rel=0.35)
    assert got.frame_interval_s == pytest.approx(1 / fps, rel=0.01)


def test_a_jittery_camera_spreads_the_flips_but_keeps_the_median() -> None:
    rng = np.random.default_rng(7)
    painted, white = flips(50, rng)
    t, level = stream(painted, white, 0.1, 1 / 30, 0.01, rng, jitter_s=0.008)
    got = flash_latency(painted, white, t, level)
    assert got.estimate.latency_s == pytest.approx(0.1, abs=0.25 / 30)
    assert got.estimate.spread_s > 1.2 / 30 / np.sqrt(12)


def test_the_patch_is_found_as_the_part_of_the_image_that_changes() -> None:
    rng = np.random.default_rng(8)
    painted, white = flips(20, rng)
    t, level = stream(painted, white, 0.08, 1 / 30, 0.01, rng, noise=0.0)
    scene = rng.uniform(0, 255, (72, 96))  # a still, textured room
    frames = np.repeat(scene[None], t.size, axis=0) + rng.normal(0, 2.0, (t.size, 72, 96))
    frames[:, 20:50, 30:70] = level[:, None, None] + rng.normal(0, 2.0, (t.size, 30, 40))
    frames = np.clip(frames, 0, 255).astype(np.uint8)
    mask = changing_region(frames)
    assert mask[20:50, 30:70].all() and mask.sum() == 30 * 40
    got = flash_latency(painted, white, t, patch_levels(frames, mask), mask.mean())
    assert got.estimate.latency_s == pytest.approx(0.08, abs=0.25 / 30)
    assert got.patch_share == pytest.approx(1200 / (72 * 96))


def test_shrink_keeps_a_small_grey_image() -> None:
    image = np.zeros((288, 352, 3), np.uint8)
    image[:, 176:] = 200
    small = shrink(image)
    assert small.shape == (79, 96) and small.dtype == np.uint8
    assert small[:, :47].max() == 0 and small[:, 49:].min() == 200


def _away(t: np.ndarray, level: np.ndarray, painted: np.ndarray,
          rng: np.random.Generator) -> np.ndarray:
    """The camera not pointed at the screen: a still grey with noise."""
    return 120 + rng.normal(0, 1.0, t.size)


def _faint(t: np.ndarray, level: np.ndarray, painted: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    """6 grey levels between black and white."""
    return 100 + (level - LOW) * 6 / (HIGH - LOW)


def _turned_away(t: np.ndarray, level: np.ndarray, painted: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """The camera turned away after 15 flips."""
    return np.where(t > painted[15], LOW, level)


def _as_is(t: np.ndarray, level: np.ndarray, painted: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    return level


@pytest.mark.parametrize(("seed", "n", "noise", "spoil", "says"), [
    (9, 50, 3.0, _away, "no flips seen: .* point the camera at the flashing"),
    (10, 50, 0.5, _faint, "changed by 6.0 grey levels against a noise"),
    (11, 50, 3.0, _turned_away, "only 16 of 50 flips were seen"),
    (12, 4, 3.0, _as_is, "only 4 flips were painted"),
])
def test_what_cannot_give_a_latency_is_one_reason(
        seed: int, n: int, noise: float, says: str,
        spoil: Callable[[np.ndarray, np.ndarray, np.ndarray, np.random.Generator], np.ndarray]
        ) -> None:
    """A camera away from the screen, a faint patch, flips missed, too few flips."""
    rng = np.random.default_rng(seed)
    painted, white = flips(n, rng)
    t, level = stream(painted, white, 0.1, 1 / 30, 0.01, rng, noise=noise)
    with pytest.raises(FlashError, match=says):
        flash_latency(painted, white, t, spoil(t, level, painted, rng))


def test_the_fragment_sets_camera_latency_and_says_it_is_an_upper_bound() -> None:
    rng = np.random.default_rng(13)
    painted, white = flips(50, rng)
    t, level = stream(painted, white, 0.1, 1 / 30, 0.01, rng)
    got = flash_latency(painted, white, t, level)
    text = fragment_text(got, "0", "latency.yaml")
    assert yaml.safe_load(text) == {"camera": {"latency_s": round(got.estimate.latency_s, 4),
                                               "latency_source": SCREEN_FLASH}}
    assert "upper bound" in text and "gpibot run --config latency.yaml" in text
    assert "upper bound" in got.describe()
