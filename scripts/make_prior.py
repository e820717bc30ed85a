#!/usr/bin/env python3
"""Writes SEQ/priors.csv for frame 0 from SEQ/ground_truth.csv, with the
given orientation (degrees) and center (model units) sigmas: the prior a
user would give the front end from a rough survey of the first view.

    python3 scripts/make_prior.py SEQ [--sigma-deg 1.0] [--sigma-center 0.5]

Standard library only (no numpy): runs in any Python 3.
"""
import argparse
import csv
import os

ap = argparse.ArgumentParser()
ap.add_argument("seq")
ap.add_argument("--sigma-deg", type=float, default=1.0)
ap.add_argument("--sigma-center", type=float, default=0.5)
a = ap.parse_args()

row = next(csv.DictReader(open(os.path.join(a.seq, "ground_truth.csv"))))
w, x, y, z = (float(row[k]) for k in ("qw", "qx", "qy", "qz"))
if "cx" in row and row["cx"] not in (None, ""):
    c = [float(row[k]) for k in ("cx", "cy", "cz")]
else:
    t = [float(row[k]) for k in ("tx", "ty", "tz")]
    # R from the unit quaternion (world to camera); C = -R^T t
    r = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    c = [-sum(r[i][j] * t[i] for i in range(3)) for j in range(3)]
s, sc = a.sigma_deg, a.sigma_center
with open(os.path.join(a.seq, "priors.csv"), "w") as f:
    f.write("frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n")
    f.write(f"0,{w},{x},{y},{z},{c[0]},{c[1]},{c[2]},{s},{sc},{sc},{sc}\n")
print(f"wrote {os.path.join(a.seq, 'priors.csv')}")
