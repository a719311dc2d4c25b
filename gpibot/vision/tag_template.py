"""Sub-pixel fiducial corners by aligning the marker's known pattern with the image.

Once a marker is decoded its whole pattern is known: every cell edge inside it, not only the
four outer sides, says where it is. `refine_corners` aligns an ideal, slightly blurred image
of the pattern (with a one-cell white margin) with the frame, starting from the homography
the detected corners give, by inverse-compositional Gauss-Newton (Baker and Matthews 2004):
the template's gradients and the step matrix are computed once per marker and size, so a
step costs one small warp and a matrix-vector product (about 0.1 ms for a 19 px marker,
against 0.25 ms for OpenCV's `findTransformECC` on the same crops). The image's gain and
offset are fitted at each step and projected out of the geometric update, so uneven light
does not bias it, and, the pattern and a symmetric blur (optics, or motion blur centred on
the frame's time stamp) being symmetric about the true alignment, neither does blur. On the
renderer's hard 352x288 frames it puts the centre of an 8 cm AprilTag 4x closer to the
truth than AprilTag 3's own corners (tools/tracker_bench.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from gpibot.vision.geometry import mean_side_px
from gpibot.vision.marker import marker_cells

MATCH_CORRELATION = 0.65
"""A quad whose data cells correlate at least this well with a marker's holds that marker.
Measured on 60 of the renderer's hard 352x288 frames of a 17 px 4x4_50 marker (the
simulated bench's): its own quads score 0.69 to 0.80, other ids (1 to 29) on the same quads
at most 0.58, every other quad OpenCV proposed (the card, clutter) at most 0.56. A thin
margin: the match is a fallback for quads OpenCV's reader gives up on, for a known id."""

MIN_CORRELATION = 0.5
"""Below this correlation the pattern does not match the image (occlusion, a wrong quad):
the corners are left as detected."""


@lru_cache(maxsize=64)
def _cells(dictionary: str, marker_id: int) -> int:
    return int(marker_cells(dictionary, marker_id).shape[0])


