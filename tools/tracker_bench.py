"""gpibot's tracker side by side with AprilTag 3 (pupil-apriltags) and plain OpenCV
`ArucoDetector`, on the same rendered frames, and on the Swarmathon photos.

    python tools/tracker_bench.py [--frames 300] [--frames-hd 100] [--passes 3] [--json]
    python tools/tracker_bench.py --robots 1,4,8,16 [--frames 60] [--dictionary 4x4_50]

Blocks: 352x288 and 1280x720, in the renderer's "default" and "hard" camera presets
(`gpibot.testing.blocks.CAMERA_PRESETS`), an 8 cm apriltag_36h11 marker (and a 6 cm disc for
the disc tracker), the robot at seeded random poses moving at 0.17 m/s and turning at up to
+-2 rad/s. Every detector runs on one thread; the detectors run interleaved frame by frame,
in a seeded random order, for `--passes` passes. Times are the calling thread's CPU time
(`time.thread_time`), not the wall clock: on a loaded machine a call of a millisecond or
two is often descheduled part-way, and its wall time then measures the other processes.
Compare ratios, and read the load average printed with the figures.

Per detector and block: the share of frames found (the marker's id within 3 px of the
truth), false detections (any other), centre and corner error against the renderer's truth
(px; mean and p95), and the time of a whole-frame search and of a search window around a
prediction 2 to 3 px off the truth (ms; median and p99 over frames and passes). The window
is what the pipeline uses: half side max(40 px, twice the marker's side).

Detectors: "gpibot" is the tracker as configured by default (AprilTag 3 reading quads that
one OpenCV pass proposes), "gpibot opencv" the tracker with OpenCV's decoder and the edge
refinement (the tracker before AprilTag 3), "apriltag3 d1" and "d2" pupil-apriltags with
quad_decimate 1 and 2 and decode_sharpening 0.25 (restored; see gpibot.vision.apriltag3),
"opencv" a default `cv2.aruco.ArucoDetector`; "gpibot disc" the disc tracker on the disc
blocks.

With ``--robots``, the cost per frame of tracking a group instead (`GroupMeasurer`, the
pipeline's whole measurement: tracker, undistortion, mapping to the floor; rendering
excluded): per N, `--frames` frames with N robots carrying distinct tags (ids 0..N-1) at
seeded random poses 0.2 m or more apart, moving as above. Each frame is measured twice: all
robots lost (one whole-frame pass for all), then each robot in its window around a
prediction 2 to 3 px off its truth (the loop's steady state). Median and p99 (ms) of the
calling thread's CPU time per frame, their ratio to N = 1, and the share of robots found
within 3 px of their truth; the row "single" is `VisionMeasurer`, what a session with one
robot runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gpibot.testing.blocks import Shot, render_block, render_group_block, scene
from gpibot.vision.apriltag3 import AprilTag3
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import Frame
from gpibot.vision.group import GroupMeasurer, Prediction
from gpibot.vision.marker import MarkerConfig, aruco_dictionary
from gpibot.vision.pipeline import Measurement, VisionMeasurer
from gpibot.vision.tracker import Detection, FiducialSettings, Tracker, TrackerConfig

TAG = MarkerConfig(kind="aruco", dictionary="apriltag_36h11", size_m=0.08)
DISC = MarkerConfig(kind="disc", size_m=0.06)
SWARMATHON = Path(__file__).resolve().parents[1] / "tests" / "data" / "apriltag_swarmathon"
HIT_PX = 3.0

Quads = list[tuple[int, np.ndarray]]
"""(id, corners (4, 2) px in OpenCV's order) per marker found; a disc is id 0 with its centre
as a (1, 2) array."""


def _window(shot: Shot, width: int, rng: np.random.Generator) -> tuple[tuple[float, float], int]:
    side = math.sqrt(abs(cv2.contourArea(shot.corners_px.astype(np.float32)))) \
        if shot.corners_px is not None else 19.0 * width / 352
    offset = rng.uniform(2, 3) * np.array([math.cos(a := rng.uniform(0, math.tau)), math.sin(a)])
    return (shot.centre_px[0] + offset[0], shot.centre_px[1] + offset[1]), max(40, round(2 * side))


def _crop(image: np.ndarray, hint: tuple[float, float], half: int
          ) -> tuple[np.ndarray, tuple[int, int]]:
    u, v = round(hint[0]), round(hint[1])
    x0, y0 = max(u - half, 0), max(v - half, 0)
    return image[y0:v + half + 1, x0:u + half + 1], (x0, y0)


def _tracker(settings: TrackerConfig, intrinsics) -> Callable:
    tracker = Tracker(settings, intrinsics)

    def run(image, hint=None, half=None) -> Quads:
        d = tracker.track(image, hint, half)
        if not isinstance(d, Detection):
            return []
        if d.corners_px is None:
            return [(0, np.array([d.centre_px]))]
        return [(int(d.marker_id or 0), d.corners_px)]
    return run


def _apriltag3(decimate: float) -> Callable:
    det = AprilTag3(TAG.dictionary, quad_decimate=decimate)

    def run(image, hint=None, half=None) -> Quads:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        crop, origin = (grey, (0, 0)) if hint is None else _crop(grey, hint, half)
        return [(t.tag_id, t.corners_px) for t in det.detect(crop, origin)]
    return run


def _opencv() -> Callable:
    det = cv2.aruco.ArucoDetector(aruco_dictionary(TAG.dictionary),
                                  cv2.aruco.DetectorParameters())

    def run(image, hint=None, half=None) -> Quads:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        crop, origin = (grey, (0, 0)) if hint is None else _crop(grey, hint, half)
        corners, ids, _ = det.detectMarkers(crop)
        if ids is None:
            return []
        return [(int(i), c.reshape(4, 2).astype(np.float64) + origin)
                for c, i in zip(corners, ids.ravel(), strict=True)]
    return run


def _centre(q: np.ndarray) -> np.ndarray:
    if len(q) == 1:
        return q[0]
    p, r, s = q[0], q[2] - q[0], q[3] - q[1]
    t = ((q[1] - p) @ np.array([s[1], -s[0]])) / (r @ np.array([s[1], -s[0]]))
    return p + t * r


def _score(found: Quads, shot: Shot, tally: dict) -> None:
    hit = False
    for marker_id, q in found:
        err = float(np.linalg.norm(_centre(q) - shot.centre_px))
        if marker_id == 0 and err <= HIT_PX and not hit:
            hit = True
            tally["centre"].append(err)
            if shot.corners_px is not None:
                tally["corner"].extend(np.linalg.norm(q - shot.corners_px, axis=1))
        else:
            tally["false"] += 1
    tally["found"] += hit


def _stats(values: list[float], scale: float = 1.0) -> dict:
    if not values:
        return {"mean": None, "p95": None}
    a = scale * np.asarray(values)
    return {"mean": round(float(a.mean()), 4), "p95": round(float(np.percentile(a, 95)), 4)}


def _times(values: list[float]) -> dict:
    a = 1e3 * np.asarray(values)
    return {"median_ms": round(float(np.median(a)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3)}


def bench_block(width: int, height: int, preset: str, marker: MarkerConfig, n: int,
                passes: int, seed: int) -> dict:
    """Every detector that reads `marker` on one block; see the module's docstring."""
    cfg = scene(width, height, marker, preset, seed=seed)
    shots = render_block(cfg, n, seed)
    intrinsics = cfg.intrinsics()
    if marker.kind == "disc":
        detectors = {"gpibot disc": _tracker(TrackerConfig(marker=marker), intrinsics)}
    else:
        detectors = {
            "gpibot": _tracker(TrackerConfig(marker=marker), intrinsics),
            "gpibot opencv": _tracker(TrackerConfig(marker=marker, fiducial=FiducialSettings(
                decoder="opencv", corner_refinement="edge")), intrinsics),
            "gpibot at3 only": _tracker(TrackerConfig(marker=marker, fiducial=FiducialSettings(
                corner_refinement="apriltag")), intrinsics),
            "apriltag3 d1": _apriltag3(1.0),
            "apriltag3 d2": _apriltag3(2.0),
            "opencv": _opencv(),
        }
    rng = np.random.default_rng([seed, width, 0x7B])
    windows = [_window(s, width, rng) for s in shots]
    tallies: dict[str, dict[str, Any]] = {
        name: {"found": 0, "false": 0, "centre": [], "corner": [], "frame": [], "window": [],
               "window_found": 0} for name in detectors}
    order = list(detectors)
    for p in range(passes):
        for shot, (hint, half) in zip(shots, windows, strict=True):
            rng.shuffle(order)
            for name in order:
                run, tally = detectors[name], tallies[name]
                t0 = time.thread_time()
                found = run(shot.image)
                tally["frame"].append(time.thread_time() - t0)
                t0 = time.thread_time()
                in_window = run(shot.image, hint, half)
                tally["window"].append(time.thread_time() - t0)
                if p == 0:
                    _score(found, shot, tally)
                    tally["window_found"] += any(
                        i == 0 and np.linalg.norm(_centre(q) - shot.centre_px) <= HIT_PX
                        for i, q in in_window)
    rows = []
    for name, t in tallies.items():
        rows.append({"detector": name, "size": f"{width}x{height}", "preset": preset,
                     "frames": n, "found": round(t["found"] / n, 4),
                     "window_found": round(t["window_found"] / n, 4), "false": t["false"],
                     "centre_px": _stats(t["centre"]), "corner_px": _stats(t["corner"]),
                     "frame_time": _times(t["frame"]), "window_time": _times(t["window"])})
    return {"block": f"{width}x{height} {preset} {marker.kind}", "rows": rows}


def _found_share(measured: list[Measurement], truths: tuple[tuple[float, ...], ...],
                 m_per_px: float) -> float:
    """The share of robots measured within `HIT_PX` (as metres at the view's scale) of
    their truth."""
    hits = sum(m.xy_m is not None and math.dist(m.xy_m, t[:2]) <= HIT_PX * m_per_px
               for m, t in zip(measured, truths, strict=True))
    return hits / len(truths)


def bench_group(width: int, height: int, preset: str, dictionary: str, counts: list[int],
                n: int, passes: int, seed: int) -> list[dict]:
    """The group's cost per frame at each robot count of `counts`; see the module's
    docstring."""
    marker = MarkerConfig(kind="aruco", dictionary=dictionary, size_m=TAG.size_m)
    cfg = scene(width, height, marker, preset, seed=seed)
    m_per_px = cfg.field_of_view_m / width
    rng = np.random.default_rng([seed, width, 0x6C])
    cam = cfg.intrinsics()
    floor = FloorCalibration(cam, cfg.camera_pose())
    rows = []
    for count in counts:
        shots = render_group_block(cfg, n, seed, list(range(count)))
        group = GroupMeasurer(floor, TrackerConfig(marker=marker), list(range(count)))
        single = VisionMeasurer(floor, TrackerConfig(marker=marker)) if count == 1 else None
        predicted = []
        for shot in shots:
            near = []
            for x, y, theta in shot.poses:
                a = rng.uniform(0, math.tau)
                off = rng.uniform(2, 3) * m_per_px
                near.append(Prediction((x + off * math.cos(a), y + off * math.sin(a)), 0.17,
                                       theta))
            predicted.append(near)
        # Untimed: the first calls build the detectors for each image size.
        group.measure_all(Frame(shots[0].image, 0.0, 0), [None] * count)
        group.measure_all(Frame(shots[0].image, 0.0, 0), predicted[0])
        if single is not None:
            single.measure(Frame(shots[0].image, 0.0, 0), predict_xy=predicted[0][0].xy_m)
        times: dict[str, list[float]] = {"whole": [], "windows": [], "single": []}
        found = {"whole": [], "windows": [], "single": []}
        for p in range(passes):
            for k, (shot, near) in enumerate(zip(shots, predicted, strict=True)):
                frame = Frame(shot.image, k / cfg.fps, k)
                group.reset()
                t0 = time.thread_time()
                whole = group.measure_all(frame, [None] * count)
                t1 = time.thread_time()
                windows = group.measure_all(frame, near)
                t2 = time.thread_time()
                times["whole"].append(t1 - t0)
                times["windows"].append(t2 - t1)
                done = {"whole": whole, "windows": windows}
                if single is not None:
                    (x, y), theta = near[0].xy_m, near[0].theta_rad
                    t0 = time.thread_time()
                    alone = single.measure(frame, predict_xy=(x, y), predict_theta=theta,
                                           predict_speed_mps=0.17)
                    times["single"].append(time.thread_time() - t0)
                    done["single"] = [alone]
                if p == 0:
                    for key, measured in done.items():
                        found[key].append(_found_share(measured, shot.poses, m_per_px))
        row: dict[str, Any] = {"size": f"{width}x{height}", "preset": preset,
                               "dictionary": dictionary, "robots": count, "frames": n}
        for key in ("whole", "windows", "single"):
            if times[key]:
                row[key] = {**_times(times[key]), "found": round(float(np.mean(found[key])), 4)}
        rows.append(row)
    base = rows[0]
    for row in rows:
        for key in ("whole", "windows"):
            row[key]["ratio"] = round(row[key]["median_ms"] / base[key]["median_ms"], 2)
    return rows


def _print_group(rows: list[dict]) -> None:
    first = rows[0]
    print(f"\n{first['size']} {first['preset']} {first['dictionary']}: {first['frames']} "
          f"frames per robot count; CPU ms per frame, median / p99 (ratio of medians to "
          f"N = {first['robots']}), found")
    print(f"{'robots':<8}{'windows':>28}{'found':>8}{'whole frame':>28}{'found':>8}")
    for r in rows:
        cells = ""
        for key in ("windows", "whole"):
            t = r[key]
            cells += (f"{t['median_ms']:>11.2f} / {t['p99_ms']:<6.2f}({t['ratio']:>5.2f}x)"
                      f"{t['found']:>8.1%}")
        print(f"{r['robots']:<8}{cells}")
        if "single" in r:
            t = r["single"]
            print(f"{'single':<8}{t['median_ms']:>11.2f} / {t['p99_ms']:<6.2f}{'':8}"
                  f"{t['found']:>8.1%}")


def _reference(path: Path) -> list[tuple[int, np.ndarray]]:
    tags = []
    for line in path.read_text().splitlines():
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
        # Upstream's corners: pixel centres at +0.5, listed from the top-right anticlockwise.
        tags.append((int(nums[0]), (np.array(nums[1:]).reshape(4, 2) - 0.5)[[1, 0, 3, 2]]))
    return tags


def bench_swarmathon() -> list[dict]:
    """Tags found and false on the three Swarmathon photos, per detector, against upstream's
    reference (a tag counts if its id is listed and its corners are within 3 px)."""
    import pupil_apriltags

    any_tag = MarkerConfig(kind="aruco", dictionary=TAG.dictionary, marker_id=-1)
    gpibot = Tracker(TrackerConfig(marker=any_tag))
    shipped = pupil_apriltags.Detector("tag36h11", nthreads=1, quad_decimate=1.0)
    ocv = cv2.aruco.ArucoDetector(aruco_dictionary(TAG.dictionary),
                                  cv2.aruco.DetectorParameters())
    restored = AprilTag3(TAG.dictionary)

    def pupil_shipped(grey):
        return [(d.tag_id, np.asarray(d.corners)[[1, 0, 3, 2]] - 0.5)
                for d in shipped.detect(grey)]

    def opencv(grey):
        corners, ids, _ = ocv.detectMarkers(grey)
        return [] if ids is None else [(int(i), c.reshape(4, 2))
                                       for c, i in zip(corners, ids.ravel(), strict=True)]

    detectors = {
        "gpibot": lambda g: list(zip(*reversed(gpibot.detect_all(g)), strict=True)),
        "apriltag3 d1 as shipped (sharpening 0)": pupil_shipped,
        "apriltag3 d1, sharpening 0.25": lambda g: [(t.tag_id, t.corners_px)
                                                    for t in restored.detect(g)],
        "opencv": opencv,
    }
    rows = []
    for name, run in detectors.items():
        found = false = expected = 0
        for jpg in sorted(SWARMATHON.glob("*.jpg")):
            reference = _reference(jpg.with_suffix(".txt"))
            expected += len(reference)
            for marker_id, q in run(cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)):
                ok = any(i == marker_id and np.abs(q - r).max() <= HIT_PX for i, r in reference)
                found += ok
                false += not ok
        rows.append({"detector": name, "found": found, "of": expected, "false": false})
    # pupil's own destructor frees in the wrong order (see gpibot.vision.apriltag3).
    shipped.tag_detector_ptr = None
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None,
                        help="frames per 352x288 block (default 300; with --robots, frames per "
                             "robot count, default 60)")
    parser.add_argument("--frames-hd", type=int, default=100, help="frames per 1280x720 block")
    parser.add_argument("--passes", type=int, default=3, help="timing passes per frame")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--sizes", default="352x288,1280x720")
    parser.add_argument("--presets", default="default,hard")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--robots", default="",
                        help="robot counts (e.g. 1,4,8,16): the group's cost per frame instead "
                             "of the detectors side by side")
    parser.add_argument("--dictionary", default=TAG.dictionary,
                        help="the group's marker dictionary (with --robots)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if args.robots:
        counts = [int(v) for v in args.robots.split(",")]
        groups = []
        for size in args.sizes.split(","):
            width, height = (int(v) for v in size.split("x"))
            for preset in args.presets.split(","):
                groups.append(bench_group(width, height, preset, args.dictionary, counts,
                                          args.frames or 60, args.passes, args.seed))
        if args.json:
            print(json.dumps({"load_average": os.getloadavg(), "groups": groups}, indent=1))
            return
        print(f"load average {os.getloadavg()}")
        for rows in groups:
            _print_group(rows)
        return
    blocks = []
    for size in args.sizes.split(","):
        width, height = (int(v) for v in size.split("x"))
        n = (args.frames or 300) if width <= 352 else args.frames_hd
        for preset in args.presets.split(","):
            for marker in (TAG, DISC):
                blocks.append(bench_block(width, height, preset, marker, n, args.passes,
                                          args.seed))
    report: dict[str, Any] = {"load_average": os.getloadavg(), "blocks": blocks,
              "swarmathon": bench_swarmathon()}
    if args.json:
        print(json.dumps(report, indent=1))
        return
    print(f"load average {report['load_average']}")
    for b in blocks:
        print(f"\n{b['block']}: {b['rows'][0]['frames']} frames")
        print(f"{'detector':<16}{'found':>7}{'window':>8}{'false':>6}{'centre mean/p95':>17}"
              f"{'corner mean/p95':>17}{'frame ms med/p99':>18}{'window ms':>13}")
        for r in b["rows"]:
            c, k, f, w = r["centre_px"], r["corner_px"], r["frame_time"], r["window_time"]
            ks = f"{k['mean']:.3f}/{k['p95']:.3f}" if k["mean"] is not None else "-"
            cs = f"{c['mean']:.3f}/{c['p95']:.3f}" if c["mean"] is not None else "-"
            print(f"{r['detector']:<16}{r['found']:>7.1%}{r['window_found']:>8.1%}"
                  f"{r['false']:>6}{cs:>17}{ks:>17}"
                  f"{f['median_ms']:>9.2f}/{f['p99_ms']:<8.2f}"
                  f"{w['median_ms']:>6.2f}/{w['p99_ms']:<6.2f}")
    print("\nSwarmathon photos")
    for r in report["swarmathon"]:
        print(f"{r['detector']:<40}{r['found']:>3} of {r['of']}, {r['false']} false")


if __name__ == "__main__":
    main()
