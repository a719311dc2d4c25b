"""Finding the robot's marker in a frame, in pixels.

Two kinds of marker (`MarkerConfig.kind`):

- ``disc``: a saturated coloured disc on a white card (the paper's kind). Candidates are
  found by an HSV threshold, external contours and their areas and roundness; the chosen
  blob's centre is the centroid of a *chroma coverage* map, ``max(B,G,R) - min(B,G,R)``
  rescaled between the card and the disc. For a disc on a neutral card chroma is linear in the
  disc's share of a pixel (and stays linear through blur and gain changes), so edge pixels
  count with their true coverage and the centroid is sub-pixel without any edge model.
- ``aruco``: a square fiducial from any OpenCV dictionary, ArUco or AprilTag, through
  `cv2.aruco.ArucoDetector`; it also gives an id and the four corners, hence heading. For
  AprilTag families the default decoder is AprilTag 3 (`gpibot.vision.apriltag3`): one cheap
  OpenCV thresholding pass proposes quads, and AprilTag 3 reads each in a crop just larger
  than the quad. AprilTag 3 reads small, blurred, noisy tags that OpenCV's bit reader loses
  and fits better corners; on crops it costs a fraction of a millisecond, where on a whole
  352x288 frame it costs 10 ms or more.

The tracker searches a window around a predicted pixel position first, and the whole frame if
that finds nothing. The loop's prediction of the marker's heading and of its smear during
the exposure (`Motion`) tells copies of the marker apart and shapes the template the
refinement fits. It never guesses: no candidate, or more than one, is a `Missing` result
with the reason, so an estimator downstream skips the frame instead of jumping.

Frame policy: an empty frame (a camera hiccup) is `Missing`; a frame that can never be right
for this tracker (wrong dtype, a greyscale frame for the colour-based disc tracker) raises
`FrameError`, because every following frame would be wrong in the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from gpibot.config import bounds
from gpibot.errors import GpibotError
from gpibot.vision.apriltag3 import FAMILIES, AprilTag3
from gpibot.vision.geometry import CameraIntrinsics, mean_side_px, undistort_normalized
from gpibot.vision.marker import MarkerConfig, aruco_dictionary
from gpibot.vision.tag_template import MATCH_CORRELATION, match_score, refine_corners

# The AprilTag quad fitter puts pixel centres at +0.5 (its library's convention, which the
# upstream Swarmathon reference corners share); OpenCV, calibration and everything else here
# put them at integer coordinates.
_APRILTAG_PIXEL_SHIFT = 0.5

ROUGH_MOVE_CELLS = 1.0
"""How far (cells) the template refinement may move a corner of a quad that only the
pattern match recognised: its corners are OpenCV's unrefined proposal, on the hard preset's
dim 2 px cells 0.5 to 0.65 of a cell from where the alignment (correlation 0.98) put them,
beyond the 0.35 allowed a decoder's corners."""

