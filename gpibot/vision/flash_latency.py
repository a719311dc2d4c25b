"""The camera's latency measured with a flash on a screen: pure functions of what was recorded.

A patch on a screen the camera films turns white or black at known host times (the times
the page painted each flip, on the session clock). The camera's frames are stamped on
arrival. Each frame's exposure is a short window; a frame shows a flip when more than half
of its exposure came after it, that is when the middle of its exposure did. A frame whose
patch is brighter than halfway between the patch's two levels shows white.

For a flip painted at `p` (s), let `b` be the arrival of the first frame that shows it and
`a` the arrival of the frame before it (which does not). With the latency L (exposure middle
to arrival), the first frame's exposure middle `b - L` is after `p` and the one before,
`a - L`, is not, so L lies in [a - p, b - p). The flip's measurement is the middle of that
interval: its error is uniform over about one frame interval T, whatever the exposure
length, and as the flips fall at random phases of the frames, the median over N flips is
within about T / (2 sqrt(N)) of L (1 standard deviation; 2.4 ms at 30 fps and 50 flips).
The spread (standard deviation over the flips) holds that quantisation, T / sqrt(12) (9.6
ms at 30 fps), as well as the camera's own jitter.

The screen's own delay (from the page's paint to the pixels changing, typically 10-30 ms on
an LCD) is in every measurement: the figure is an upper bound of the camera's latency.

Which part of the image is the patch is found from the frames: the pixels whose brightness
varied most over the measurement (`changing_region`), so the camera need only see it.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone

import cv2
import numpy as np
import yaml

from gpibot.vision.latency import SCREEN_FLASH, LatencyError, LatencyEstimate

SMALL_WIDTH_PX = 96
"""Frames are kept this wide (px) for finding the patch: it needs no detail."""
MAX_LATENCY_S = 0.5
"""A flip seen later than this after its paint is not counted as seen (s)."""
MIN_CONTRAST = 10.0
"""The patch's two levels must differ by at least this many grey levels (0-255)..."""
MIN_SNR = 8.0
"""...and by this many times the frames' noise about their level, so that the halfway
threshold is 4 standard deviations from either level."""
MIN_FLIPS = 10
"""At least this many flips, and half of those painted, must be seen."""
REGION_SHARE = 0.5
"""The patch: pixels whose brightness varied at least this share as much as the most
varying ones'."""


class FlashError(LatencyError):
    """The flips were not seen, or too few of them (the camera, the screen or the light)."""


@dataclass(frozen=True)
class FlashResult:
    """What a screen-flash measurement found: the latency (`estimate`: median and spread
    over the flips seen, s), the flips painted and seen, the patch's two levels (grey
    levels, 0-255) and the frames' noise about them (grey levels, standard deviation), the
    patch's share of the image (0-1) and the median frame interval (s)."""

    estimate: LatencyEstimate
    flips: int
    seen: int
    levels: tuple[float, float]
    noise: float
    patch_share: float
    frame_interval_s: float

    def describe(self) -> str:
        """Lines for the user: the figure, what it holds, how it was seen."""
        e = self.estimate
        lo, hi = self.levels
        return "\n".join([
            f"camera latency {1e3 * e.latency_s:.0f} ms (median over {self.seen} of "
            f"{self.flips} flips, spread {1e3 * e.spread_s:.1f} ms)",
            "  includes the screen's own delay (typically 10-30 ms on an LCD): an upper "
            "bound of the camera's",
            f"  frames every {1e3 * self.frame_interval_s:.1f} ms (their quantisation alone "
            f"spreads the flips by {1e3 * self.frame_interval_s / np.sqrt(12):.1f} ms)",
            f"  patch {100 * self.patch_share:.0f} % of the image, grey levels {lo:.0f} and "
            f"{hi:.0f}, noise {self.noise:.1f}"])


def shrink(image: np.ndarray) -> np.ndarray:
    """A frame ((H, W, 3) BGR or (H, W) grey, uint8) as a small grey image (h, w) uint8,
    `SMALL_WIDTH_PX` wide (or as it is, if narrower)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    if w <= SMALL_WIDTH_PX:
        return np.ascontiguousarray(grey)
    size = (SMALL_WIDTH_PX, max(1, round(h * SMALL_WIDTH_PX / w)))
    return cv2.resize(grey, size, interpolation=cv2.INTER_AREA)


def changing_region(frames: np.ndarray) -> np.ndarray:
    """The patch in `frames` ((K, h, w) grey levels): an (h, w) bool mask of the pixels
    whose standard deviation over the frames is at least `REGION_SHARE` of the 99.5th
    percentile's (the most varying pixels, so a few hot pixels do not set the scale)."""
    spread = np.asarray(frames, dtype=np.float32).std(axis=0)
    top = float(np.percentile(spread, 99.5))
    return spread >= REGION_SHARE * top


