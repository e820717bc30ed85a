#!/usr/bin/env python3
"""waymark's ORB-like descriptors against OpenCV's ORB on the same keypoints.

    target/venv/bin/python scripts/orb_check.py [--data DIR] [--check]

waymark's BRIEF pairs are drawn from BRIEF's Gaussian, not OpenCV's learned
table, so the bits cannot agree; what must agree is how well the two match.
On the Oxford Model House (imported with `waymark import vgg`; without the
dataset this prints `skipped` and exits 0), waymark's keypoints of frame 0
and of frames 1-4 (`examples/orb_keypoints`) are described twice, by
waymark and by OpenCV's `ORB.compute` at the same position, level and angle.
Each set is matched frame 0 to frame k (nearest, mutual, ratio 0.8, at most
64 bits), and a match is right when it lies within 2 px of the epipolar
line of the reference cameras (both ways). OpenCV's own detector and
descriptor (`ORB_create`, same count) are shown as a third row.

--check: waymark's right matches summed over the pairs at least 0.8 of
OpenCV's on the same keypoints (the margin for the pattern's draw).
"""
import argparse
import csv
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

from common import quat_to_mat

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release")


def data_dir(arg):
    base = arg or os.environ.get("WAYMARK_DATA", os.path.join(ROOT, "..", "shared", "datasets"))
    return os.path.join(base, "vgg-model-house")


def cameras(seq):
    ks, poses = {}, {}
    for r in csv.DictReader(open(os.path.join(seq, "cameras.csv"))):
        f = int(r["frame"])
        ks[f] = np.array([[float(r["fx"]), float(r["skew"]), float(r["cx"])], [0, float(r["fy"]), float(r["cy"])], [0, 0, 1]])
    for r in csv.DictReader(open(os.path.join(seq, "ground_truth.csv"))):
        q = np.array([float(r[k]) for k in ("qw", "qx", "qy", "qz")])
        t = np.array([float(r[k]) for k in ("tx", "ty", "tz")])
        poses[int(r["frame"])] = (quat_to_mat(q), t)
    return ks, poses


def fundamental(ks, poses, a, b):
    (ra, ta), (rb, tb) = poses[a], poses[b]
    r = rb @ ra.T
    t = tb - r @ ta
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return np.linalg.inv(ks[b]).T @ tx @ r @ np.linalg.inv(ks[a])


def epipolar_px(f, pa, pb):
    """The larger of the two point-to-epipolar-line distances."""
    xa, xb = np.array([*pa, 1.0]), np.array([*pb, 1.0])
    la, lb = f @ xa, f.T @ xb
    return max(abs(xb @ la) / np.hypot(la[0], la[1]), abs(xa @ lb) / np.hypot(lb[0], lb[1]))


def waymark_keypoints(image, n):
    out = subprocess.run([os.path.join(BIN, "examples", "orb_keypoints"), image, str(n)],
                         check=True, capture_output=True, text=True).stdout
    rows = list(csv.DictReader(out.splitlines()))
    kps = [cv2.KeyPoint(float(r["x"]), float(r["y"]), 31 * 1.2 ** int(r["level"]), float(r["angle_deg"]) % 360,
                        float(r["response"]), int(r["level"])) for r in rows]
    descs = np.array([np.frombuffer(bytes.fromhex(r["descriptor"]), dtype=np.uint8) for r in rows])
    return kps, descs


def opencv_on(image, kps):
    """OpenCV's descriptors at the given keypoints; the keypoints it keeps
    (it drops those near the border) and their indices among `kps`."""
    orb = cv2.ORB_create(nfeatures=len(kps), scaleFactor=1.2, nlevels=8, edgeThreshold=19, patchSize=31)
    img = cv2.imread(image, cv2.IMREAD_GRAYSCALE)
    for i, k in enumerate(kps):
        k.class_id = i
    kept, d = orb.compute(img, list(kps))
    return [k.class_id for k in kept], d


def matches(da, db):
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    out = []
    for m in bf.knnMatch(db, da, k=2):
        if len(m) == 2 and m[0].distance <= 64 and m[0].distance < 0.8 * m[1].distance:
            out.append((m[0].trainIdx, m[0].queryIdx))
    # mutual: b's best in a has b as its best in b
    back = {m.queryIdx: m.trainIdx for m in bf.match(da, db)}
    return [(a, b) for a, b in out if back.get(a) == b]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data")
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--n", type=int, default=1500)
    args = ap.parse_args()
    src = data_dir(args.data)
    if not os.path.isdir(src):
        print(f"skipped: vgg-model-house not found at {src}")
        return 0
    tmp = tempfile.mkdtemp(prefix="orb_check")
    seq = os.path.join(tmp, "house")
    subprocess.run([os.path.join(BIN, "waymark"), "import", "vgg", src, "--out", seq], check=True, capture_output=True)
    frames = sorted(os.path.join(seq, "frames", f) for f in os.listdir(os.path.join(seq, "frames")))
    ks, poses = cameras(seq)
    ka, da = waymark_keypoints(frames[0], args.n)
    ia, oa = opencv_on(frames[0], ka)
    totals = {"waymark": 0, "opencv": 0, "opencv_own": 0}
    own = cv2.ORB_create(nfeatures=args.n)
    okp0, od0 = own.detectAndCompute(cv2.imread(frames[0], cv2.IMREAD_GRAYSCALE), None)
    print(f"{'pair':<6} {'keypoints':>9} {'waymark right/matches':>22} {'opencv same kps':>16} {'opencv own':>11}")
    for b in range(1, 5):
        f = fundamental(ks, poses, 0, b)
        kb, db = waymark_keypoints(frames[b], args.n)
        ib, ob = opencv_on(frames[b], kb)
        right = lambda ms, pa, pb: sum(epipolar_px(f, pa[i].pt, pb[j].pt) < 2.0 for i, j in ms)
        mw = matches(da, db)
        rw = right(mw, ka, kb)
        mo = matches(oa, ob)
        ro = right(mo, [ka[i] for i in ia], [kb[i] for i in ib])
        okb, odb = own.detectAndCompute(cv2.imread(frames[b], cv2.IMREAD_GRAYSCALE), None)
        mn = matches(od0, odb)
        rn = right(mn, okp0, okb)
        totals["waymark"] += rw
        totals["opencv"] += ro
        totals["opencv_own"] += rn
        print(f"0-{b:<4} {len(kb):>9} {rw:>12}/{len(mw):<9} {ro:>7}/{len(mo):<8} {rn:>5}/{len(mn):<5}")
    ratio = totals["waymark"] / max(totals["opencv"], 1)
    print(f"right matches: waymark {totals['waymark']}, OpenCV on the same keypoints {totals['opencv']} "
          f"({ratio:.2f}x), OpenCV's own ORB {totals['opencv_own']}")
    if args.check and ratio < 0.8:
        print("FAIL: waymark's descriptors match under 0.8x OpenCV's on the same keypoints")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
