#!/usr/bin/env python3
"""Compares `waymark run` with OpenCV and PoseLib on the same
correspondences of a sequence folder that has ground truth.

    target/venv/bin/python scripts/peers.py SEQ [--variant r_and_t_mod] [--features both]

For every frame: waymark's pose (from its results folder), OpenCV's
solvePnP (EPnP then Levenberg-Marquardt; points only, at least 4) and
PoseLib's estimate_absolute_pose / estimate_absolute_pose_pnpl (points,
lines or both; plain least squares in its refinement). Skew is removed as
the dataset README advises (pixels mapped through K0 K^-1, K0 = K without
skew) for the peers, which ignore it. Prints per method the median and
largest center error and frame-to-frame rotation error against
ground_truth.csv, and waymark's center error over the best peer's.

With --check, exits 1 when the README's claim on the sequence no longer
holds: waymark solves (`ok`) every frame a peer solves, and its center
error is at most the best peer's at the median over frames and within
--worst (default 1.1) times it on every frame (measured on the Model
House: medians 0.85-0.89, largest 0.99-1.02).
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np
import poselib

from common import BIN, angle_deg, quat_to_mat, sequence_cameras

ap = argparse.ArgumentParser()
ap.add_argument("seq")
ap.add_argument("--variant", default="r_and_t_mod")
ap.add_argument("--features", default="both", choices=["points", "lines", "both"])
ap.add_argument("--threshold-px", type=float, default=4.0, help="the peers' RANSAC inlier threshold, pixels")
ap.add_argument("--robust", action="store_true",
                help="the sequence has mismatches: OpenCV's solvePnPRansac and PoseLib's RANSAC with its robust loss")
ap.add_argument("--check", action="store_true", help="exit 1 when a claim no longer holds")
ap.add_argument("--worst", type=float, default=1.1, help="with --check: the largest per-frame ratio allowed")
a = ap.parse_args()

cam, K, K_default = sequence_cameras(a.seq)
model = json.load(open(os.path.join(a.seq, "model.json")))
mp = {p["id"]: np.array(p["xyz"], float) for p in model.get("points", [])}
ml = {l["id"]: (np.array(l["a"], float), np.array(l["b"], float)) for l in model.get("lines", [])}
gt = {}
for r in csv.DictReader(open(os.path.join(a.seq, "ground_truth.csv"))):
    R = quat_to_mat(np.array([float(r[k]) for k in ["qw", "qx", "qy", "qz"]]))
    if "tx" in r:
        t = np.array([float(r[k]) for k in ["tx", "ty", "tz"]])
        C = -R.T @ t
    else:
        C = np.array([float(r[k]) for k in ["cx", "cy", "cz"]])
    gt[int(r["frame"])] = (R, C)
obs = {}
for r in csv.DictReader(open(os.path.join(a.seq, "observations.csv"))):
    obs.setdefault(int(r["frame"]), []).append(r)

with tempfile.TemporaryDirectory() as tmp:
    subprocess.run([BIN, "run", a.seq, "--variants", a.variant, "--features", a.features, "--results", tmp],
                   check=True, capture_output=True)
    ours = {p["frame"]: p for p in json.load(open(os.path.join(tmp, "poses.json")))}

OCV = "OpenCV solvePnPRansac" if a.robust else "OpenCV solvePnP"
res = {"waymark " + a.variant: {}, OCV: {}, "PoseLib": {}}
times = {k: [] for k in res}
for f in sorted(gt):
    k = K.get(f, K_default)
    k0 = k.copy()
    k0[0, 1] = 0.0
    to0 = k0 @ np.linalg.inv(k)

    def px(u, v):
        x = to0 @ np.array([u, v, 1.0])
        return x[:2] / x[2]

    p2, p3, l2a, l2b, l3a, l3b = [], [], [], [], [], []
    for r in obs.get(f, []):
        if r["kind"] == "point" and r["id"] in mp and a.features != "lines":
            p2.append(px(float(r["u"]), float(r["v"])))
            p3.append(mp[r["id"]])
        elif r["kind"] == "line" and r["id"] in ml and a.features != "points":
            l2a.append(px(float(r["u"]), float(r["v"])))
            l2b.append(px(float(r["u2"]), float(r["v2"])))
            l3a.append(ml[r["id"]][0])
            l3b.append(ml[r["id"]][1])
    o = ours.get(f)
    if o and o["status"] == "ok":
        res["waymark " + a.variant][f] = (quat_to_mat(np.array(o["q"])), np.array(o["center"]))
        times["waymark " + a.variant].append(o["time_ms"])
    if len(p2) >= 4 and not l2a:
        t0 = time.perf_counter()
        if a.robust:
            ok, rv, tv, _ = cv2.solvePnPRansac(np.array(p3), np.array(p2), k0, None, reprojectionError=a.threshold_px,
                                               iterationsCount=500, confidence=0.99)
        else:
            ok, rv, tv = cv2.solvePnP(np.array(p3), np.array(p2), k0, None, flags=cv2.SOLVEPNP_EPNP)
            if ok:
                ok, rv, tv = cv2.solvePnP(np.array(p3), np.array(p2), k0, None, rv, tv, True, cv2.SOLVEPNP_ITERATIVE)
        times[OCV].append((time.perf_counter() - t0) * 1e3)
        if ok:
            R = cv2.Rodrigues(rv)[0]
            res[OCV][f] = (R, -R.T @ tv.ravel())
    camd = {"model": "PINHOLE", "width": int(cam["width"]), "height": int(cam["height"]),
            "params": [k0[0, 0], k0[1, 1], k0[0, 2], k0[1, 2]]}
    ransac = {"max_reproj_error": a.threshold_px, "max_epipolar_error": a.threshold_px}
    bundle = {} if a.robust else {"loss_type": "TRIVIAL"}
    t0 = time.perf_counter()
    try:
        if l2a:
            z2, z3 = np.zeros((0, 2)), np.zeros((0, 3))
            pose, info = poselib.estimate_absolute_pose_pnpl(
                np.array(p2) if p2 else z2, np.array(p3) if p3 else z3, np.array(l2a), np.array(l2b),
                np.array(l3a), np.array(l3b), camd, ransac, bundle)
        else:
            pose, info = poselib.estimate_absolute_pose(np.array(p2), np.array(p3), camd, ransac, bundle)
        res["PoseLib"][f] = (pose.R, pose.center())
        times["PoseLib"].append((time.perf_counter() - t0) * 1e3)
    except Exception as e:  # a frame a peer cannot do is left out for that peer
        print(f"frame {f}: PoseLib: {e}", file=sys.stderr)

frames = sorted(gt)
print(f"{a.seq}: {len(frames)} frames, waymark {a.variant} with {a.features}")
print(f"{'method':<22} {'solved':>7} {'ctr_med':>10} {'ctr_max':>10} {'f2f_rot_med':>12} {'f2f_rot_max':>12} {'ms/frame':>9}")
summary = {}
for name, poses in res.items():
    if not poses:
        continue
    ce = [np.linalg.norm(poses[f][1] - gt[f][1]) for f in poses]
    f2f = []
    for f0, f1 in zip(frames, frames[1:]):
        if f0 in poses and f1 in poses:
            ours_rel = poses[f1][0] @ poses[f0][0].T
            ref_rel = gt[f1][0] @ gt[f0][0].T
            f2f.append(angle_deg(ours_rel, ref_rel))
    summary[name] = poses
    print(f"{name:<22} {len(poses):>3}/{len(frames):<3} {np.median(ce):>10.5f} {np.max(ce):>10.5f} "
          f"{(np.median(f2f) if f2f else float('nan')):>12.5f} {(np.max(f2f) if f2f else float('nan')):>12.5f} "
          f"{(np.median(times[name]) if times[name] else float('nan')):>9.3f}")
mine = res["waymark " + a.variant]
ratios = []
for f in mine:
    peers = [np.linalg.norm(res[p][f][1] - gt[f][1]) for p in [OCV, "PoseLib"] if f in res[p]]
    if peers:
        ratios.append(np.linalg.norm(mine[f][1] - gt[f][1]) / max(min(peers), 1e-12))
if ratios:
    print(f"waymark center error / best peer's, per frame: median {np.median(ratios):.3f}, largest {np.max(ratios):.3f}")

if a.check:
    failures = []
    solved_by_peers = set(res[OCV]) | set(res["PoseLib"])
    missing = sorted(solved_by_peers - set(mine))
    if missing:
        failures.append(f"frames {missing} solved by a peer are not ok for waymark")
    if not ratios:
        failures.append("no frame to compare")
    elif np.median(ratios) > 1.0 or np.max(ratios) > a.worst:
        failures.append(f"center error over the best peer's: median {np.median(ratios):.3f} (at most 1), "
                        f"largest {np.max(ratios):.3f} (at most {a.worst})")
    for f in failures:
        print("CLAIM FAILED:", f)
    print(f"peers: {2 - min(len(failures), 2)} passed, {min(len(failures), 2)} failed")
    sys.exit(1 if failures else 0)
