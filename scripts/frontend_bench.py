#!/usr/bin/env python3
"""The image front end against OpenCV on the Model House images.

    target/venv/bin/python scripts/frontend_bench.py [--corners 2000]

Imports ../shared/datasets/vgg-model-house (read in place), runs
`waymark features --corners N` over its 10 frames, and on the same images:
- corner quality: the fraction of the dataset's reference corners
  (`.corners`, from a Harris detector) that have one of our first-frame
  detections within 1.5 and 3 px, beside OpenCV's goodFeaturesToTrack +
  cornerSubPix with the same count;
- tracking: of the dataset's frame-to-frame corner matches (`nview-corners`)
  whose frame-k corner lies within 1.5 px of one of our tracks, the
  fraction our track carries to within 2 px of the frame-(k+1) corner;
  OpenCV's calcOpticalFlowPyrLK (21 x 21, 3 levels, forward-backward check
  at 1 px) from the same frame-k track positions, scored the same way;
- time per frame: detection, tracking and line segments (waymark's own
  timers), beside goodFeaturesToTrack + cornerSubPix,
  calcOpticalFlowPyrLK (forward and back) and createLineSegmentDetector,
  on the Model House images and on the rendered frames of a synthetic
  scene (`waymark synth hallway`).

With --check, exits 1 when one of the README's claims no longer holds:
corner recall within 3 px and track reproduction each at least OpenCV's
less one point (measured 0.635 / 0.616 and 0.685 / 0.676), and the Model
House image work at most --time-ratio (1.0) times OpenCV's (measured
0.59-0.78x on this 2-core VM, whose timings vary by 10 % and more; CI
passes 1.2), and hybrid on the Model House frames alone (30 % of its
points, all its lines, no faces) at least --hybrid-fps (30) frames a second
end to end with 9 of 10 frames ok, each within 0.75 degree of the reference
(measured 42 frames/s, 9/10, worst 0.50; CI passes 25).
"""
import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from common import BIN

ap = argparse.ArgumentParser()
ap.add_argument("--corners", type=int, default=2000)
ap.add_argument("--synthetic", default="hallway", help="a synth scene whose rendered frames are timed too")
ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "datasets", "vgg-model-house"))
ap.add_argument("--check", action="store_true", help="exit 1 when a README claim no longer holds")
ap.add_argument("--time-ratio", type=float, default=1.0,
                help="with --check: the largest Model House time ratio to OpenCV allowed (CI, on a shared VM, passes 1.2)")
ap.add_argument("--hybrid-fps", type=float, default=30.0,
                help="with --check: the fewest Model House hybrid frames a second allowed (CI passes 25)")
a = ap.parse_args()
failures = []


def claim(ok, what):
    if not ok:
        failures.append(what)
cv2.setNumThreads(2)

data = os.path.abspath(a.data)
imgs = [cv2.imread(os.path.join(data, "images", f"house.{i:03d}.pgm"), cv2.IMREAD_GRAYSCALE) for i in range(10)]
ref = [np.loadtxt(os.path.join(data, "correspondences", f"house.{i:03d}.corners")) for i in range(10)]
nview = [line.split() for line in open(os.path.join(data, "correspondences", "house.nview-corners"))]

with tempfile.TemporaryDirectory() as tmp:
    seq = os.path.join(tmp, "house")
    subprocess.run([BIN, "import", "vgg", data, "--out", seq], check=True, capture_output=True)
    os.unlink(os.path.join(seq, "observations.csv"))
    feat = os.path.join(tmp, "found.csv")
    # timings on a shared 2-core machine vary run to run: the best of 3 runs
    # (of the per-frame medians), for waymark and for OpenCV alike
    runs = []
    for _ in range(3):
        out = subprocess.run([BIN, "features", seq, "--out", feat, "--corners", str(a.corners)],
                             check=True, capture_output=True, text=True).stdout
        rows = [l.split() for l in out.strip().splitlines()[1:]]
        runs.append(np.array([[float(r[8]), float(r[9]), float(r[10])] for r in rows]))
    house_segments = [int(r[3]) for r in rows]
    tracks = {}
    for r in csv.DictReader(open(feat)):
        if r["kind"] == "point" and r["id"].startswith("c"):
            tracks.setdefault(int(r["frame"]), {})[r["id"]] = np.array([float(r["u"]), float(r["v"])])


