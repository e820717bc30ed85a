#!/usr/bin/env python3
"""Writes tests/data/valid_tiny (a small valid sequence) and the damaged
sequences of tests/data/damaged/, each a copy of the valid one with one
defect and an `expect.txt` listing what the error message must contain
(one substring per line). tests/sequences.rs runs `waymark run` on each.

    target/venv/bin/python scripts/make_damaged_corpus.py
"""
import os
import shutil

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "data")
VALID = os.path.join(ROOT, "valid_tiny")
DAMAGED = os.path.join(ROOT, "damaged")

TOML = """format = "waymark-sequence/1"
name = "tiny"
units = "m"

[camera]
width = 64
height = 48
fx = 60.0
fy = 60.0
cx = 32.0
cy = 24.0

[noise]
pixel_sigma = 0.5
"""
MODEL = """{
  "points": [
    {"id": "p0", "xyz": [-1.0, -1.0, 5.0]},
    {"id": "p1", "xyz": [1.0, -1.0, 6.0]},
    {"id": "p2", "xyz": [1.0, 1.0, 5.5], "sigma": 0.01},
    {"id": "p3", "xyz": [-1.0, 1.0, 6.5]}
  ],
  "lines": [
    {"id": "l0", "a": [-1.0, 0.0, 5.0], "b": [1.0, 0.5, 6.0]}
  ]
}
"""


def project(p, c=(0.0, 0.0, 0.0)):
    x, y, z = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    return 60.0 * x / z + 32.0, 60.0 * y / z + 24.0


def observations():
    rows = ["frame,kind,id,u,v,u2,v2"]
    pts = {"p0": (-1, -1, 5), "p1": (1, -1, 6), "p2": (1, 1, 5.5), "p3": (-1, 1, 6.5)}
    for f in range(2):
        c = (0.1 * f, 0.0, 0.0)
        for k, p in pts.items():
            u, v = project(p, c)
            rows.append(f"{f},point,{k},{u:.4f},{v:.4f},,")
        a, b = project((-1, 0, 5), c), project((1, 0.5, 6), c)
        rows.append(f"{f},line,l0,{a[0]:.4f},{a[1]:.4f},{b[0]:.4f},{b[1]:.4f}")
    return "\n".join(rows) + "\n"


def write_valid(d):
    os.makedirs(d, exist_ok=True)
    open(os.path.join(d, "sequence.toml"), "w").write(TOML)
    open(os.path.join(d, "model.json"), "w").write(MODEL)
    open(os.path.join(d, "observations.csv"), "w").write(observations())


def edit(d, name, fn):
    p = os.path.join(d, name)
    text = open(p).read()
    open(p, "w").write(fn(text))


def replace_line(text, n, new):
    lines = text.split("\n")
    lines[n - 1] = new
    return "\n".join(lines)


def frames(d, shapes):
    os.makedirs(os.path.join(d, "frames"), exist_ok=True)
    for i, (h, w) in enumerate(shapes):
        cv2.imwrite(os.path.join(d, "frames", f"{i:04}.png"), np.full((h, w), 128, np.uint8))


