#!/usr/bin/env python3
"""Frames FIRST..LAST of a sequence folder as a sequence folder of their own.

    python3 scripts/excerpt.py SEQ OUT FIRST LAST [--observations] [--priors]
                               [--model MODEL.json] [--blank 3,4]

The frames are renumbered from 0; cameras.csv, ground_truth.csv (and, when
asked, observations.csv and priors.csv) keep the rows of those frames;
sequence.toml is kept, its `model` line dropped and model.json written
(the sequence's own, a CAD model's import, or --model: a learned results
model.json, for instance). --blank makes those frames (new numbering) a
uniform grey (it needs OpenCV: the venv's python). Used to learn a model's
appearance on one frame and find the others from nothing (docs/methods.md,
Pose from nothing).
"""
import argparse
import csv
import os
import re
import shutil
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ap = argparse.ArgumentParser()
ap.add_argument("seq")
ap.add_argument("out")
ap.add_argument("first", type=int)
ap.add_argument("last", type=int)
ap.add_argument("--observations", action="store_true")
ap.add_argument("--priors", action="store_true")
ap.add_argument("--model")
ap.add_argument("--blank", default="")
a = ap.parse_args()

shutil.rmtree(a.out, ignore_errors=True)
os.makedirs(os.path.join(a.out, "frames"))
toml = open(os.path.join(a.seq, "sequence.toml")).read()
frames_dir = re.search(r'(?m)^frames\s*=\s*"([^"]+)"', toml)
frames_dir = frames_dir.group(1) if frames_dir else "frames"
frames = sorted(os.listdir(os.path.join(a.seq, frames_dir)))
blank = {int(x) for x in a.blank.split(",") if x}
for i, f in enumerate(frames[a.first:a.last + 1]):
    src = os.path.join(a.seq, frames_dir, f)
    dst = os.path.join(a.out, "frames", f"{i:04d}{os.path.splitext(f)[1]}")
    if i in blank:
        import cv2
        import numpy as np
        img = cv2.imread(src, cv2.IMREAD_UNCHANGED)
        cv2.imwrite(dst, np.full_like(img, 128))
    else:
        shutil.copy(src, dst)
names = ["cameras.csv", "ground_truth.csv"] + (["observations.csv"] if a.observations else []) \
    + (["priors.csv"] if a.priors else [])
for name in names:
    path = os.path.join(a.seq, name)
    if not os.path.exists(path):
        continue
    rows = list(csv.reader(open(path, newline="")))
    with open(os.path.join(a.out, name), "w", newline="") as out:
        w = csv.writer(out, lineterminator="\n")
        w.writerow(rows[0])
        for r in rows[1:]:
            if a.first <= int(r[0]) <= a.last:
                w.writerow([int(r[0]) - a.first] + r[1:])
for extra in ["ground_truth_points.csv", "ground_truth_lines.csv"]:
    if os.path.exists(os.path.join(a.seq, extra)):
        shutil.copy(os.path.join(a.seq, extra), a.out)
model = re.search(r'(?m)^model\s*=\s*"([^"]+)"', toml)
if a.model:
    shutil.copy(a.model, os.path.join(a.out, "model.json"))
elif model and not model.group(1).endswith(".json"):
    wm = os.environ.get("WAYMARK_BIN", os.path.join(ROOT, "target", "release", "waymark"))
    subprocess.run([wm, "import", "cad", os.path.join(a.seq, model.group(1)), "--out",
                    os.path.join(a.out, "model.json")], check=True, capture_output=True)
else:
    shutil.copy(os.path.join(a.seq, model.group(1) if model else "model.json"), os.path.join(a.out, "model.json"))
open(os.path.join(a.out, "sequence.toml"), "w").write(re.sub(r'(?m)^model\s*=.*\n', "", toml))
print(f"wrote {a.out}: frames {a.first}-{a.last} of {a.seq}")