def patch_levels(frames: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The patch's mean grey level in each frame: (K,) from (K, h, w) frames, (h, w) mask."""
    return np.asarray(frames, dtype=np.float32)[:, mask].mean(axis=1)


def flash_latency(painted: np.ndarray, white: np.ndarray, t: np.ndarray, level: np.ndarray,
                  patch_share: float = 1.0) -> FlashResult:
    """The camera latency from the flips and the frames (see the module docstring).

    `painted` (N,) s: when each flip was painted, ascending; `white` (N,) bool: whether it
    turned the patch white; `t` (K,) s: the frames' arrival stamps, ascending; `level` (K,):
    the patch's grey level in each frame; `patch_share`: the patch's share of the image
    (reported only). Raises `FlashError` when the patch does not change enough, or too few
    flips are seen."""
    painted, white = np.asarray(painted, float), np.asarray(white, bool)
    t, level = np.asarray(t, float), np.asarray(level, float)
    if painted.size < MIN_FLIPS:
        raise FlashError(f"only {painted.size} flips were painted (needs {MIN_FLIPS}): keep "
                         "the page open and in front until the last flip")
    if t.size < 2 * MIN_FLIPS:
        raise FlashError(f"only {t.size} frames came during the flips: is the camera "
                         "running?")
    lo, hi = (float(x) for x in np.percentile(level, [10, 90]))
    shows_white = level > (lo + hi) / 2
    noise = max(_spread(level[shows_white]), _spread(level[~shows_white]))
    contrast = hi - lo
    if contrast < MIN_CONTRAST or contrast < MIN_SNR * noise:
        raise FlashError(
            f"no flips seen: the part of the image that changed most changed by "
            f"{contrast:.1f} grey levels against a noise of {noise:.1f} (a flip needs "
            f"{MIN_CONTRAST:.0f} and {MIN_SNR:.0f} times the noise): point the camera at the "
            "flashing square, "
            "closer, so that it fills a good part of the image, with the room's lights "
            "dimmer than the screen")
    change = np.flatnonzero(shows_white[1:] != shows_white[:-1]) + 1  # first frames after
    samples = []
    for p, w in zip(painted, white, strict=True):
        first = change[(t[change] > p) & (t[change] <= p + MAX_LATENCY_S)
                       & (shows_white[change] == w)]
        if first.size:
            k = int(first[0])
            samples.append(float((t[k - 1] + t[k]) / 2 - p))
    need = max(MIN_FLIPS, (painted.size + 1) // 2)
    if len(samples) < need:
        raise FlashError(
            f"only {len(samples)} of {painted.size} flips were seen within "
            f"{1e3 * MAX_LATENCY_S:.0f} ms (needs {need}): keep the square in view and the "
            "camera still for the whole measurement, and nothing else moving in the image")
    interval = float(np.median(np.diff(t)))
    latency = LatencyEstimate(max(float(np.median(samples)), 0.0),
                              float(np.std(samples, ddof=1)), SCREEN_FLASH, tuple(samples))
    return FlashResult(latency, int(painted.size), len(samples), (lo, hi), noise,
                       float(patch_share), interval)


def _spread(x: np.ndarray) -> float:
    """A robust standard deviation (the median absolute deviation, scaled); 0 if empty."""
    if x.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def fragment_text(result: FlashResult, source: str, use: str, stamps: str = "host") -> str:
    """The config fragment setting `camera.latency_s`, and `camera.latency_source` so that a
    run says the value came from here (YAML, with a header saying how it was
    measured: `source` names the camera, `use` the file as `gpibot run --config` takes it,
    `stamps` what stamped the frames, ``driver`` or ``host``: the latency is the frames'
    age at those stamps)."""
    e = result.estimate
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    head = (f"# camera {source}, screen flash, {when}: median {1e3 * e.latency_s:.1f} ms over "
            f"{result.seen} of {result.flips} flips, spread {1e3 * e.spread_s:.1f} ms.\n"
            "# Includes the screen's own delay (typically 10-30 ms on an LCD): an upper "
            "bound.\n"
            f"# The frames' age at their {stamps} stamps, at this camera's mode and exposure: "
            "measure again if they change.\n"
            f"# Use: gpibot run --config {use}\n")
    body = yaml.safe_dump({"camera": {"latency_s": round(e.latency_s, 4),
                                      "latency_source": e.source}}, sort_keys=False)
    return head + body
