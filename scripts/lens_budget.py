#!/usr/bin/env python3
"""How large an uncalibrated k1 may be before it matters (issue 14).

    target/venv/bin/python scripts/lens_budget.py [--scenes hallway,outdoor,box] [--seeds 1,2,3]

For each scene and k1, renders the scene through a simple_radial lens
(`waymark synth --camera-model simple_radial --distortion k1=...`), solves
it with the lens known (r_and_t_mod), and asks `waymark sensitivity
--distortion-scales 0` what ignoring the lens does. Prints, per k1, the
largest displacement the lens makes in the image (pixels, and in pixel
sigmas), and the median over frames of the center change and of the
rotation change against the pose's own standard deviations (from the
covariance in poses.json): the lens matters where these pass 1.
Only waymark and numpy are needed.
"""
import argparse
import csv
import json
import os
import re
import subprocess
import sys
import tempfile

import numpy as np

from common import BIN

ap = argparse.ArgumentParser()
ap.add_argument("--scenes", default="hallway,outdoor,box")
ap.add_argument("--seeds", default="1,2,3")
ap.add_argument("--k1", default="0.002,0.005,0.01,0.02,0.05,0.1,0.25")
a = ap.parse_args()


def wm(*args):
    r = subprocess.run([BIN, *args], capture_output=True, text=True)
    if r.returncode not in (0, 2):
        sys.exit(f"waymark {' '.join(args)}: {r.stderr}")
    return r.stdout


print(f"{'scene':>8} {'k1':>7} {'max_px':>8} {'sigmas':>7} {'dC/sd':>7} {'dR/sd':>7}")
with tempfile.TemporaryDirectory() as tmp:
    for scene in a.scenes.split(","):
        for k1 in a.k1.split(","):
            shifts, turns, pxs = [], [], []
            for seed in a.seeds.split(","):
                seq, res, out = (os.path.join(tmp, f"{scene}-{k1}-{seed}-{x}") for x in ("seq", "res", "sens.csv"))
                wm("synth", scene, "--out", seq, "--seed", seed, "--camera-model", "simple_radial", "--distortion", f"k1=-{k1}")
                wm("run", seq, "--variants", "r_and_t_mod", "--results", res)
                text = wm("sensitivity", seq, "--distortion-scales", "0", "--csv", out)
                m = re.search(r"up to ([0-9.]+) px from the true one \(([0-9.]+) pixel sigmas\)", text)
                pxs.append((float(m.group(1)), float(m.group(2))))
                cov = {p["frame"]: np.array(p["cov"]).reshape(6, 6) for p in json.load(open(os.path.join(res, "poses.json")))
                       if p["status"] == "ok"}
                for r in csv.DictReader(open(out)):
                    c = cov.get(int(r["frame"]))
                    if c is None:
                        continue
                    shifts.append(float(r["center_shift"]) / np.sqrt(np.trace(c[3:, 3:])))
                    turns.append(np.radians(float(r["rot_change_deg"])) / np.sqrt(np.trace(c[:3, :3])))
            px = np.median([p[0] for p in pxs])
            sig = np.median([p[1] for p in pxs])
            print(f"{scene:>8} {k1:>7} {px:>8.2f} {sig:>7.1f} {np.median(shifts):>7.2f} {np.median(turns):>7.2f}")