# "edge" is ours: OpenCV finds the quad (without refinement), then each side is located
# where the grey level crosses half-way from the black border to the white margin, and the
# corners are the crossings of the lines fitted to those points. OpenCV's methods all place
# the corners of small markers inside the true ones (thresholds shrink the dark border; the
# subpix window catches the inner cells): harmless for the centre, not for the marker's size.
# "template" aligns the decoded marker's whole pattern (tag_template.py). "auto" is
# "template" for the AprilTag 3 decoder and "edge" for OpenCV's.
_REFINEMENT = {
    "auto": cv2.aruco.CORNER_REFINE_NONE,
    "template": cv2.aruco.CORNER_REFINE_NONE,
    "edge": cv2.aruco.CORNER_REFINE_NONE,
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


CORNER_REFINEMENTS = tuple(_REFINEMENT)
"""The corner refinements the tracker offers (`TrackerConfig`'s `corner_refinement`)."""
_APRILTAG3_REFINEMENTS = ("auto", "template", "apriltag", "none")
"""With the AprilTag 3 decoder: "apriltag" is AprilTag's own edge refinement, "none" its
quad fit alone."""


class FrameError(GpibotError):
    """A frame the vision code cannot use at all: wrong type, shape or size."""


@dataclass(frozen=True)
class FiducialSettings:
    """Detector settings for square fiducials (see OpenCV's `aruco::DetectorParameters`)."""

    corner_refinement: str = field(default="auto", metadata=bounds(
        choices=CORNER_REFINEMENTS, doc="corner refinement method"))
    quad_decimate: float = field(default=1.0, metadata=bounds(
        ge=1, doc="AprilTag quad detection decimation (apriltag refinement only)"))
    error_correction_rate: float = field(default=0.6, metadata=bounds(
        ge=0, le=1, doc="share of the dictionary's correctable bits to correct"))
    pixels_per_cell: int = field(default=8, metadata=bounds(
        ge=1, doc="resampling resolution when reading bits, px per cell"))
    min_perimeter_px: float = field(default=40.0, metadata=bounds(
        gt=0, doc="smallest marker perimeter considered, px"))
    decoder: str = field(default="auto", metadata=bounds(
        choices=("auto", "opencv", "apriltag3"),
        doc="who reads the marker: auto is AprilTag 3 for AprilTag families, else OpenCV"))
    candidate_window_px: int = field(default=7, metadata=bounds(
        ge=3, doc="AprilTag 3 decoder: the adaptive-threshold window of the one OpenCV pass "
                  "that proposes quads, px (odd)"))


def fiducial_settings(corner_refinement: str) -> FiducialSettings:
    """The settings for `corner_refinement` whatever the dictionary: OpenCV's own
    refinements (contour, subpix, edge) with OpenCV's decoder, which alone offers them, the
    others with the default decoder (AprilTag 3 for AprilTag families)."""
    opencv = corner_refinement not in _APRILTAG3_REFINEMENTS
    return FiducialSettings(corner_refinement=corner_refinement,
                            decoder="opencv" if opencv else "auto")


@dataclass(frozen=True)
class DiscSettings:
    """Colour-disc thresholds, in OpenCV HSV units (H 0..179, S and V 0..255), and areas in px."""

    hue_tolerance: int = field(default=12, metadata=bounds(ge=0, le=90, doc="+- hue"))
    min_saturation: int = field(default=90, metadata=bounds(ge=0, le=255, doc="S floor"))
    min_value: int = field(default=50, metadata=bounds(ge=0, le=255, doc="V floor"))
    min_area_px: float = field(default=12.0, metadata=bounds(ge=1, doc="smallest blob, px^2"))
    max_area_px: float = field(default=20000.0, metadata=bounds(gt=0, doc="largest, px^2"))
    min_roundness: float = field(default=0.6, metadata=bounds(
        gt=0, le=1, doc="blob area over the area of its enclosing circle"))


@dataclass(frozen=True)
class TrackerConfig:
    """Everything the tracker needs: the marker and how to look for it."""

    marker: MarkerConfig = field(default_factory=MarkerConfig)
    roi_half_px: int = field(default=40, metadata=bounds(
        ge=0, doc="half side of the search window around the prediction, px (the pipeline "
                  "widens it to twice the marker's size); 0: always search the whole frame"))
    fiducial: FiducialSettings = field(default_factory=FiducialSettings)
    disc: DiscSettings = field(default_factory=DiscSettings)
    exposure_s: float = field(default=0.0, metadata=bounds(
        ge=0, le=1, doc="the camera's exposure time (s): with the predicted speed, how far the "
                        "marker smears, which the template refinement models; 0: not modelled"))


@dataclass(frozen=True)
class Detection:
    """The marker found in one frame, in raw (distorted) pixel coordinates.

    `centre_px` is the marker centre (fiducials: the crossing of the diagonals; discs: the
    coverage centroid). `corners_px`, shape (4, 2), are a fiducial's outer corners in OpenCV's
    order (top-left, top-right, bottom-right, bottom-left of the printed marker), else None.
    `heading_px` is the marker's +x direction in the image, rad, counter-clockwise as seen.
    `searched` is "roi" or "frame".
    """

    centre_px: tuple[float, float]
    corners_px: np.ndarray | None
    heading_px: float | None
    marker_id: int | None
    area_px: float
    searched: str


@dataclass(frozen=True)
class Motion:
    """How the loop expects the marker to look in this frame.

    `heading_px` is the predicted heading in the image (rad, as `Detection.heading_px`): of
    several candidates only those within `heading_tol_rad` of it are kept. `smear_px` is
    how far the marker travels along its own +x (the robot's forward) during the exposure,
    px: the template refinement fits a pattern smeared alike.
    """

    heading_px: float | None = None
    heading_tol_rad: float = 0.5
    smear_px: float = 0.0


@dataclass(frozen=True)
class Missing:
    """No usable marker in this frame, and why; `ambiguous` if there were several."""

    reason: str
    searched: str = "frame"
    ambiguous: bool = False


class Tracker:
    """Finds the marker in a frame (`track`), or the markers of several ids in one
    whole-frame pass (`track_frame`). Holds detectors built once from a `TrackerConfig`."""

    def __init__(self, config: TrackerConfig | None = None,
                 camera: CameraIntrinsics | None = None) -> None:
        """`camera`, if known, lets the "edge" refinement fit the marker's sides as straight
        lines in undistorted coordinates (under lens distortion they are curves)."""
        self.config = config or TrackerConfig()
        self.camera = camera
        m = self.config.marker
        if m.kind == "aruco":
            self._dictionary = aruco_dictionary(m.dictionary)
            self._detectors: dict[tuple[int, bool], cv2.aruco.ArucoDetector] = {}
            f = self.config.fiducial
            if f.candidate_window_px % 2 == 0:
                raise GpibotError(f"fiducial.candidate_window_px must be odd, got "
                                  f"{f.candidate_window_px}")
            apriltag = m.dictionary.lower() in FAMILIES
            if f.decoder == "apriltag3" and not apriltag:
                raise GpibotError(f"fiducial.decoder: apriltag3 reads only AprilTag "
                                  f"dictionaries ({', '.join(FAMILIES)}), not "
                                  f"{m.dictionary!r}; use decoder: opencv or auto")
            self._apriltag: dict[float, AprilTag3] | None = (
                {} if apriltag and f.decoder != "opencv" else None)
            if self._apriltag is not None and f.corner_refinement not in _APRILTAG3_REFINEMENTS:
                raise GpibotError(f"fiducial.corner_refinement: {f.corner_refinement} is for "
                                  f"OpenCV's decoder; with AprilTag 3 use one of "
                                  f"{', '.join(_APRILTAG3_REFINEMENTS)} (or decoder: opencv)")
            auto = "template" if self._apriltag is not None else "edge"
            self._refinement = auto if f.corner_refinement == "auto" else f.corner_refinement

    def track(self, image: np.ndarray | None, predicted_px: tuple[float, float] | None = None,
              half_px: int | None = None, motion: Motion | None = None, *,
              marker_id: int | None = None) -> Detection | Missing:
        """Find the marker in `image` ((H, W, 3) uint8 BGR, or (H, W) grey for fiducials).

        With `predicted_px` (u, v) and a non-zero `roi_half_px`, search that window first (of
        half side `half_px` if given, else `roi_half_px`) and the whole frame only if it yields
        nothing; an ambiguous window is not retried. `motion`, if given, is the predicted
        heading and smear (`Motion`). `marker_id` is the fiducial id to look for (None: the
        configured `marker.marker_id`); one tracker serves robots with different ids.
        """
        checked = self._check(image)
        if checked is None:
            return Missing("empty frame")
        found = self._window(checked, predicted_px, half_px, motion, marker_id)
        if found is not None and (isinstance(found, Detection) or found.ambiguous):
            return found
        return self._find(checked, (0, 0), "frame", motion, marker_id)

    def track_window(self, image: np.ndarray | None, predicted_px: tuple[float, float] | None,
                     half_px: int | None = None, motion: Motion | None = None, *,
                     marker_id: int | None = None) -> Detection | Missing | None:
        """The window search of `track` alone: the marker `marker_id` (None: the configured
        one) in the window around `predicted_px` (px), or None where there is no window (no
        prediction, `roi_half_px` 0, a window off the image); the whole frame is never read."""
        checked = self._check(image)
        if checked is None:
            return Missing("empty frame")
        return self._window(checked, predicted_px, half_px, motion, marker_id)

    def track_frame(self, image: np.ndarray | None, marker_ids: Sequence[int],
                    motions: Sequence[Motion | None] = ()) -> list[Detection | Missing]:
        """One whole-frame pass for several fiducials: a `Detection` or `Missing` per id of
        `marker_ids`, in order, each found as `track` finds one (a detection is only ever
        returned for the id it carries). `motions`, if given, holds one `Motion` (or None)
        per id."""
        if self.config.marker.kind != "aruco":
            raise GpibotError("track_frame needs a fiducial marker (kind: aruco): a disc "
                              "carries no id")
        checked = self._check(image)
        if checked is None:
            return [Missing("empty frame") for _ in marker_ids]
        moving = [m or Motion() for m in motions] if motions else [Motion()] * len(marker_ids)
        if len(moving) != len(marker_ids):
            raise GpibotError(f"track_frame: {len(marker_ids)} marker ids but "
                              f"{len(moving)} motions")
        return self._find_fiducials(checked, (0, 0), "frame", list(marker_ids), moving)

    def _window(self, image: np.ndarray, predicted_px: tuple[float, float] | None,
                half_px: int | None, motion: Motion | None,
                marker_id: int | None) -> Detection | Missing | None:
        half = self.config.roi_half_px and (half_px or self.config.roi_half_px)
        if predicted_px is None or half <= 0 or not all(map(math.isfinite, predicted_px)):
            return None
        h, w = image.shape[:2]
        u, v = round(predicted_px[0]), round(predicted_px[1])
        x0, y0 = max(u - half, 0), max(v - half, 0)
        x1, y1 = min(u + half + 1, w), min(v + half + 1, h)
        if x1 - x0 <= 8 or y1 - y0 <= 8:
            return None
        return self._find(image[y0:y1, x0:x1], (x0, y0), "roi", motion, marker_id)

    def _check(self, image: np.ndarray | None) -> np.ndarray | None:
        if image is None or image.size == 0:
            return None
        if image.dtype != np.uint8:
            raise FrameError(f"expected an 8-bit image, got dtype {image.dtype}")
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            raise FrameError(f"expected an (H, W, 3) BGR or (H, W) grey image, "
                             f"got shape {image.shape}")
        if image.ndim == 2 and self.config.marker.kind == "disc":
            raise FrameError(f"the disc tracker needs colour frames, got a greyscale "
                             f"{image.shape[1]}x{image.shape[0]} frame; use a colour camera "
                             f"mode or a fiducial marker")
        return image

    def _find(self, image: np.ndarray, origin: tuple[int, int], searched: str,
              motion: Motion | None, marker_id: int | None) -> Detection | Missing:
        if self.config.marker.kind == "disc":
            return self._find_disc(image, origin, searched)
        want = self.config.marker.marker_id if marker_id is None else marker_id
        return self._find_fiducials(image, origin, searched, [want], [motion or Motion()])[0]

    # -- fiducials ---------------------------------------------------------------------------

    def _detector(self, longest_side: int, one_pass: bool = False) -> cv2.aruco.ArucoDetector:
        # OpenCV sizes its perimeter limits relative to the image; we key detectors by image
        # size so the limit stays the configured number of pixels in crops and full frames.
        det = self._detectors.get((longest_side, one_pass))
        if det is None:
            f = self.config.fiducial
            p = cv2.aruco.DetectorParameters()
            p.cornerRefinementMethod = _REFINEMENT[f.corner_refinement]
            p.aprilTagQuadDecimate = f.quad_decimate
            p.errorCorrectionRate = f.error_correction_rate
            p.perspectiveRemovePixelPerCell = f.pixels_per_cell
            p.minMarkerPerimeterRate = min(f.min_perimeter_px / longest_side, 4.0)
            if one_pass:
                # Only proposes quads (AprilTag 3 reads them): one threshold window instead
                # of OpenCV's three, no refinement.
                p.adaptiveThreshWinSizeMin = f.candidate_window_px
                p.adaptiveThreshWinSizeMax = f.candidate_window_px
                p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
            det = cv2.aruco.ArucoDetector(self._dictionary, p)
            self._detectors[(longest_side, one_pass)] = det
        return det

    def _apriltag3(self, side_px: float) -> AprilTag3:
        # Large tags are found as well on a half-resolution threshold image, and AprilTag
        # refines their edges at full resolution, for a quarter of the cost.
        decimate = 2.0 if side_px > 60 else 1.0
        assert self._apriltag is not None
        det = self._apriltag.get(decimate)
        if det is None:
            # corner_refinement "none" is AprilTag's quad fit without its edge refinement.
            refine = self._refinement != "none"
            det = self._apriltag[decimate] = AprilTag3(self.config.marker.dictionary,
                                                       quad_decimate=decimate,
                                                       refine_edges=refine)
        return det

    def _read_quads(self, grey: np.ndarray, quads: list[np.ndarray],
                    found: list[tuple[np.ndarray, int]],
                    until: Sequence[int] | None = None) -> None:
        """AprilTag 3 on a crop around each quad (4, 2) px of `grey`, appending to `found`
        the tags (corners in `grey`'s pixels, id) not already there; with `until`, only
        until a tag of each of those ids (-1: any) is found."""
        h, w = grey.shape
        for q in quads:
            if until is not None and _all_found(found, until):
                return
            if any(cv2.pointPolygonTest(c.astype(np.float32), q.mean(axis=0), False) >= 0
                   for c, _ in found):
                continue
            side = mean_side_px(q)
            # The white margin AprilTag needs is a cell; a third of the side keeps it and
            # the threshold's surroundings in the crop however OpenCV misjudged the quad.
            pad = 0.35 * side + 3
            x0, y0 = (max(int(v), 0) for v in q.min(axis=0) - pad)
            x1, y1 = int(min(q[:, 0].max() + pad, w - 1)) + 1, int(min(q[:, 1].max() + pad,
                                                                       h - 1)) + 1
            for tag in self._apriltag3(side).detect(grey[y0:y1, x0:x1], (x0, y0)):
                if not any(np.abs(c - tag.corners_px).max() < 2 for c, _ in found):
                    found.append((tag.corners_px, tag.tag_id))

    def _refined(self, grey: np.ndarray, corners: np.ndarray, marker_id: int,
                 smear_px: float = 0.0) -> np.ndarray:
        if self._refinement != "template":
            return corners
        return refine_corners(grey, corners, self.config.marker.dictionary, marker_id,
                              smear_px=smear_px)

    def _detect_apriltag3(self, grey: np.ndarray, whole: bool, wanted: Sequence[int]
                          ) -> tuple[list[np.ndarray], list[int]]:
        """Every tag of the family in `grey` (a frame if `whole`, else a search window):
        quads from one OpenCV pass, each read by AprilTag 3. If that reads none of the
        `wanted` ids (-1: any), a window is read whole by AprilTag 3, a frame is proposed
        quads by OpenCV's full detector."""
        found: list[tuple[np.ndarray, int]] = []
        proposed: list[np.ndarray] = []
        for one_pass in (True, False):
            corners, _, rejected = self._detector(max(grey.shape), one_pass).detectMarkers(grey)
            read = [c.reshape(4, 2).astype(np.float64) for c in corners]
            self._read_quads(grey, read, found)
            # The quads OpenCV could not read cost the most (a frame has a few, mostly
            # clutter); they are read only until the followed markers are found (so a second
            # copy of one that OpenCV cannot read either goes unnoticed: the frame is not
            # called ambiguous), in a window nearest its centre, the prediction, first.
            quads = [c.reshape(4, 2).astype(np.float64) for c in rejected]
            if not whole:
                middle = np.array(grey.shape[::-1]) / 2
                quads.sort(key=lambda q: float(np.abs(q.mean(axis=0) - middle).sum()))
            self._read_quads(grey, quads, found, until=wanted)
            proposed += read + quads
            # Other robots' tags found are no reason to stop looking for the followed ones.
            if _all_found(found, wanted):
                break
            if not whole:
                side = math.sqrt(grey.size) / 4  # the window is about four sides across
                found = [(t.corners_px, t.tag_id) for t in self._apriltag3(side).detect(grey)]
                break
        # AprilTag 3 too loses a small tag in dim light (2 px a cell, the dark side of an
        # unevenly lit floor): a followed one is then recognised by its whole pattern.
        self._match_wanted(grey, proposed, wanted, found)
        return [c for c, _ in found], [i for _, i in found]

    def _match_wanted(self, grey: np.ndarray, quads: Sequence[np.ndarray],
                      wanted: Sequence[int], found: list[tuple[np.ndarray, int]]) -> None:
        """Append to `found` (corners, id) each quad (4, 2) px of `grey` that holds, by its
        whole pattern (`match_score`), a `wanted` id (-1: none) that `found` lacks; a quad
        whose centre lies in a tag already found is passed over, so that the quads two
        detector passes proposed for one tag give one. With the template refinement the
        pattern's alignment must also hold, from the quad's rough corners (OpenCV's, a cell
        off at 2 px a cell: `ROUGH_MOVE_CELLS`): a quad it cannot align is too rough to
        measure the tag by."""
        dictionary = self.config.marker.dictionary
        for want in wanted:
            if want < 0 or any(i == want for _, i in found):
                continue
            for r in quads:
                if any(cv2.pointPolygonTest(c.astype(np.float32), r.mean(axis=0), False) >= 0
                       for c, _ in found):
                    continue
                score, q = match_score(grey, r, dictionary, want)
                if score < MATCH_CORRELATION:
                    continue
                if self._refinement == "template":
                    aligned = refine_corners(grey, q, dictionary, want,
                                             max_move_cells=ROUGH_MOVE_CELLS)
                    if aligned is q:  # refine_corners returns its input if it cannot align
                        continue
                    q = aligned
                found.append((q, want))

    def detect_all(self, image: np.ndarray, origin: tuple[int, int] = (0, 0),
                   smear_px: float = 0.0) -> tuple[list[np.ndarray], list[int]]:
        """Every fiducial of the configured dictionary in `image`: corners, each (4, 2) px in
        OpenCV's order and pixel convention (centres at integers, also for the "apriltag"
        refinement and the AprilTag 3 decoder), and ids. For calibration from floor markers
        and for tests.

        `image` may be a crop whose top-left pixel is `origin` in the full frame; corners are
        returned in full-frame pixels (the camera model applies to those). `smear_px` is the
        markers' travel during the exposure (`Motion`). The AprilTag 3
        decoder reads the whole image here, thoroughly (10 ms or more); the tracker's own
        search takes the quicker route through proposed quads."""
        if self.config.marker.kind != "aruco":
            raise GpibotError("detect_all needs a fiducial marker (kind: aruco)")
        checked = self._check(image)
        if checked is None:
            return [], []
        grey = checked if checked.ndim == 2 else cv2.cvtColor(checked, cv2.COLOR_BGR2GRAY)
        if self._apriltag is not None:
            tags = self._apriltag3(0.0).detect(grey)
            return ([self._refined(grey, t.corners_px, t.tag_id, smear_px) + origin
                     for t in tags],
                    [t.tag_id for t in tags])
        return self._detect_opencv(grey, origin, [self.config.marker.marker_id],
                                   {-1: smear_px})

    def _detect_opencv(self, grey: np.ndarray, origin: tuple[int, int], wanted: Sequence[int],
                       smear_px: dict[int, float]) -> tuple[list[np.ndarray], list[int]]:
        """`detect_all` with OpenCV's decoder, on `grey` (a crop at `origin`): the `wanted`
        ids are also recognised by their whole pattern in quads OpenCV could not read;
        `smear_px` is each id's smear (key -1: every other id's)."""
        shift = np.asarray(origin, dtype=np.float64)
        corners, ids, rejected = self._detector(max(grey.shape)).detectMarkers(grey)
        method = self._refinement
        tags = [(c.reshape(4, 2).astype(np.float64)
                 - (_APRILTAG_PIXEL_SHIFT if method == "apriltag" else 0.0), int(i))
                for c, i in zip(corners, [] if ids is None else ids.ravel(), strict=True)]
        # OpenCV's bit reader loses small, blurred markers whose quads it found; a known
        # marker is recognised in those by its whole pattern instead.
        self._match_wanted(grey, [r.reshape(4, 2).astype(np.float64) for r in rejected],
                           wanted, tags)
        quads, found = [q for q, _ in tags], [i for _, i in tags]
        if method == "edge":
            cells = self._dictionary.markerSize + 2
            quads = [_refine_edges(grey, q, cells, self.camera, shift) for q in quads]
        elif method == "template":
            quads = [self._refined(grey, q, i, smear_px.get(i, smear_px.get(-1, 0.0)))
                     for q, i in zip(quads, found, strict=True)]
        return [q + shift for q in quads], found

    def _find_fiducials(self, image: np.ndarray, origin: tuple[int, int], searched: str,
                        wanted: list[int], motions: list[Motion]) -> list[Detection | Missing]:
        """The marker of each id in `wanted` (-1: any) in `image` (a crop at `origin`, or the
        frame), each told apart from copies of itself by its `motions` entry."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        smear = {w: m.smear_px for w, m in zip(wanted, motions, strict=True)}
        if self._apriltag is None:
            corners, ids = self._detect_opencv(grey, origin, wanted, smear)
        else:
            corners, ids = self._detect_apriltag3(grey, searched == "frame", wanted)
            # Only the followed markers are worth the refinement's time.
            corners = [(self._refined(grey, c, i, smear[i]) if i in smear
                        else self._refined(grey, c, i, smear[-1]) if -1 in smear else c)
                       + origin
                       for c, i in zip(corners, ids, strict=True)]
        return [_pick(corners, ids, want, searched, motion)
                for want, motion in zip(wanted, motions, strict=True)]

    # -- discs -------------------------------------------------------------------------------

    def _find_disc(self, image: np.ndarray, origin: tuple[int, int],
                   searched: str) -> Detection | Missing:
        s = self.config.disc
        hue = self.config.marker.disc_hsv[0]
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        mask = _hue_mask(hsv, hue, s.hue_tolerance, s.min_saturation, s.min_value)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        blobs = []
        for c in contours:
            # Pixel count, not contourArea: the contour runs through pixel centres and
            # undercounts small blobs by about half their perimeter.
            x, y, w, h = cv2.boundingRect(c)
            area = float(np.count_nonzero(mask[y:y + h, x:x + w]))
            if not s.min_area_px <= area <= s.max_area_px:
                continue
            _, r = cv2.minEnclosingCircle(c)
            if area / (math.pi * (r + 0.5) ** 2) < s.min_roundness:
                continue
            blobs.append((c, area))
        if not blobs:
            return Missing(f"no disc of hue {hue} in the {searched}", searched)
        if len(blobs) > 1:
            return Missing(f"ambiguous: {len(blobs)} discs of hue {hue} in the {searched}",
                           searched, True)
        contour, area = blobs[0]
        centre = _coverage_centroid(image, mask, contour)
        u, v = centre[0] + origin[0], centre[1] + origin[1]
        return Detection(centre_px=(float(u), float(v)), corners_px=None, heading_px=None,
                         marker_id=None, area_px=area, searched=searched)


def _pick(corners: list[np.ndarray], ids: list[int], want: int, searched: str,
          motion: Motion) -> Detection | Missing:
    """The one marker of id `want` (-1: any) among `corners` (each (4, 2) px) and `ids`, or
    why there is none: a marker is only ever taken for the id it carries."""
    hits = [(c, i) for c, i in zip(corners, ids, strict=True) if want < 0 or i == want]
    if not hits:
        seen = f" (saw ids {', '.join(map(str, sorted(ids)))})" if ids else ""
        label = "a marker" if want < 0 else f"marker id {want}"
        return Missing(f"no {label} in the {searched}{seen}", searched)
    if len(hits) > 1 and motion.heading_px is not None:
        # The prediction tells copies apart; it never rejects a lone marker, which a
        # wrong prediction (a robot picked up and turned) would then lose for good.
        hits = [h for h in hits if abs(_wrap(marker_heading(h[0]) - motion.heading_px))
                <= motion.heading_tol_rad] or hits
    if len(hits) > 1:
        label = "markers" if want < 0 else f"markers with id {want}"
        return Missing(f"ambiguous: {len(hits)} {label} in the {searched}", searched, True)
    c, marker_id = hits[0]
    centre = _diagonal_crossing(c)
    return Detection(
        centre_px=(float(centre[0]), float(centre[1])), corners_px=c,
        heading_px=marker_heading(c), marker_id=marker_id,
        area_px=float(abs(cv2.contourArea(c.astype(np.float32)))), searched=searched)


def _all_found(found: list[tuple[np.ndarray, int]], wanted: Sequence[int]) -> bool:
    """Whether `found` (corners, id) holds a tag of every id in `wanted` (-1: any tag)."""
    ids = {i for _, i in found}
    return all(bool(ids) if w == -1 else w in ids for w in wanted)


def _hue_mask(hsv: np.ndarray, hue: int, tol: int, s_min: int, v_min: int) -> np.ndarray:
    """uint8 mask of pixels within `tol` of `hue` on OpenCV's circular 0..179 hue scale."""
    lo, hi = hue - tol, hue + tol
    mask = cv2.inRange(hsv, (max(lo, 0), s_min, v_min), (min(hi, 179), 255, 255))
    # The hue circle wraps at 180: a range that crosses it is two ranges.
    if lo < 0:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, (lo + 180, s_min, v_min), (179, 255, 255)))
    if hi > 179:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, (0, s_min, v_min), (hi - 180, 255, 255)))
    return mask


