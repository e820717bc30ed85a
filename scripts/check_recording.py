#!/usr/bin/env python3
"""Reads a waymark recording back with rerun-sdk (0.36.3) and checks that,
for every frame and every variant of the run, it holds what the README
promises: a camera transform, a pinhole, an image, the projected model,
residuals, a center ellipsoid and the metric scalars (sigma0 and the
verdict among them); that every failed or suspect frame of poses.json
appears in the text log with its verdict, and that a suspect frame's
projected model is drawn in the suspect class; and that the overlays line
up with the frame (residuals start at the measured features and are a few
pixels long on ok frames, through a lens too).

    target/venv/bin/python scripts/check_recording.py RUN.rrd RESULTS_DIR
"""
import json
import os
import sys
from collections import defaultdict

from rerun.experimental import RrdReader

rrd, results = sys.argv[1], sys.argv[2]
poses = json.load(open(os.path.join(results, "poses.json")))
# an interrupted run ends with a record of its own (no variant): the checks are of the frames done
interrupted = [p for p in poses if p["variant"] is None]
assert all(p["status"].startswith("interrupted: ") for p in interrupted), interrupted
poses = [p for p in poses if p["variant"] is not None]
frames = sorted({p["frame"] for p in poses})
variants = sorted({p["variant"] for p in poses})
ok = {(p["frame"], p["variant"]) for p in poses if p["status"] == "ok"}
suspect = {(p["frame"], p["variant"]) for p in poses if p["status"].startswith("suspect: ")}
failed = {(p["frame"], p["variant"]) for p in poses if p["status"].startswith("failed: ")}
assert len(ok) + len(suspect) + len(failed) == len(poses), "a status is neither ok, suspect: nor failed:"
SUSPECT_CLASS = 41

# (entity, component) -> frames at which it was logged
seen = defaultdict(set)
log_texts = []
classes = defaultdict(set)  # (entity, frame) -> class ids drawn
geometry = {}  # (entity, frame) -> the last positions or strips logged
for chunk in RrdReader(rrd).stream().to_chunks():
    rb = chunk.to_record_batch()
    names = rb.schema.names
    path = chunk.entity_path
    fr = rb.column("frame").to_pylist() if "frame" in names else [None] * rb.num_rows
    for col in names:
        if ":" not in col:
            continue
        values = rb.column(col).to_pylist()
        for f, v in zip(fr, values):
            if v is not None:
                seen[(path, col.split(":")[0])].add(f)
        if col.endswith(":class_ids") and ("/observed/" in path or "/projected/" in path):
            for f, v in zip(fr, values):
                classes[(path, f)].update(v or [])
        if path == "/log" and col == "TextLog:text":
            log_texts += [str(t) for t in values]
        if col in ("Points2D:positions", "LineStrips2D:strips") and ("/observed/" in path or "/projected/" in path
                                                                    or path.endswith("/residuals")):
            for f, v in zip(fr, values):
                if v is not None:
                    geometry[(path, f)] = v

checks, problems = 0, []


def need(entity, archetype, frame_set, what):
    global checks
    checks += 1
    missing = sorted(set(frame_set) - seen[(entity, archetype)])
    if missing:
        problems.append(f"{entity}: {what} missing at frames {missing[:10]}")


for v in variants:
    every = frames
    solved = [f for f in frames if (f, v) in ok or (f, v) in suspect]
    cam, ov = f"/world/{v}/camera", f"/frame/{v}"
    need(cam, "Pinhole", every, "pinhole")
    need(ov + "/observed/points", "Points2D", every, "observed points")
    need(cam, "Transform3D", solved, "camera transform")
    need(ov + "/projected/lines", "LineStrips2D", solved, "projected model lines")
    need(ov + "/projected/points", "Points2D", solved, "projected model points")
    need(ov + "/residuals", "LineStrips2D", solved, "residuals")
    need(f"/world/{v}/center_ellipsoid", "Ellipsoids3D", solved, "center ellipsoid")
    for m in ["rms_px", "inliers", "outliers", "iterations", "center_sigma"]:
        need(f"/metrics/{v}/{m}", "Scalars", solved, f"scalar {m}")
    need(f"/metrics/{v}/time_ms", "Scalars", every, "scalar time_ms")
    need(f"/metrics/{v}/verdict", "Scalars", every, "scalar verdict")
    with_sigma0 = [p["frame"] for p in poses if p["variant"] == v and p["sigma0"] is not None]
    need(f"/metrics/{v}/sigma0", "Scalars", with_sigma0, "scalar sigma0")
# the frame's image once per frame (with frames), whatever the number of
# variants: one EncodedImage entity, and none under the variants' cameras
if any(k[0] == "/frame/image" for k in seen):
    checks += 1
    need("/frame/image", "EncodedImage", frames, "the frame's image")
    extra = sorted({k[0] for k in seen if k[1] == "EncodedImage" and k[0] != "/frame/image"})
    if extra:
        problems.append(f"images logged more than once per frame: {extra}")
# frames with outliers draw them in the outlier class (1)
for p in poses:
    if p["status"] == "ok" and p["outliers"]:
        checks += 1
        cam = f"/frame/{p['variant']}/observed"
        drawn = classes[(cam + "/points", p["frame"])] | classes[(cam + "/lines", p["frame"])]
        if 1 not in drawn:
            problems.append(f"frame {p['frame']} of {p['variant']}: {len(p['outliers'])} outliers but none drawn as outliers")
