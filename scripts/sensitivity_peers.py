#!/usr/bin/env python3
"""Checks `waymark sensitivity` against OpenCV on the same correspondences.

    target/venv/bin/python scripts/sensitivity_peers.py SEQ [--offset 20,20] [--tolerance 0.1]

Runs `waymark sensitivity SEQ --features points --center-offsets DX,DY
--csv ...`, then solves every frame with OpenCV's solvePnP (EPnP, then
Levenberg-Marquardt) with the sequence's intrinsics and with the principal
point moved by the same offset, and compares per frame the change in camera
location (|dC|) and the rotation change (degrees). Skew is removed for
OpenCV as the dataset README advises (pixels mapped through K0 K^-1); the
offset's effect does not depend on it. Exits 1 when a frame's changes
differ by more than the tolerance (relative).
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

from common import BIN, angle_deg, sequence_cameras

ap = argparse.ArgumentParser()
ap.add_argument("seq")
ap.add_argument("--offset", default="20,20")
ap.add_argument("--tolerance", type=float, default=0.10)
a = ap.parse_args()
dx, dy = (float(v) for v in a.offset.split(","))

cam, K, K_default = sequence_cameras(a.seq)
model = json.load(open(os.path.join(a.seq, "model.json")))
mp = {p["id"]: np.array(p["xyz"], float) for p in model.get("points", [])}
obs = {}
for r in csv.DictReader(open(os.path.join(a.seq, "observations.csv"))):
    if r["kind"] == "point" and r["id"] in mp:
        obs.setdefault(int(r["frame"]), []).append((mp[r["id"]], float(r["u"]), float(r["v"])))

with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "sens.csv")
    subprocess.run([BIN, "sensitivity", a.seq, "--features", "points", "--center-offsets", a.offset, "--csv", out],
                   check=True, capture_output=True)
    ours = {int(r["frame"]): r for r in csv.DictReader(open(out))}


def solve(pts3, pts2, k):
    ok, rv, tv = cv2.solvePnP(pts3, pts2, k, None, flags=cv2.SOLVEPNP_EPNP)
    ok, rv, tv = cv2.solvePnP(pts3, pts2, k, None, rv, tv, True, cv2.SOLVEPNP_ITERATIVE)
    R = cv2.Rodrigues(rv)[0]
    return R, -R.T @ tv.ravel()


worst, rows = 0.0, []
for f in sorted(obs):
    k = K.get(f, K_default)
    k0 = k.copy()
    k0[0, 1] = 0.0
    to0 = k0 @ np.linalg.inv(k)
    p3 = np.array([o[0] for o in obs[f]])
    p2 = np.array([(to0 @ np.array([o[1], o[2], 1.0]))[:2] for o in obs[f]])
    ks = k0.copy()
    ks[0, 2] += dx
    ks[1, 2] += dy
    (r0, c0), (r1, c1) = solve(p3, p2, k0), solve(p3, p2, ks)
    cv_shift, cv_rot = np.linalg.norm(c1 - c0), angle_deg(r1, r0)
    w = ours.get(f)
    if w is None:
        print(f"frame {f}: waymark has no row", file=sys.stderr)
        worst = float("inf")
        continue
    ws, wr = float(w["center_shift"]), float(w["rot_change_deg"])
    d = max(abs(ws - cv_shift) / cv_shift, abs(wr - cv_rot) / cv_rot)
    worst = max(worst, d)
    rows.append((f, ws, cv_shift, wr, cv_rot, d))

print(f"{a.seq}: principal point moved by {dx:g},{dy:g} px, points only")
print(f"{'frame':>5} {'|dC| waymark':>13} {'|dC| OpenCV':>12} {'rot waymark':>12} {'rot OpenCV':>11} {'rel diff':>9}")
for f, ws, cs, wr, cr, d in rows:
    print(f"{f:>5} {ws:>13.5f} {cs:>12.5f} {wr:>12.4f} {cr:>11.4f} {d:>9.4f}")
print(f"sensitivity_peers: largest relative difference {worst:.4f} (tolerance {a.tolerance})")
sys.exit(0 if worst <= a.tolerance else 1)