def _coverage_centroid(image: np.ndarray, mask: np.ndarray, contour: np.ndarray,
                       pad: int = 3) -> tuple[float, float]:
    """Centroid (px) of the disc's chroma coverage inside the blob's padded bounding box."""
    x, y, w, h = cv2.boundingRect(contour)
    x0, y0 = max(x - pad, 0), max(y - pad, 0)
    x1, y1 = min(x + w + pad, image.shape[1]), min(y + h + pad, image.shape[0])
    win = image[y0:y1, x0:x1].astype(np.float32)
    chroma = win.max(axis=2) - win.min(axis=2)
    filled = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(filled, [contour], -1, 255, thickness=cv2.FILLED)
    inner = cv2.erode(filled[y0:y1, x0:x1], np.ones((3, 3), np.uint8)) > 0
    fg = float(np.median(chroma[inner])) if inner.any() else float(chroma.max())
    border = np.concatenate([chroma[0], chroma[-1], chroma[:, 0], chroma[:, -1]])
    bg = float(np.median(border))
    weight = np.clip((chroma - bg) / max(fg - bg, 1e-6), 0.0, 1.0)
    total = float(weight.sum())
    if total <= 0:
        m = cv2.moments(contour)
        return (m["m10"] / m["m00"], m["m01"] / m["m00"])
    gy, gx = np.mgrid[y0:y1, x0:x1]
    return (float((weight * gx).sum() / total), float((weight * gy).sum() / total))