# model extension: new and refined points carry 3-sigma ellipsoids
model_path = os.path.join(results, "model.json")
if os.path.exists(model_path):
    extended = [p for p in json.load(open(model_path))["points"] if p["status"] in ("new", "refined")]
    if extended:
        checks += 1
        if not seen[("/world/model/ellipsoids", "Ellipsoids3D")]:
            problems.append(f"{len(extended)} new or refined points but no /world/model/ellipsoids")
        # the extension grows frame by frame, with the frame's rays as their own entity
        checks += 1
        if len(seen[("/world/model/ellipsoids", "Ellipsoids3D")]) < min(2, len(frames) - 1):
            problems.append("the ellipsoids are logged at one frame only, not as the extension grows")
        checks += 1
        if not seen[("/world/rays", "LineStrips3D")]:
            problems.append("no /world/rays for the frames' rays to the new points")
# the image front end, when it ran: its detections, tracks, matches and scalars every frame
if any(k[0].startswith("/world/frontend/") for k in seen):
    fe = "/frame/frontend"
    for entity, arch in [(fe + "/corners", "Points2D"), (fe + "/segments", "LineStrips2D"),
                         (fe + "/tracks", "LineStrips2D"), (fe + "/matched", "Points2D"),
                         (fe + "/unmatched", "Points2D"), ("/frame/image", "EncodedImage")]:
        need(entity, arch, every, "front-end " + entity.rsplit("/", 1)[1])
    for m in ["detections", "live_tracks", "segments", "matches", "rejected", "time_ms"]:
        need(f"/metrics/frontend/{m}", "Scalars", every, f"front-end scalar {m}")
# moving edges (`--measure edges`), when they ran: each frame's sites,
# their search lines and their count
if any(k[0] == "/frame/frontend/edge_sites" for k in seen):
    fe = "/frame/frontend"
    for entity, arch in [(fe + "/edge_sites", "Points2D"), (fe + "/edge_searches", "LineStrips2D"),
                         ("/metrics/frontend/edge_sites", "Scalars")]:
        need(entity, arch, every, "moving-edge " + entity.rsplit("/", 1)[1])
# hybrid (`--measure hybrid`): the KLT points on faces, from the second frame on
if any(k[0] == "/frame/frontend/klt_points" for k in seen):
    checks += 1
    if len(seen[("/frame/frontend/klt_points", "Points2D")]) < len(frames) - 1:
        problems.append("the KLT points are not logged on every frame after the first")
# pose from nothing (a model with learned appearance): each relocalized
# frame (named in the log) has its keypoint matches and its scalar
import re
relocalized = sorted(int(m.group(1)) for t in log_texts for m in [re.search(r"frame (\d+): relocalized", t)] if m)
if "--relocalized" in sys.argv:
    checks += 1
    if not relocalized:
        problems.append("--relocalized: no frame was relocalized (pose from nothing)")
if relocalized:
    print(f"check_recording: frames relocalized: {relocalized}")
    need("/frame/frontend/keypoint_matches", "Points2D", relocalized, "keypoint matches of a relocalized frame")
    need("/metrics/frontend/relocalized", "Scalars", relocalized, "relocalized scalar")
checks += 1
if not any(k[0] == "/world/model/points" for k in seen):
    problems.append("the model points are missing")
for f, v in sorted(failed):
    checks += 1
    if not any(f"frame {f}, {v}: failed" in t for t in log_texts):
        problems.append(f"failed frame {f} of {v} is not in the text log")
for f, v in sorted(suspect):
    checks += 2
    if not any(f"frame {f}, {v}: suspect: " in t for t in log_texts):
        problems.append(f"suspect frame {f} of {v} is not in the text log")
    if SUSPECT_CLASS not in classes[(f"/frame/{v}/projected/points", f)]:
        problems.append(f"suspect frame {f} of {v}: projected model not drawn in the suspect class")

# the overlays line up with the image: every residual starts at a measured
# feature as drawn (a point or a segment's end), and an ok frame's residuals
# (measured feature to the model projected through the frame's lens) are a
# few pixels at most: a model drawn without the lens would miss by the
# distortion (several pixels at the corners)
lengths = []
for f, v in sorted(ok):
    cam = f"/frame/{v}"
    res = geometry.get((cam + "/residuals", f)) or []
    drawn = [tuple(p) for p in geometry.get((cam + "/observed/points", f)) or []]
    drawn += [tuple(q) for s in geometry.get((cam + "/observed/lines", f)) or [] for q in s]
    checks += 1
    far = [r for r in res if not any(abs(r[0][0] - q[0]) + abs(r[0][1] - q[1]) < 1e-2 for q in drawn)]
    if far:
        problems.append(f"frame {f} of {v}: {len(far)} residuals do not start at a measured feature, e.g. {far[0]}")
    lengths += [((r[1][0] - r[0][0]) ** 2 + (r[1][1] - r[0][1]) ** 2) ** 0.5 for r in res]
if lengths:
    checks += 1
    lengths.sort()
    med = lengths[len(lengths) // 2]
    if med > 3.0:
        problems.append(f"the ok frames' residuals have a median of {med:.2f} px: the overlays do not line up")

for p in problems:
    print("MISSING:", p)
print(f"check_recording: {len(frames)} frames x {len(variants)} variants, {len(suspect)} suspect and "
      f"{len(failed)} failed frame(s) in the log")
print(f"check_recording: {checks - len(problems)} passed, {len(problems)} failed")
sys.exit(1 if problems else 0)