CASES = {
    "missing_toml": (lambda d: os.remove(os.path.join(d, "sequence.toml")), ["sequence.toml", "cannot read"]),
    "toml_syntax": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("width = 64", "width = = 64")), ["sequence.toml:6", "invalid string"]),
    "toml_wrong_format": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("sequence/1", "sequence/2")), ["sequence.toml:1", "field 'format'", "'waymark-sequence/2' is not 'waymark-sequence/1'"]),
    "toml_negative_focal": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("fx = 60.0", "fx = -60.0")), ["sequence.toml", "camera.fx", "positive"]),
    "toml_nan_sigma": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("pixel_sigma = 0.5", "pixel_sigma = nan")), ["sequence.toml:14", "noise.pixel_sigma", "must be positive and finite"]),
    "toml_unknown_key": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("fy = 60.0", "fy = 60.0\nfocal = 3")), ["sequence.toml:10", "unknown field `focal`"]),
    "path_leaves_folder": (lambda d: edit(d, "sequence.toml", lambda t: t.replace('units = "m"', 'units = "m"\nobservations = "../elsewhere.csv"')), ["sequence.toml", "field 'observations'", "leaves the sequence folder"]),
    "missing_model": (lambda d: os.remove(os.path.join(d, "model.json")), ["model.json", "cannot read"]),
    "model_syntax": (lambda d: edit(d, "model.json", lambda t: replace_line(t, 4, '    {"id": "p1", "xyz": [1.0, -1.0 6.0]},')), ["model.json:4", "expected `,` or `]`"]),
    "model_duplicate_id": (lambda d: edit(d, "model.json", lambda t: t.replace('"id": "p3"', '"id": "p1"')), ["model.json:6", "duplicate id 'p1'"]),
    "model_infinite": (lambda d: edit(d, "model.json", lambda t: t.replace("[1.0, 1.0, 5.5]", "[1.0, 1e999, 5.5]")), ["model.json:5", "number out of range"]),
    "model_bad_cov": (lambda d: edit(d, "model.json", lambda t: t.replace('"sigma": 0.01', '"cov": [1, 0, 0, 0, 1, 0, 0, 0]')), ["model.json:5", "field 'cov'", "p2"]),
    "model_bad_line_ends": (lambda d: edit(d, "model.json", lambda t: t.replace('  "lines": [', '  "line_ends": "roughly",\n  "lines": [')), ["model.json:8", "field 'line_ends'", "roughly"]),
    "model_bad_face": (lambda d: edit(d, "model.json", lambda t: t.replace('  "lines": [', '  "faces": [{"id": "f0", "vertices": [[0, 0, 5], [1, 0, 5]]}],\n  "lines": [')), ["model.json:8", "field 'vertices'", "at least 3"]),
    "model_bad_edges": (lambda d: edit(d, "model.json", lambda t: t.replace('  "lines": [', '  "edges": "painted",\n  "lines": [')), ["model.json:8", "field 'edges'", "painted"]),
    "model_bad_descriptor": (lambda d: edit(d, "model.json", lambda t: t.replace('"sigma": 0.01', '"sigma": 0.01, "descriptors": ["00ff"]')), ["model.json:5", "field 'descriptors'", "64 hex digits"]),
    "model_zero_contrast": (lambda d: edit(d, "model.json", lambda t: t.replace('"b": [1.0, 0.5, 6.0]', '"b": [1.0, 0.5, 6.0], "contrast": 0')), ["model.json:9", "field 'contrast'", "never 0"]),
    "model_wrong_type": (lambda d: edit(d, "model.json", lambda t: t.replace('"xyz": [-1.0, 1.0, 6.5]', '"xyz": "here"')), ["model.json:6", "expected an array of length 3"]),
    "obs_missing_file": (lambda d: os.remove(os.path.join(d, "observations.csv")), ["observations.csv", "missing"]),
    "obs_not_a_number": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 3, "0,point,p1,abc,10.0,,")), ["observations.csv:3", "field 'u'", "'abc' is not a number"]),
    "obs_nan": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 4, "0,point,p2,NaN,10.0,,")), ["observations.csv:4", "field 'u'", "not finite"]),
    "obs_infinite": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 5, "0,point,p3,10.0,inf,,")), ["observations.csv:5", "field 'v'", "not finite"]),
    "obs_bad_kind": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 2, "0,corner,p0,10.0,10.0,,")), ["observations.csv:2", "field 'kind'", "corner"]),
    "obs_kind_mismatch": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 2, "0,point,l0,10.0,10.0,,")), ["observations.csv:2", "field 'kind'", "model line"]),
    "obs_duplicate": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 3, "0,point,p0,11.0,10.0,,")), ["observations.csv:3", "field 'id'", "twice"]),
    "obs_missing_column": (lambda d: edit(d, "observations.csv", lambda t: t.replace("frame,kind,id,u,v,u2,v2", "frame,kind,id,u,v,u2")), ["observations.csv:1", "field 'v2'", "missing column"]),
    "obs_field_count": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 6, "0,line,l0,1,2,3")), ["observations.csv:6", "6 fields"]),
    "obs_negative_frame": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 2, "-1,point,p0,10.0,10.0,,")), ["observations.csv:2", "field 'frame'", "is not a frame index"]),
    "frames_wrong_size": (lambda d: frames(d, [(48, 64), (32, 32)]), ["0001.png", "32x32", "64x48"]),
    "frames_unreadable": (lambda d: (frames(d, [(48, 64), (48, 64)]), open(os.path.join(d, "frames", "0001.png"), "wb").write(b"not a png at all")), ["0001.png", "unreadable image"]),
    "frame_beyond_images": (lambda d: (frames(d, [(48, 64)])), ["observations.csv:7", "field 'frame'", "1 images"]),
    "priors_bad_quaternion": (lambda d: open(os.path.join(d, "priors.csv"), "w").write(
        "frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n0,2,0,0,0,0,0,0,5,1,1,1\n"), ["priors.csv:2", "field 'qw'", "norm"]),
    "priors_zero_sigma": (lambda d: open(os.path.join(d, "priors.csv"), "w").write(
        "frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n0,1,0,0,0,0,0,0,5,1,0,1\n"), ["priors.csv:2", "field 'sigma_cy'", "positive"]),
    "camera_unknown_model": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("cy = 24.0", 'cy = 24.0\nmodel = "kannala"')), ["sequence.toml:12", "camera.model", "unknown lens model 'kannala'", "opencv_fisheye"]),
    "camera_coefficient_not_in_model": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("cy = 24.0", 'cy = 24.0\nmodel = "radial"\nk1 = -0.1\np1 = 0.001')), ["sequence.toml:14", "camera.p1", "radial has no coefficient p1", "k1, k2"]),
    "camera_nan_coefficient": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("cy = 24.0", 'cy = 24.0\nmodel = "simple_radial"\nk1 = nan')), ["sequence.toml:13", "camera.k1", "not finite"]),
    "camera_not_invertible": (lambda d: edit(d, "sequence.toml", lambda t: t.replace("cy = 24.0", 'cy = 24.0\nmodel = "simple_radial"\nk1 = -0.9')), ["sequence.toml:12", "camera.model", "not invertible at pixel"]),
    "cameras_unknown_model": (lambda d: open(os.path.join(d, "cameras.csv"), "w").write(
        "frame,fx,fy,cx,cy,model,k1\n0,60,60,32,24,fisheye,0.1\n"), ["cameras.csv:2", "field 'model'", "unknown lens model 'fisheye'"]),
    "cameras_coefficient_not_in_model": (lambda d: open(os.path.join(d, "cameras.csv"), "w").write(
        "frame,fx,fy,cx,cy,model,k1,p1\n0,60,60,32,24,simple_radial,-0.1,0.002\n"), ["cameras.csv:2", "field 'p1'", "simple_radial has no coefficient p1"]),
    "cameras_not_invertible": (lambda d: open(os.path.join(d, "cameras.csv"), "w").write(
        "frame,fx,fy,cx,cy,model,k1\n0,60,60,32,24,simple_radial,0.1\n1,60,60,32,24,simple_radial,-0.95\n"), ["cameras.csv:3", "field 'model'", "not invertible"]),
    "cameras_duplicate_frame": (lambda d: open(os.path.join(d, "cameras.csv"), "w").write(
        "frame,fx,fy,cx,cy\n0,60,60,32,24\n0,61,61,32,24\n"), ["cameras.csv:3", "field 'frame'", "twice"]),
    "ground_truth_missing_column": (lambda d: open(os.path.join(d, "ground_truth.csv"), "w").write(
        "frame,qw,qx,qy,qz,tx,ty\n0,1,0,0,0,0,0\n"), ["ground_truth.csv:1", "field 'tz'", "missing column"]),
    # saved by a spreadsheet: a byte-order mark (the header still names the bad column, not the mark),
    # a quoted field with a comma in it (one field, not two), and a byte that is not UTF-8
    "obs_bom_unknown_column": (lambda d: edit(d, "observations.csv", lambda t: "\ufeff" + t.replace("u2,v2", "u2,v2x", 1)), ["observations.csv:1", "field 'v2x'", "unknown column"]),
    "obs_quoted_comma": (lambda d: edit(d, "observations.csv", lambda t: replace_line(t, 3, '0,point,"p1","1,5",10.0,,')), ["observations.csv:3", "field 'u'", "'1,5' is not a number"]),
    "obs_not_utf8": (lambda d: open(os.path.join(d, "observations.csv"), "ab").write(b"1,point,p\xe9,1.0,2.0,,\n"), ["observations.csv:12", "not UTF-8"]),
    "named_file_missing": (lambda d: edit(d, "sequence.toml", lambda t: t.replace('units = "m"', 'units = "m"\npriors = "odometry.csv"')), ["sequence.toml", "field 'priors'", "'odometry.csv' does not exist"]),
}

if __name__ == "__main__":
    shutil.rmtree(VALID, ignore_errors=True)
    shutil.rmtree(DAMAGED, ignore_errors=True)
    write_valid(VALID)
    for name, (damage, expect) in CASES.items():
        d = os.path.join(DAMAGED, name)
        write_valid(d)
        damage(d)
        open(os.path.join(d, "expect.txt"), "w").write("\n".join(expect) + "\n")
    print(f"wrote {VALID} and {len(CASES)} damaged sequences in {DAMAGED}")