def marker_heading(c: np.ndarray) -> float:
    """The +x direction (rad, counter-clockwise as seen) of a marker with corners (4, 2) px."""
    forward = (c[1] + c[2] - c[0] - c[3]) / 2
    return float(math.atan2(-forward[1], forward[0]))


def _wrap(angle: float) -> float:
    """`angle` (rad) in [-pi, pi)."""
    return (angle + math.pi) % math.tau - math.pi


def _diagonal_crossing(c: np.ndarray) -> np.ndarray:
    """Where the diagonals c0-c2 and c1-c3 of a quadrilateral (4, 2) cross."""
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    denom = r[0] * s[1] - r[1] * s[0]
    if abs(denom) < 1e-12:
        return c.mean(axis=0)
    t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / denom
    return p + t * r


def _refine_edges(grey: np.ndarray, quad: np.ndarray, cells: int,
                  camera: CameraIntrinsics | None, origin: np.ndarray) -> np.ndarray:
    """Corners (4, 2) of a dark square on a light margin from sub-pixel edge positions.

    Each side is probed along its normal at points between 20 % and 80 % of its length; the
    edge is where the profile crosses half-way between the dark and the light level (with a
    symmetric blur that is the true edge, whatever the blur's width). The probe reaches 0.6
    of a cell either side, so it stays within the black border and the white margin. A side
    that cannot be measured leaves the quad as OpenCV found it. `quad` and the result are in
    the pixels of `grey`, whose top-left pixel is `origin` in the frame `camera` describes.
    """
    centre = quad.mean(axis=0)
    reach = max(0.6 * mean_side_px(quad) / cells, 1.0)
    offsets = np.arange(-reach, reach + 1e-9, 0.2)
    lines = []
    for i in range(4):
        edge = _side_edge_px(grey, quad[i], quad[(i + 1) % 4], centre, offsets)
        if edge is None:
            return quad
        if camera is not None:
            edge = _undistort_px(edge + origin, camera)
        mean = edge.mean(axis=0)
        _, _, vt = np.linalg.svd(edge - mean)
        lines.append((mean, vt[0]))
    out = _corners_of_lines(lines)
    if out is None:
        return quad
    if camera is not None:
        out = _distort_px(out, camera) - origin
    if np.abs(out - quad).max() > reach * 2:
        return quad
    return out


