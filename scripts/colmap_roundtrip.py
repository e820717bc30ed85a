#!/usr/bin/env python3
"""COLMAP interop, checked with pycolmap (not a dependency of waymark).

    target/venv/bin/python scripts/colmap_roundtrip.py [--data ../shared/datasets/vgg-model-house]

1. The Model House (imported with `waymark import vgg`, skew removed as
   its README advises, since COLMAP's cameras have none) is written as a
   COLMAP text model by this script, read by pycolmap and written again by
   pycolmap as text and as binary.
2. `waymark import colmap` reads both; the two sequences must be the same.
3. `waymark run` (r_and_t, points) on it, then `waymark export colmap`;
   pycolmap reads the export: every image's pose must equal poses.json to
   1e-9, every point must be there, and every image's RMS reprojection
   error computed by pycolmap must equal waymark's rms_px to 1e-6 px.
4. A hallway through each lens model, exported: pycolmap reads the camera
   model and coefficients as written, and projects through them as waymark
   does (to 1e-6 px); a binary rewrite imports back to the same lens.
Exits 1 when a check fails.
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import pycolmap

from common import BIN

ap = argparse.ArgumentParser()
ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "datasets", "vgg-model-house"))
a = ap.parse_args()
failures, checks = [], 0


def check(ok, what):
    global checks
    checks += 1
    if not ok:
        failures.append(what)


def wm(*args):
    r = subprocess.run([BIN, *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"waymark {' '.join(args)}: {r.stderr}")
    return r


def read_csv(path):
    return list(csv.DictReader(open(path)))


with tempfile.TemporaryDirectory() as tmp:
    house = os.path.join(tmp, "house")
    wm("import", "vgg", a.data, "--out", house)
    cams = {int(r["frame"]): r for r in read_csv(os.path.join(house, "cameras.csv"))}
    gt = {int(r["frame"]): r for r in read_csv(os.path.join(house, "ground_truth.csv"))}
    model = json.load(open(os.path.join(house, "model.json")))
    xyz = {p["id"]: p["xyz"] for p in model["points"]}
    # 1. the COLMAP text model (pixel centers at 0.5 in COLMAP), skew removed
    src = os.path.join(tmp, "written")
    os.makedirs(src)
    pid = {k: i + 1 for i, k in enumerate(sorted(xyz, key=lambda s: int(s[1:])))}
    tracks = {k: [] for k in pid}
    with open(os.path.join(src, "cameras.txt"), "w") as f:
        for fr, c in sorted(cams.items()):
            f.write(f"{fr + 1} PINHOLE 768 576 {c['fx']} {c['fy']} {float(c['cx']) + 0.5} {float(c['cy']) + 0.5}\n")
    with open(os.path.join(src, "images.txt"), "w") as f:
        obs = read_csv(os.path.join(house, "observations.csv"))
        for fr in sorted(cams):
            c = cams[fr]
            K = np.array([[float(c["fx"]), float(c["skew"]), float(c["cx"])], [0, float(c["fy"]), float(c["cy"])], [0, 0, 1]])
            K0 = K.copy()
            K0[0, 1] = 0
            M = K0 @ np.linalg.inv(K)
            g = gt[fr]
            f.write(f"{fr + 1} {g['qw']} {g['qx']} {g['qy']} {g['qz']} {g['tx']} {g['ty']} {g['tz']} {fr + 1} house.{fr:03}.pgm\n")
            pts = []
            for r in (r for r in obs if int(r["frame"]) == fr and r["kind"] == "point" and r["id"] in pid):
                x = M @ np.array([float(r["u"]), float(r["v"]), 1.0])
                tracks[r["id"]].append((fr + 1, len(pts)))
                pts.append(f"{x[0] / x[2] + 0.5} {x[1] / x[2] + 0.5} {pid[r['id']]}")
            f.write(" ".join(pts) + "\n")
    with open(os.path.join(src, "points3D.txt"), "w") as f:
        for k, i in pid.items():
            if tracks[k]:
                t = " ".join(f"{im} {ix}" for im, ix in tracks[k])
                f.write(f"{i} {xyz[k][0]} {xyz[k][1]} {xyz[k][2]} 128 128 128 0.5 {t}\n")
    rec = pycolmap.Reconstruction(src)
    text, binary = os.path.join(tmp, "pycolmap-text"), os.path.join(tmp, "pycolmap-bin")
    os.makedirs(text)
    os.makedirs(binary)
    rec.write_text(text)
    rec.write_binary(binary)
    # 2. both forms import to the same sequence
    seq_t, seq_b = os.path.join(tmp, "seq-text"), os.path.join(tmp, "seq-bin")
    wm("import", "colmap", text, "--out", seq_t)
    wm("import", "colmap", binary, "--out", seq_b)
    for name in ["model.json", "observations.csv", "cameras.csv", "ground_truth.csv"]:
        same = open(os.path.join(seq_t, name)).read() == open(os.path.join(seq_b, name)).read()
        check(same, f"{name} differs between the text and the binary import")
    # 2b. a track that holds one image twice, as COLMAP allows: a second
    # keypoint 8 px from a point's first in the first image, added to its
    # track, read by pycolmap and written as text and binary; waymark keeps
    # the nearer observation (the original) and says it dropped one
    dup_t, dup_b = os.path.join(tmp, "dup-text"), os.path.join(tmp, "dup-bin")
    os.makedirs(dup_t)
    os.makedirs(dup_b)
    for name in ["cameras.txt", "images.txt", "points3D.txt"]:
        open(os.path.join(dup_t, name), "w").write(open(os.path.join(text, name)).read())
    lines = open(os.path.join(dup_t, "images.txt")).read().split("\n")
    at = next(k for k, l in enumerate(lines) if l and not l.startswith("#"))
    image_id, kps = lines[at].split()[0], lines[at + 1].split()
    j = next(k for k in range(0, len(kps), 3) if kps[k + 2] != "-1")
    lines[at + 1] += f" {float(kps[j]) + 8.0} {kps[j + 1]} {kps[j + 2]}"
    open(os.path.join(dup_t, "images.txt"), "w").write("\n".join(lines))
    pts = open(os.path.join(dup_t, "points3D.txt")).read().split("\n")
    pts = [l + f" {image_id} {len(kps) // 3}" if l.split(" ")[0] == kps[j + 2] else l for l in pts]
    open(os.path.join(dup_t, "points3D.txt"), "w").write("\n".join(pts))
    dup = pycolmap.Reconstruction(dup_t)
    dup.write_text(dup_t)
    dup.write_binary(dup_b)
    for d in (dup_t, dup_b):
        out = os.path.join(tmp, os.path.basename(d) + "-seq")
        said = wm("import", "colmap", d, "--out", out).stderr
        check("1 observations dropped" in said, f"{d}: the dropped observation is not reported: {said}")
        same = open(os.path.join(out, "observations.csv")).read() == open(os.path.join(seq_t, "observations.csv")).read()
        check(same, f"{d}: the observations differ from the model's without the repeated image")
    # 3. run, export, read back
    res, exp = os.path.join(tmp, "res"), os.path.join(tmp, "export")
    wm("run", seq_t, "--variants", "r_and_t", "--features", "points", "--results", res)
    wm("export", "colmap", seq_t, res, "--variant", "r_and_t", "--out", exp)
    back = pycolmap.Reconstruction(exp)
    poses = [p for p in json.load(open(os.path.join(res, "poses.json"))) if p["status"] == "ok"]
    check(back.num_images() == len(poses) == 10, f"{back.num_images()} images read back, {len(poses)} ok frames")
    check(back.num_points3D() == len(rec.points3D), f"{back.num_points3D()} points read back, {len(rec.points3D)} written")
    worst_pose, worst_rms, worst_ref = 0.0, 0.0, 0.0
    images = sorted(back.images.values(), key=lambda im: im.image_id)
    for p, im in zip(poses, images):
        cfw = im.cam_from_world()
        q = cfw.rotation.quat  # x, y, z, w
        mine = np.array(p["q"])
        theirs = np.array([q[3], q[0], q[1], q[2]])
        d = min(np.abs(mine - theirs).max(), np.abs(mine + theirs).max())
        worst_pose = max(worst_pose, d, np.abs(np.array(p["t"]) - cfw.translation).max())
        cam = back.cameras[im.camera_id]
        errs = []
        for p2 in im.points2D:
            if p2.has_point3D():
                uv = cam.img_from_cam(cfw * back.points3D[p2.point3D_id].xyz)
                errs.append(np.linalg.norm(uv - p2.xy))
        rms = float(np.sqrt(np.mean(np.square(errs))))
        worst_rms = max(worst_rms, abs(rms - p["rms_px"]))
        # and against COLMAP's poses imported as ground truth
        g = rec.images[im.image_id].cam_from_world()
        worst_ref = max(worst_ref, np.abs(g.translation - cfw.translation).max())
    check(worst_pose < 1e-9, f"exported poses differ from poses.json by {worst_pose:.2e}")
    check(worst_rms < 1e-6, f"pycolmap's reprojection RMS differs from rms_px by {worst_rms:.2e} px")
    print(f"colmap: text and binary imports agree; {back.num_images()} images and {back.num_points3D()} points read back; "
          f"poses to {worst_pose:.1e}, reprojection RMS to {worst_rms:.1e} px, translations {worst_ref:.1e} from COLMAP's")

# 4. lenses: a hallway rendered through each lens model, solved, exported;
# pycolmap reads the camera back as written and its own projection through
# that camera (COLMAP's distortion code) reproduces waymark's reprojection
# errors (the points' ERROR column, computed through waymark's lens) to
# 1e-6 px; pycolmap's binary rewrite imports back to the same lens.
# (the hallway's fx != fy: COLMAP's one-focal SIMPLE_RADIAL and RADIAL
# cannot hold it, so those lenses go out as OPENCV, which extends them exactly)
LENSES = {
    "simple_radial": ("OPENCV", "k1=-0.25"),
    "radial": ("OPENCV", "k1=-0.25,k2=0.08"),
    "opencv": ("OPENCV", "k1=-0.25,k2=0.08,p1=0.001,p2=-0.0005"),
    "full_opencv": ("FULL_OPENCV", "k1=-0.2,k2=0.05,p1=0.001,p2=-0.0005,k3=0.01,k4=0.1,k5=0.01,k6=0.001"),
    "opencv_fisheye": ("OPENCV_FISHEYE", "k1=0.05,k2=-0.01,k3=0.002,k4=-0.0003"),
}
with tempfile.TemporaryDirectory() as tmp:
    worst = 0.0
    for model, (colmap_name, coeffs) in LENSES.items():
        seq, res, exp = (os.path.join(tmp, f"{model}-{x}") for x in ("seq", "res", "exp"))
        wm("synth", "hallway", "--out", seq, "--frames", "4", "--camera-model", model, "--distortion", coeffs)
        wm("run", seq, "--variants", "r_and_t_mod", "--features", "points", "--results", res)
        wm("export", "colmap", seq, res, "--variant", "r_and_t_mod", "--out", exp)
        back = pycolmap.Reconstruction(exp)
        cam = next(iter(back.cameras.values()))
        check(cam.model.name == colmap_name, f"{model}: exported as {cam.model.name}, not {colmap_name}")
        want = dict(kv.split("=") for kv in coeffs.split(","))
        names = {"SIMPLE_RADIAL": ["k1"], "RADIAL": ["k1", "k2"], "OPENCV": ["k1", "k2", "p1", "p2"],
                 "FULL_OPENCV": ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
                 "OPENCV_FISHEYE": ["k1", "k2", "k3", "k4"]}[colmap_name]
        got = list(cam.params)[-len(names):]
        check(all(abs(g - float(want.get(n, 0))) < 1e-15 for g, n in zip(got, names)), f"{model}: params {got}")
        for pid, p3 in back.points3D.items():
            errs = []
            for el in p3.track.elements:
                im = back.images[el.image_id]
                uv = back.cameras[im.camera_id].img_from_cam(im.cam_from_world() * p3.xyz)
                errs.append(np.linalg.norm(uv - im.points2D[el.point2D_idx].xy))
            worst = max(worst, abs(float(np.mean(errs)) - p3.error))
        binary, again = os.path.join(tmp, f"{model}-bin"), os.path.join(tmp, f"{model}-again")
        os.makedirs(binary)
        back.write_binary(binary)
        wm("import", "colmap", binary, "--out", again)
        toml = open(os.path.join(again, "sequence.toml")).read()
        back_model = {"OPENCV": "opencv"}.get(colmap_name, model)
        check(f'model = "{back_model}"' in toml and all(f"{n} = {v}" in toml for n, v in want.items()),
              f"{model}: imported back as\n{toml}")
    check(worst < 1e-6, f"pycolmap's reprojection through the lens differs from waymark's by {worst:.2e} px")
    print(f"colmap lenses: {len(LENSES)} models exported and read by pycolmap as written; its projection through "
          f"them matches waymark's to {worst:.1e} px; binary rewrites import back to the same model")

for f in failures:
    print("FAILED:", f)
print(f"colmap_roundtrip: {checks - len(failures)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
