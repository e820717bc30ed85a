#!/usr/bin/env python3
"""ViSP's vpMbGenericTracker against waymark on the teabox video, on this machine.

    target/venv/bin/python scripts/visp_peer.py [--data DIR] [--out DIR]

Builds scripts/visp/track.cpp against ViSP (`apt-get install libvisp-dev`;
without it, or without the dataset, prints `skipped` and exits 0), runs it
from initial_pose.txt in each of its three modes (edges, klt, hybrid), and
runs waymark on the same frames from the same pose: `waymark run` with
moving edges (`--measure edges`, tuk_wts), with moving edges and KLT points
on faces (`--measure hybrid`) and with the features front end
(med_r_and_t_mod), detecting every frame and in its tracking mode
(`--detect when-short`). For each it reports:

- edges within 1.5 px: every model edge on a face turned toward the camera
  (the teabox is convex: nothing else hides an edge), sampled at 1 px along
  its projection inside the image, and the share of samples within 1.5 px
  of an edge of `cv2.Canny(frame, 40, 120)` (a distance transform), over
  all frames: how well each pose lays the model on the image's edges. There
  is no ground truth for this video.
- the whole run's time (frames read to poses written), in ms a frame, and
  for ViSP also its track() alone.

The issue's goal (28): waymark's edges at least the best ViSP mode's share,
and no slower than ViSP's edge mode.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import cv2
import numpy as np

from common import quat_to_mat

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ap = argparse.ArgumentParser()
ap.add_argument("--data", default=os.path.join(os.environ.get("WAYMARK_DATA", os.path.join(ROOT, "..", "shared", "datasets")), "visp-teabox"))
ap.add_argument("--out", default=os.path.join(ROOT, "target", "visp"))
ap.add_argument("--check", action="store_true",
                help="exit 1 unless waymark's edges keep every frame ok with a share at least ViSP's best mode's")
a = ap.parse_args()

if not os.path.isdir(a.data):
    print(f"visp_peer: {a.data} not found: skipped")
    sys.exit(0)
flags = subprocess.run(["pkg-config", "--cflags", "--libs", "visp"], capture_output=True, text=True)
if flags.returncode != 0:
    print("visp_peer: ViSP is not installed (apt-get install libvisp-dev): skipped")
    sys.exit(0)
os.makedirs(a.out, exist_ok=True)
exe = os.path.join(a.out, "track")
src = os.path.join(ROOT, "scripts", "visp", "track.cpp")
if not os.path.exists(exe) or os.path.getmtime(exe) < os.path.getmtime(src):
    subprocess.run(["g++", "-O2", "-std=c++17", src, "-o", exe] + flags.stdout.split(), check=True)

frames = sorted(f for f in os.listdir(os.path.join(a.data, "frames")) if f.endswith(".png"))
n = len(frames)
text = open(os.path.join(a.data, "initial_pose.txt")).read()
val = lambda key: [float(x) for x in next(l for l in text.splitlines() if l.startswith(key)).split("=")[1].split()]
q0, t0, tu0 = val("qw qx qy qz"), val("tx ty tz"), val("theta_u")

# the camera and the faces, from teabox.xml and teabox.cao (through waymark's reader)
xml = open(os.path.join(a.data, "teabox.xml")).read()
tag = lambda t: float(xml.split(f"<{t}>")[1].split("</")[0])
K = np.array([[tag("px"), 0, tag("u0")], [0, tag("py"), tag("v0")], [0, 0, 1.0]])
wm = os.path.join(ROOT, "target", "release", "waymark")
model_json = os.path.join(a.out, "teabox.json")
subprocess.run([wm, "import", "cad", os.path.join(a.data, "teabox.cao"), "--out", model_json], check=True, capture_output=True)
faces = [np.array(f["vertices"]) for f in json.load(open(model_json))["faces"]]


def edge_share(poses):
    """The share of visible-edge samples within 1.5 px of a Canny edge, over the frames."""
    near = total = 0
    for f, (R, t) in poses.items():
        img = cv2.imread(os.path.join(a.data, "frames", frames[f]), cv2.IMREAD_GRAYSCALE)
        dist = cv2.distanceTransform((cv2.Canny(img, 40, 120) == 0).astype(np.uint8), cv2.DIST_L2, 5)
        c = -R.T @ t
        for v in faces:
            nrm = np.cross(v[1] - v[0], v[2] - v[0])
            if nrm @ (c - v.mean(axis=0)) <= 0:
                continue
            for i in range(len(v)):
                pa, pb = (K @ (R @ p + t) for p in (v[i], v[(i + 1) % len(v)]))
                if pa[2] <= 0 or pb[2] <= 0:
                    continue
                ua, ub = pa[:2] / pa[2], pb[:2] / pb[2]
                m = max(int(np.linalg.norm(ub - ua)), 1)
                for s in np.linspace(0, 1, m + 1):
                    u = ua + s * (ub - ua)
                    x, y = int(round(u[0])), int(round(u[1]))
                    if 0 <= x < img.shape[1] and 0 <= y < img.shape[0]:
                        total += 1
                        near += dist[y, x] <= 1.5
    return near / max(total, 1)


rows = []
for mode in ["edges", "klt", "hybrid"]:
    out = os.path.join(a.out, f"visp_{mode}.txt")
    t = time.perf_counter()
    r = subprocess.run([exe, mode, os.path.join(a.data, "teabox.xml"), os.path.join(a.data, "teabox.cao"),
                        os.path.join(a.data, "frames"), str(n), " ".join(map(str, t0 + tu0)), out],
                       capture_output=True, text=True)
    wall = (time.perf_counter() - t) * 1e3
    if r.returncode != 0:
        rows.append((f"ViSP {mode}", 0, float("nan"), wall / n, float("nan"), r.stderr.strip()[:60]))
        continue
    poses, track_ms = {}, []
    for line in open(out):
        f, tx, ty, tz, ux, uy, uz, ms = map(float, line.split())
        th = np.linalg.norm([ux, uy, uz])
        R = cv2.Rodrigues(np.array([ux, uy, uz]))[0] if th > 0 else np.eye(3)
        poses[int(f)] = (R, np.array([tx, ty, tz]))
        track_ms.append(ms)
    rows.append((f"ViSP {mode}", len(poses), edge_share(poses), wall / n, float(np.mean(track_ms)), ""))

# waymark: a sequence folder of the frames, teabox.cao and the first pose as a prior
seq = os.path.join(a.out, "teabox_seq")
shutil.rmtree(seq, ignore_errors=True)
shutil.copytree(os.path.join(a.data, "frames"), os.path.join(seq, "frames"))
shutil.copy(os.path.join(a.data, "teabox.cao"), seq)
open(os.path.join(seq, "sequence.toml"), "w").write(
    'format = "waymark-sequence/1"\nname = "teabox"\nunits = "m"\nmodel = "teabox.cao"\nframes = "frames"\n\n'
    f"[camera]\nwidth = 640\nheight = 480\nfx = {K[0, 0]}\nfy = {K[1, 1]}\ncx = {K[0, 2]}\ncy = {K[1, 2]}\n\n[noise]\npixel_sigma = 1.5\n")
R0 = quat_to_mat(np.array(q0))
c0 = -R0.T @ np.array(t0)
open(os.path.join(seq, "priors.csv"), "w").write(
    "frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n"
    f"0,{q0[0]},{q0[1]},{q0[2]},{q0[3]},{c0[0]},{c0[1]},{c0[2]},2,0.01,0.01,0.01\n")



def waymark_run(name, *flags):
    """`waymark run` on the teabox sequence: its poses, share, time a frame, ok count."""
    res = os.path.join(a.out, name)
    t = time.perf_counter()
    r = subprocess.run([wm, "run", seq, "--results", res, *flags], capture_output=True, text=True)
    wall = (time.perf_counter() - t) * 1e3
    poses, oks = {}, 0
    if r.returncode == 0:
        for p in json.load(open(os.path.join(res, "poses.json"))):
            if p.get("q"):
                poses[p["frame"]] = (quat_to_mat(np.array(p["q"])), np.array(p["t"]))
            oks += p["status"] == "ok"
    note = f"{oks}/{n} ok" if r.returncode == 0 else r.stderr.strip()[:60]
    return (f"waymark {name}", len(poses), edge_share(poses), wall / n, float("nan"), note)


rows.append(waymark_run("edges", "--measure", "edges"))
rows.append(waymark_run("hybrid", "--measure", "hybrid"))
rows.append(waymark_run("features", "--variants", "med_r_and_t_mod"))
rows.append(waymark_run("features-tracking", "--variants", "med_r_and_t_mod", "--detect", "when-short"))

print(f"teabox, {n} frames, from initial_pose.txt")
print(f"{'tracker':26} {'frames':>6} {'edges<=1.5px':>12} {'ms/frame':>9} {'track ms':>9}  note")
for name, k, share, ms, tms, note in rows:
    print(f"{name:26} {k:6d} {100 * share:11.1f}% {ms:9.2f} {tms:9.2f}  {note}")


# pose from nothing (issue 29): the appearance learned on frame 0 at the
# edges' solve from initial_pose.txt (`waymark run --learn` on a sequence
# of that frame alone), then every other frame alone, with no prior
# (`--tracking off`): each frame's keypoints matched to the learned ones,
# and the moving edges from the pose they give. Compared at the box's 8
# corners with the tracked edges run above (and with ViSP's edges).
def frames_seq(name, idx, model, prior):
    d = os.path.join(a.out, name)
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(os.path.join(d, "frames"))
    for i, f in enumerate(idx):
        shutil.copy(os.path.join(a.data, "frames", frames[f]), os.path.join(d, "frames", f"{i:04d}.png"))
    toml = open(os.path.join(seq, "sequence.toml")).read().replace('model = "teabox.cao"\n', "")
    open(os.path.join(d, "sequence.toml"), "w").write(toml)
    shutil.copy(model, os.path.join(d, "model.json"))
    if prior:
        shutil.copy(os.path.join(seq, "priors.csv"), d)
    return d


first = frames_seq("learn_seq", [0], model_json, True)
subprocess.run([wm, "run", first, "--measure", "edges", "--learn", "--results", os.path.join(a.out, "learned")],
               check=True, capture_output=True)
rest = frames_seq("alone_seq", list(range(1, n)), os.path.join(a.out, "learned", "model.json"), False)
t = time.perf_counter()
r = subprocess.run([wm, "run", rest, "--measure", "edges", "--tracking", "off", "--results", os.path.join(a.out, "alone")],
                   capture_output=True, text=True, check=True)
wall = (time.perf_counter() - t) * 1e3 / (n - 1)
alone = {p["frame"] + 1: (quat_to_mat(np.array(p["q"])), np.array(p["t"]), p["status"])
         for p in json.load(open(os.path.join(a.out, "alone", "poses.json"))) if p.get("q")}
corners = np.array([p["xyz"] for p in json.load(open(model_json))["points"]])


def corner_px(ra, ta, rb, tb):
    pa, pb = (corners @ ra.T + ta) @ K.T, (corners @ rb.T + tb) @ K.T
    return np.linalg.norm(pa[:, :2] / pa[:, 2:] - pb[:, :2] / pb[:, 2:], axis=1).max()


tracked = {p["frame"]: (quat_to_mat(np.array(p["q"])), np.array(p["t"]))
           for p in json.load(open(os.path.join(a.out, "edges", "poses.json"))) if p.get("q")}
visp = {}
for line in open(os.path.join(a.out, "visp_edges.txt")):
    f, tx, ty, tz, ux, uy, uz, _ = map(float, line.split())
    visp[int(f)] = (cv2.Rodrigues(np.array([ux, uy, uz]))[0], np.array([tx, ty, tz]))
oks = sum(s == "ok" for _, _, s in alone.values())
share = edge_share({f: (R, t) for f, (R, t, _) in alone.items()})
print(f"pose from nothing: edges within 1.5 px {100 * share:.1f}% (the tracked runs' above)")
for name, ref in [("waymark's tracked edges", tracked), ("ViSP's tracked edges", visp)]:
    d = [corner_px(R, t, *ref[f]) for f, (R, t, s) in alone.items() if s == "ok" and f in ref]
    within = sum(x <= 2.0 for x in d)
    print(f"pose from nothing, frames 1-{n - 1} alone: {oks}/{n - 1} ok, {wall:.1f} ms a frame; against {name} "
          f"at the box corners: median {np.median(d):.2f} px, worst {max(d):.2f} px, {within} within 2 px")

if a.check:
    visp_best = max(r[2] for r in rows if r[0].startswith("ViSP") and r[2] == r[2])
    edges = next(r for r in rows if r[0] == "waymark edges")
    if edges[5] != f"{n}/{n} ok" or edges[2] < visp_best:
        print(f"FAIL: waymark edges {100 * edges[2]:.1f}% ({edges[5]}) against ViSP's best {100 * visp_best:.1f}%")
        sys.exit(1)
    print(f"check: waymark edges {100 * edges[2]:.1f}%, every frame ok, ViSP's best {100 * visp_best:.1f}%")