@lru_cache(maxsize=64)
def _template(dictionary: str, marker_id: int, px_per_cell: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """The pattern with its one-cell white margin, (n + 2) * `px_per_cell` px square, float32
    (white 1, black 0), and its outer corners (4, 2) in its own pixels (centres at integers)
    in OpenCV's order."""
    cells = marker_cells(dictionary, marker_id)
    n = cells.shape[0]
    full = np.ones((n + 2, n + 2), np.float32)
    full[1:-1, 1:-1] = cells
    image = np.kron(full, np.ones((px_per_cell, px_per_cell), np.float32))
    a, b = px_per_cell - 0.5, (n + 1) * px_per_cell - 0.5
    return image, np.array([[a, a], [b, a], [b, b], [a, b]], np.float32)


TEMPLATE_BLUR = 0.8
"""Gaussian blur of the template (sigma, template px; 2 to 4 template px per cell). A blurred
template widens the alignment's reach beyond the step of each cell edge and resembles a
camera's image; on the renderer's 352x288 frames 0.8 put the centre closest to the truth
(0.5: 30 % further off under the hard preset, 1.5: 3x further off)."""


@dataclass(frozen=True)
class _Aligner:
    """What the alignment needs of one template, computed once: the blurred template's
    zero-mean values `tc` (N,) and their squared norm `tt`, the Gauss-Newton step matrix
    `step` (8, N) that maps a residual to a homography update, `norm` (3, 3) from template px
    to [-1, 1] (which conditions the eight parameters alike) and its inverse `denorm`, the
    template's outer corners
    `model` (4, 2) in its own px, and its (width, height)."""

    tc: np.ndarray
    tt: float
    step: np.ndarray
    norm: np.ndarray
    denorm: np.ndarray
    model: np.ndarray
    size: tuple[int, int]


_EYE = np.eye(3)


SMEAR_STEP = 0.25
"""Smears are rounded to this many template px, so a few templates serve a moving robot."""


def _smear_kernel(length: float) -> np.ndarray:
    """A horizontal box (1, k) of `length` template px (> 0), its end taps fractional, sum 1:
    the image of a point moving uniformly by `length` during the exposure."""
    k = math.ceil(length) + 1 | 1  # odd, so the box stays centred
    x = np.arange(k) - k // 2
    taps = np.clip(length / 2 + 0.5 - np.abs(x), 0.0, 1.0)
    return (taps / taps.sum()).astype(np.float32)[None, :]


@lru_cache(maxsize=256)
def _aligner(dictionary: str, marker_id: int, px_per_cell: int, smear_steps: int = 0
             ) -> _Aligner:
    """The aligner for the pattern at `px_per_cell`, smeared along its +x by `smear_steps` *
    `SMEAR_STEP` template px (the robot's travel during the exposure)."""
    image, model = _template(dictionary, marker_id, px_per_cell)
    t = cv2.GaussianBlur(image, (0, 0), TEMPLATE_BLUR, borderType=cv2.BORDER_REPLICATE)
    if smear_steps > 0:
        t = cv2.filter2D(t, -1, _smear_kernel(smear_steps * SMEAR_STEP),
                         borderType=cv2.BORDER_REPLICATE)
    h, w = t.shape
    c = (w - 1) / 2
    norm = np.array([[1 / c, 0, -1], [0, 1 / c, -1], [0, 0, 1]])
    gy, gx = np.gradient(t.astype(np.float64))
    ys, xs = np.mgrid[0:h, 0:w]
    x, y, gx, gy = (xs - c) / c, (ys - c) / c, gx * c, gy * c
    # Steepest-descent images of a homography at the identity (Baker and Matthews 2004).
    radial = gx * x + gy * y
    sd = np.stack([gx * x, gx * y, gx, gy * x, gy * y, gy, -radial * x, -radial * y],
                  axis=-1).reshape(-1, 8)
    tc = (t - t.mean()).ravel().astype(np.float64)
    # Projected out of the template and the constant: the image's gain and offset then
    # move no geometric parameter.
    tn = tc / np.linalg.norm(tc)
    sd -= np.outer(tn, tn @ sd)
    sd -= sd.mean(axis=0)
    step = np.linalg.solve(sd.T @ sd, sd.T)
    return _Aligner(tc, float(tc @ tc), step, norm, np.linalg.inv(norm),
                    model.astype(np.float64), (w, h))


def refine_corners(grey: np.ndarray, corners_px: np.ndarray, dictionary: str,
                   marker_id: int, iterations: int = 5, smear_px: float = 0.0,
                   max_move_cells: float = 0.35) -> np.ndarray:
    """Corners (4, 2) px of marker `marker_id` of `dictionary` in `grey` ((H, W) uint8),
    refined from `corners_px` (4, 2) px, OpenCV's order, integer pixel centres, by at most
    `iterations` Gauss-Newton steps. `smear_px` is how far (px) the marker moved along its
    own +x (the robot's forward) during the exposure: the template is smeared alike. Returns
    the input itself, unchanged, when the alignment does not match (correlation under
    `MIN_CORRELATION`) or moves a corner by more than `max_move_cells` of a cell (0.35: a
    decoder's corners are within a few tenths of a cell; a rough quad, one OpenCV's
    proposal pass found unrefined, may be a whole cell off)."""
    cell = mean_side_px(corners_px) / _cells(dictionary, marker_id)
    # About one template pixel per image pixel, but at least 2 per cell so each cell edge is
    # a step, and at most 4: beyond that a bigger template only costs time.
    s = min(max(round(cell), 2), 4)
    a = _aligner(dictionary, marker_id, s, round(abs(smear_px) * s / cell / SMEAR_STEP))
    h, w = grey.shape
    pad = cell + 3  # the template's one-cell margin, and room to move
    x0, y0 = (max(int(v), 0) for v in corners_px.min(axis=0) - pad)
    x1 = min(int(corners_px[:, 0].max() + pad) + 1, w)
    y1 = min(int(corners_px[:, 1].max() + pad) + 1, h)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return corners_px
    # Float, so that the warped samples keep their sub-grey-level interpolation.
    crop = grey[y0:y1, x0:x1].astype(np.float32)
    start = cv2.getPerspectiveTransform(a.model.astype(np.float32),
                                        (corners_px - [x0, y0]).astype(np.float32))
    warp = start @ a.denorm  # normalised template coordinates -> crop px
    # The template and the step's rows have zero mean, so the image's offset drops out of
    # both products without subtracting its mean.
    for _ in range(iterations):
        seen = cv2.warpPerspective(crop, warp @ a.norm, a.size,
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE).ravel()
        gain = float(seen @ a.tc) / a.tt
        if gain <= 0:  # the pattern's negative: not this marker
            return corners_px
        dp = a.step @ seen / gain
        # Inverse compositional: the update warps the template, so its inverse (to second
        # order, exact enough for steps this small) is applied to the image's warp.
        d = np.array([[dp[0], dp[1], dp[2]], [dp[3], dp[4], dp[5]], [dp[6], dp[7], 0.0]])
        warp = warp @ (_EYE - d + d @ d)
        if np.abs(dp).max() < 1e-3:  # a thousandth of the half side: under 0.01 px here
            break
    centred = float(seen @ seen) - float(seen.sum()) ** 2 / seen.size
    if gain * math.sqrt(a.tt / max(centred, 1e-12)) < MIN_CORRELATION:
        return corners_px
    out = cv2.perspectiveTransform(a.model[None], warp @ a.norm)[0] + (x0, y0)
    # A good start is within a few tenths of a cell; a fit that moves a corner further has
    # slid off (one Swarmathon tag, partly shadowed, moved 1.5 px the wrong way).
    if not np.isfinite(out).all() or np.abs(out - corners_px).max() > max_move_cells * cell:
        return corners_px
    return out


def match_score(grey: np.ndarray, quad_px: np.ndarray, dictionary: str,
                marker_id: int) -> tuple[float, np.ndarray]:
    """How well the quad `quad_px` (4, 2) px of `grey` holds marker `marker_id`: the best
    normalised correlation (-1..1) of the marker's data cells (inside its black border)
    with the image, over the quad's four rotations and both windings, and the quad's
    corners in OpenCV's order for it. The border and the margin are left out: every marker
    of a dictionary shares them, so they would make any marker look like this one."""
    cell = mean_side_px(quad_px) / _cells(dictionary, marker_id)
    s = min(max(round(cell), 2), 4)
    template, model = _template(dictionary, marker_id, s)
    data = template[2 * s:-2 * s, 2 * s:-2 * s]
    t = data - data.mean()
    norm_t = float(np.linalg.norm(t))
    if norm_t == 0:  # a data area of one colour carries no pattern to match
        return -1.0, quad_px
    t /= norm_t
    best, corners = -1.0, quad_px
    for order in (quad_px, quad_px[::-1]):
        for r in range(4):
            q = np.roll(order, -r, axis=0)
            warp = cv2.getPerspectiveTransform(model, q.astype(np.float32))
            patch = cv2.warpPerspective(grey, warp, template.shape[::-1],
                                        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                        borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
            patch = patch[2 * s:-2 * s, 2 * s:-2 * s]
            patch -= patch.mean()
            norm = float(np.linalg.norm(patch))
            score = float((patch * t).sum() / norm) if norm > 0 else -1.0
            if score > best:
                best, corners = score, q
    return best, corners
