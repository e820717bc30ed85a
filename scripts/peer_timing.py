#!/usr/bin/env python3
"""Times waymark's least-squares point pose beside OpenCV's solvePnP
(iterative LM from the same start) and PoseLib's refine_absolute_pose on the
same problems: 100 points, 1 px noise, a start 10 deg and 10 % off.

    cargo build --release && target/venv/bin/python scripts/peer_timing.py [--problems 200]
    target/venv/bin/python scripts/peer_timing.py --no-initial   # pose from nothing, 20-80 % outliers

waymark's time is measured inside the binary around the solve alone (no
process start or JSON); the peers' with perf_counter around the call, which
adds Python's call overhead (a microsecond or two).

With --check, exits 1 when a claim no longer holds: waymark's estimates are
PoseLib's (the same least-squares minimum: median and largest error equal
to 1e-6 degree), and its median time is at most 2x PoseLib's and below
OpenCV's (measured 47 / 36 / 119 us on this 2-core VM).
"""
import argparse
import sys
import time

import cv2
import numpy as np
import poselib

from common import angle_deg, offset_start, pose_payload, quat_to_mat, random_problem, waymark

ap = argparse.ArgumentParser()
ap.add_argument("--problems", type=int, default=200)
ap.add_argument("--points", type=int, default=100)
ap.add_argument("--seed", type=int, default=7)
ap.add_argument("--check", action="store_true", help="exit 1 when a claim no longer holds")
ap.add_argument("--no-initial", action="store_true",
                help="instead: pose with no initial estimate at 20-80 %% outliers (waymark msac, PoseLib "
                     "estimate_absolute_pose, OpenCV solvePnPRansac), 200 points, 40 problems a rate")
a = ap.parse_args()


def no_initial():
    """Success (rotation within 1 degree, center within 2 % of the points'
    distance), median time and median rotation error of each method with
    no initial estimate; mismatches are uniform over the image."""
    rng = np.random.default_rng(a.seed)
    print("no initial estimate: 200 points, 1 px noise, 40 problems a rate; success = 1 deg and 2 % of the distance")
    print(f"{'method':<24} {'outliers':>8} {'success':>8} {'median ms':>10} {'median err deg':>15}")
    for frac in [0.2, 0.4, 0.6, 0.7, 0.8]:
        probs = []
        for _ in range(40):
            p = random_problem(rng, 200, 1.0)
            bad = rng.uniform(size=200) < frac
            p["uv"][bad] = np.column_stack([rng.uniform(0, p["width"], bad.sum()), rng.uniform(0, p["height"], bad.sum())])
            probs.append(p)
        rows = {k: {"ok": 0, "ms": [], "deg": []} for k in ["waymark msac", "PoseLib estimate_absolute_pose", "OpenCV solvePnPRansac"]}

        def score(name, p, r, c, ms):
            s = rows[name]
            s["ms"].append(ms)
            deg = angle_deg(r, p["R"])
            s["deg"].append(deg)
            dist = np.mean(np.linalg.norm(p["xyz"] - p["C"], axis=1))
            if deg < 1.0 and np.linalg.norm(c - p["C"]) < 0.02 * dist:
                s["ok"] += 1

        res = waymark(["pose", "--variant", "msac"], pose_payload(probs))["results"]
        for p, r in zip(probs, res):
            if r.get("q") is None:
                rows["waymark msac"]["ms"].append(r.get("time_ms", 0.0))
                continue
            score("waymark msac", p, quat_to_mat(np.array(r["q"])), np.array(r["center"]), r["time_ms"])
        cam = None
        for p in probs:
            cam = {"model": "PINHOLE", "width": p["width"], "height": p["height"],
                   "params": [p["K"][0, 0], p["K"][1, 1], p["K"][0, 2], p["K"][1, 2]]}
            t0 = time.perf_counter()
            pose, _ = poselib.estimate_absolute_pose(p["uv"], p["xyz"], cam, {"max_reproj_error": 3.0}, {})
            ms = (time.perf_counter() - t0) * 1e3
            score("PoseLib estimate_absolute_pose", p, pose.R, -pose.R.T @ pose.t, ms)
            t0 = time.perf_counter()
            ok, rvec, tvec, _ = cv2.solvePnPRansac(p["xyz"], p["uv"], p["K"], None, reprojectionError=3.0,
                                                   iterationsCount=10000, confidence=0.999)
            ms = (time.perf_counter() - t0) * 1e3
            if ok:
                r = cv2.Rodrigues(rvec)[0]
                score("OpenCV solvePnPRansac", p, r, -r.T @ tvec.ravel(), ms)
            else:
                rows["OpenCV solvePnPRansac"]["ms"].append(ms)
        for k, s in rows.items():
            deg = f"{np.median(s['deg']):.4f}" if s["deg"] else "-"
            print(f"{k:<24} {frac * 100:>7.0f}% {s['ok']:>5}/40 {np.median(s['ms']):>10.3f} {deg:>15}")