def recall(found, reference, radius):
    d = np.linalg.norm(reference[:, None, :] - found[None, :, :], axis=2).min(axis=1)
    return float((d <= radius).mean())


# corner quality, frame 0
ours0 = np.array(list(tracks[0].values()))
t0 = time.perf_counter()
cv_c = cv2.goodFeaturesToTrack(imgs[0], len(ours0), 0.01, 7)
cv_c = cv2.cornerSubPix(imgs[0], cv_c, (3, 3), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.01))
cv_c = cv_c.reshape(-1, 2)
print(f"corners, frame 0: waymark {len(ours0)}, OpenCV {len(cv_c)}; reference {len(ref[0])}")
for r in (1.5, 3.0):
    print(f"  reference corners within {r} px: waymark {recall(ours0, ref[0], r):.3f}, OpenCV {recall(cv_c, ref[0], r):.3f}")
mine, theirs = recall(ours0, ref[0], 3.0), recall(cv_c, ref[0], 3.0)
claim(mine >= theirs - 0.01, f"corner recall within 3 px {mine:.3f} against OpenCV's {theirs:.3f}")

# tracking: the dataset's consecutive matches, both trackers from our frame-k positions
lk = dict(winSize=(21, 21), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01))
ours_ok = cv_ok = total = 0
lk_ms = []
for k in range(9):
    ids = list(tracks.get(k, {}).keys())
    if not ids:
        continue
    p0 = np.array([tracks[k][i] for i in ids], np.float32)
    t = time.perf_counter()
    p1, st, _ = cv2.calcOpticalFlowPyrLK(imgs[k], imgs[k + 1], p0.reshape(-1, 1, 2), None, **lk)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(imgs[k + 1], imgs[k], p1, None, **lk)
    lk_ms.append((time.perf_counter() - t) * 1e3)
    good = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm((pb - p0.reshape(-1, 1, 2)).reshape(-1, 2), axis=1) <= 1.0)
    p1 = p1.reshape(-1, 2)
    for row in nview:
        ci, cj = row[k], row[k + 1]
        if ci == "*" or cj == "*":
            continue
        a0, a1 = ref[k][int(ci)], ref[k + 1][int(cj)]
        d = np.linalg.norm(p0 - a0, axis=1)
        n = int(d.argmin())
        if d[n] > 1.5:
            continue
        total += 1
        nxt = tracks.get(k + 1, {}).get(ids[n])
        if nxt is not None and np.linalg.norm(nxt - a1) <= 2.0:
            ours_ok += 1
        if good[n] and np.linalg.norm(p1[n] - a1) <= 2.0:
            cv_ok += 1
print(f"tracking: {total} reference matches start at a track; carried to within 2 px: "
      f"waymark {ours_ok / max(total, 1):.3f}, OpenCV LK {cv_ok / max(total, 1):.3f}")
claim(ours_ok >= cv_ok - 0.01 * total, f"track reproduction {ours_ok}/{total} against OpenCV's {cv_ok}/{total}")

# time per frame
med = np.median
lsd = cv2.createLineSegmentDetector()


def opencv_times(images, n):
    """Best of 3 of the per-frame medians: detection, LK forward and back, LSD."""
    best = None
    for _ in range(3):
        gftt_ms, lsd_ms, lk2 = [], [], []
        for k, im in enumerate(images):
            t = time.perf_counter()
            c = cv2.goodFeaturesToTrack(im, n, 0.01, 7)
            cv2.cornerSubPix(im, c, (3, 3), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.01))
            gftt_ms.append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            lsd.detect(im)
            lsd_ms.append((time.perf_counter() - t) * 1e3)
            if k + 1 < len(images):
                t = time.perf_counter()
                q, st, _ = cv2.calcOpticalFlowPyrLK(im, images[k + 1], c, None, **lk)
                cv2.calcOpticalFlowPyrLK(images[k + 1], im, q, None, **lk)
                lk2.append((time.perf_counter() - t) * 1e3)
        cv = (med(gftt_ms), med(lk2), med(lsd_ms))
        best = cv if best is None or sum(cv) < sum(best) else best
    return best