def _side_edge_px(grey: np.ndarray, p: np.ndarray, q: np.ndarray, centre: np.ndarray,
                  offsets: np.ndarray) -> np.ndarray | None:
    """Sub-pixel edge points (N, 2), px, along the side p -> q of a quad centred at `centre`,
    probed at `offsets` (px) along the outward normal; None where fewer than 3 profiles have
    contrast and cross the half-way level once (or the side is under 4 px)."""
    length = float(np.linalg.norm(q - p))
    if length < 4:
        return None
    d = (q - p) / length
    n = np.array([d[1], -d[0]])
    if np.dot(n, (p + q) / 2 - centre) < 0:
        n = -n
    ts = np.linspace(0.2, 0.8, max(4, int(length / 1.5)))
    base = p[None] + ts[:, None] * (q - p)[None]
    pts = base[:, None, :] + offsets[None, :, None] * n[None, None, :]
    prof = cv2.remap(grey, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    dark = prof[:, :2].mean(axis=1, keepdims=True)
    light = prof[:, -2:].mean(axis=1, keepdims=True)
    level = prof - (dark + light) / 2
    # A usable profile has contrast and crosses the half-way level exactly once.
    up = (level[:, :-1] < 0) & (level[:, 1:] >= 0)
    ok = ((light - dark).ravel() > 10) & (up.sum(axis=1) == 1)
    if ok.sum() < 3:
        return None
    rows = np.flatnonzero(ok)
    k = up[rows].argmax(axis=1)
    lo, hi = level[rows, k], level[rows, k + 1]
    edge: np.ndarray = base[rows] + (offsets[k] + 0.2 * (-lo / (hi - lo)))[:, None] * n
    return edge


def _corners_of_lines(lines: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray | None:
    """Corners (4, 2): corner i where side i - 1 meets side i, each side a (point,
    direction) line; None where two neighbouring sides are parallel."""
    out = np.empty((4, 2))
    for i in range(4):
        (a, da), (b, db) = lines[i - 1], lines[i]
        m = np.column_stack([da, -db])
        if abs(np.linalg.det(m)) < 1e-9:
            return None
        s_, _ = np.linalg.solve(m, b - a)
        out[i] = a + s_ * da
    return out


def _undistort_px(pixels: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Raw pixels (N, 2) to the pixels of the same camera without distortion."""
    norm = undistort_normalized(pixels, camera)
    return norm * [camera.fx, camera.fy] + [camera.cx, camera.cy]


def _distort_px(pixels: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """The inverse of `_undistort_px`."""
    norm = (pixels - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    obj = np.column_stack([norm, np.ones(len(norm))])
    img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), camera.matrix, camera.dist_array)
    return img.reshape(-1, 2)