if a.no_initial:
    no_initial()
    sys.exit(0)
rng = np.random.default_rng(a.seed)
probs = [random_problem(rng, a.points, 1.0) for _ in range(a.problems)]
starts = [offset_start(p, 10.0, 0.10, rng) for p in probs]


def best_of(f, reps=5):
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = f()
        t.append(time.perf_counter() - t0)
    return min(t) * 1e3, out


# PoseLib refines with a Cauchy loss by default; plain least squares is ours.
LSQ = {"loss_type": "TRIVIAL"}
stats = {k: {"ms": [], "deg": [], "iters": []} for k in ["waymark r_and_t", "OpenCV solvePnP", "PoseLib refine"]}
res = waymark(["pose", "--variant", "r_and_t"], pose_payload(probs, starts))["results"]
for p, (r0, t0), r in zip(probs, starts, res):
    s = stats["waymark r_and_t"]
    s["ms"].append(r["time_ms"])
    s["deg"].append(angle_deg(quat_to_mat(np.array(r["q"])), p["R"]))
    s["iters"].append(r["iterations"])

    rvec0, tvec0 = cv2.Rodrigues(r0)[0], t0.reshape(3, 1).copy()
    ms, out = best_of(lambda: cv2.solvePnP(p["xyz"], p["uv"], p["K"], None, rvec0.copy(), tvec0.copy(), True,
                                           cv2.SOLVEPNP_ITERATIVE))
    stats["OpenCV solvePnP"]["ms"].append(ms)
    stats["OpenCV solvePnP"]["deg"].append(angle_deg(cv2.Rodrigues(out[1])[0], p["R"]))

    cam = {"model": "PINHOLE", "width": p["width"], "height": p["height"],
           "params": [p["K"][0, 0], p["K"][1, 1], p["K"][0, 2], p["K"][1, 2]]}
    init = poselib.CameraPose()
    init.R = r0
    init.t = t0
    ms, (pose, info) = best_of(lambda: poselib.refine_absolute_pose(p["uv"], p["xyz"], init, cam, LSQ))
    stats["PoseLib refine"]["ms"].append(ms)
    stats["PoseLib refine"]["deg"].append(angle_deg(pose.R, p["R"]))
    stats["PoseLib refine"]["iters"].append(info.get("iterations", 0))

print(f"{a.problems} problems, {a.points} points, 1 px noise, start 10 deg / 10 % off")
print(f"{'method':<18} {'median ms':>10} {'p90 ms':>8} {'median err deg':>15} {'max err deg':>12} {'median iters':>13}")
for k, s in stats.items():
    it = f"{np.median(s['iters']):.0f}" if s["iters"] else "-"
    print(f"{k:<18} {np.median(s['ms']):>10.4f} {np.percentile(s['ms'], 90):>8.4f} {np.median(s['deg']):>15.5f} "
          f"{np.max(s['deg']):>12.5f} {it:>13}")

if a.check:
    w, pl, cv = stats["waymark r_and_t"], stats["PoseLib refine"], stats["OpenCV solvePnP"]
    failures = []
    for f, name in [(np.median, "median"), (np.max, "largest")]:
        if abs(f(w["deg"]) - f(pl["deg"])) > 1e-6:
            failures.append(f"{name} error {f(w['deg']):.7f} deg against PoseLib's {f(pl['deg']):.7f}")
    if np.median(w["ms"]) > 2.0 * np.median(pl["ms"]):
        failures.append(f"median time {np.median(w['ms']) * 1e3:.1f} us, over 2x PoseLib's {np.median(pl['ms']) * 1e3:.1f}")
    if np.median(w["ms"]) >= np.median(cv["ms"]):
        failures.append(f"median time {np.median(w['ms']) * 1e3:.1f} us, not below OpenCV's {np.median(cv['ms']) * 1e3:.1f}")
    for f in failures:
        print("CLAIM FAILED:", f)
    print(f"peer_timing: {4 - len(failures)} passed, {len(failures)} failed")
    sys.exit(1 if failures else 0)