def report(name, runs, images, n, segments):
    best = opencv_times(images, n)
    cv_segs = [int((np.linalg.norm(l[:, 0, 2:] - l[:, 0, :2], axis=1) >= 10).sum()) for l in (lsd.detect(im)[0] for im in images)]
    print(f"{name}: segments of 10 px or more per frame, median: waymark {med(segments):.0f}, OpenCV LSD {med(cv_segs):.0f}")
    times = min(runs, key=lambda r: med(r[:, 0]) + med(r[1:, 1]) + med(r[:, 2]))
    h, w = images[0].shape
    print(f"{name}, {w}x{h}, median ms per frame (waymark / OpenCV), best of 3: detection {med(times[:, 0]):.1f} / {best[0]:.1f}, "
          f"tracking {med(times[1:, 1]):.1f} / {best[1]:.1f} ({n} points forward and back), "
          f"segments {med(times[:, 2]):.1f} / {best[2]:.1f}")
    ours_total = med(times[:, 0]) + med(times[1:, 1]) + med(times[:, 2])
    print(f"  image work per frame: waymark {ours_total:.1f} ms, OpenCV {sum(best):.1f} ms ({ours_total / sum(best):.2f}x)")
    return ours_total / sum(best)


ratio = report("Model House", runs, imgs, a.corners, house_segments)
claim(ratio <= a.time_ratio, f"Model House image work {ratio:.2f}x OpenCV's time (at most {a.time_ratio})")

# hybrid on the Model House frames alone (a model of 30 % of its points and
# all its lines, no faces; frame 0's reference pose as a prior, 1 degree and
# 0.1): `waymark run` end to end, process start to results written, best of
# 3; the ok frames' rotation against the reference, from the run's summary
with tempfile.TemporaryDirectory() as tmp:
    seq = os.path.join(tmp, "house")
    subprocess.run([BIN, "import", "vgg", data, "--out", seq, "--model-fraction", "0.3", "--line-fraction", "1"],
                   check=True, capture_output=True)
    os.unlink(os.path.join(seq, "observations.csv"))
    subprocess.run([sys.executable, os.path.join(os.path.dirname(__file__), "make_prior.py"), seq,
                    "--sigma-deg", "1", "--sigma-center", "0.1"], check=True, capture_output=True)
    walls = []
    for _ in range(3):
        t = time.perf_counter()
        out = subprocess.run([BIN, "run", seq, "--measure", "hybrid", "--variants", "tuk_wts",
                              "--results", os.path.join(tmp, "res")], check=True, capture_output=True, text=True).stdout
        walls.append(time.perf_counter() - t)
    row = next(l.split() for l in out.splitlines() if l.startswith("tuk_wts "))
    ok, rot_max = int(row[1].split("/")[0]), float(row[6])
    fps = 10 / min(walls)
    print(f"Model House frames alone, hybrid, end to end: {fps:.1f} frames/s ({1e3 * min(walls) / 10:.1f} ms a frame), "
          f"{ok}/10 ok, worst frame solved {rot_max:.3f} deg from the reference")
    claim(fps >= a.hybrid_fps, f"Model House hybrid {fps:.1f} frames/s (at least {a.hybrid_fps})")
    claim(ok >= 9 and rot_max < 0.75, f"Model House hybrid {ok}/10 ok, worst {rot_max:.3f} deg (9 ok within 0.75 needed)")

# the rendered frames of a synthetic scene (its own corner count: 400, the front end's default)
with tempfile.TemporaryDirectory() as tmp:
    seq = os.path.join(tmp, a.synthetic)
    subprocess.run([BIN, "synth", a.synthetic, "--out", seq], check=True, capture_output=True)
    os.unlink(os.path.join(seq, "observations.csv"))
    feat = os.path.join(tmp, "found.csv")
    runs = []
    for _ in range(3):
        out = subprocess.run([BIN, "features", seq, "--out", feat, "--corners", "400"],
                             check=True, capture_output=True, text=True).stdout
        rows = [l.split() for l in out.strip().splitlines()[1:]]
        runs.append(np.array([[float(r[8]), float(r[9]), float(r[10])] for r in rows]))
    synth_segments = [int(r[3]) for r in rows]
    frames = sorted(os.listdir(os.path.join(seq, "frames")))
    synth_imgs = [cv2.imread(os.path.join(seq, "frames", f), cv2.IMREAD_GRAYSCALE) for f in frames]
    report(f"synthetic {a.synthetic}", runs, synth_imgs, 400, synth_segments)

if a.check:
    for f in failures:
        print("CLAIM FAILED:", f)
    print(f"frontend_bench: {5 - len(failures)} passed, {len(failures)} failed")
    sys.exit(1 if failures else 0)
