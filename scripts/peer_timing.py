#!/usr/bin/env python3
"""Times waymark's least-squares point pose beside OpenCV's solvePnP
(iterative LM from the same start) and PoseLib's refine_absolute_pose on the
same problems: 100 points, 1 px noise, a start 10 deg and 10 % off.

    cargo build --release && target/venv/bin/python scripts/peer_timing.py [--problems 200]
    target/venv/bin/python scripts/peer_timing.py --no-initial   # pose from nothing, 20-80 % outliers

waymark's time is measured inside the binary around the solve alone (no
process start or JSON); PoseLib's with perf_counter around the call, less
that call's own overhead (converting the arrays and crossing into C++),
measured per problem by the same call with zero iterations (the least of
five) and taken off, so the two are timed alike. A zero-iteration call
still evaluates the cost once, so the net time slightly favours PoseLib.
OpenCV's is the raw call (its claim is only "below OpenCV's"). A failed
solve is a failure: it counts against the successes, and its time (as
measured) stays in the medians; it is never taken as 0 ms.

With --check, exits 1 when a claim no longer holds: waymark's estimates are
PoseLib's (the same least-squares minimum: median and largest error equal
to 1e-6 degree), and its median time is at most --refine-ratio (default
0.6, the claim) times PoseLib's and below OpenCV's. The claims are
0.6x (refine) and 0.5x (pose from nothing) PoseLib; CI checks them at 0.72 and 0.6 (a noise margin of 20 %). Each
method's refine time is the least of 20 solves of each problem (waymark's
`pose --repeat 20`, inside the binary; the peers' from Python, PoseLib's
call overhead taken off as above); pose from nothing, the least of five. With --no-initial
(and --pnpl), at every outlier rate: waymark's successes at least PoseLib's
and its median time at most --time-ratio (default 0.5, the README's claim)
times PoseLib's.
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
ap.add_argument("--refine-ratio", type=float, default=0.6,
                help="with --check: the largest waymark / PoseLib median refine time allowed")
ap.add_argument("--time-ratio", type=float, default=0.5,
                help="with --no-initial --check: the largest waymark / PoseLib median time allowed")
ap.add_argument("--pnpl", action="store_true",
                help="with --no-initial: 100 points and 100 lines (waymark msac, PoseLib "
                     "estimate_absolute_pose_pnpl)")
ap.add_argument("--no-initial", action="store_true",
                help="instead: pose with no initial estimate at 20-80 %% outliers (waymark msac, PoseLib "
                     "estimate_absolute_pose, OpenCV solvePnPRansac), 200 points, 40 problems a rate")
a = ap.parse_args()


def add_lines(rng, p, n):
    """`n` segments seen by `p`'s camera: two points 4-12 units in front
    each, their projections with `p`'s noise."""
    q = random_problem(rng, 2 * n, p["sigma"], p["width"], p["height"], p["K"][0, 0])
    # re-pose q's points into p's world: camera-frame points from q, then p's pose
    pc = (q["R"] @ q["xyz"].T).T + q["t"]
    xyz = (p["R"].T @ (pc - p["t"]).T).T
    p["l3d_1"], p["l3d_2"] = xyz[:n], xyz[n:]
    p["l2d_1"], p["l2d_2"] = q["uv"][:n], q["uv"][n:]
    return p


def mismatch(rng, p, frac):
    """Each point (and segment) replaced by a uniform one in the image with probability `frac`."""
    def uniform(m):
        return np.column_stack([rng.uniform(0, p["width"], m), rng.uniform(0, p["height"], m)])
    bad = rng.uniform(size=len(p["uv"])) < frac
    p["uv"][bad] = uniform(bad.sum())
    if "l2d_1" in p:
        bad = rng.uniform(size=len(p["l2d_1"])) < frac
        p["l2d_1"][bad], p["l2d_2"][bad] = uniform(bad.sum()), uniform(bad.sum())


def best_of(f, reps=5):
    """The least of `reps` timings of `f()`, in ms, and its last result."""
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = f()
        t.append(time.perf_counter() - t0)
    return min(t) * 1e3, out


def no_initial():
    """Success (rotation within 1 degree, center within 2 % of the points'
    distance), median time and median rotation error of each method with
    no initial estimate; mismatches are uniform over the image. With
    --pnpl, 100 points and 100 lines against PoseLib's pnpl."""
    rng = np.random.default_rng(a.seed)
    n_pts = 100 if a.pnpl else 200
    what = "100 points and 100 lines" if a.pnpl else "200 points"
    print(f"no initial estimate: {what}, 1 px noise, 40 problems a rate; success = 1 deg and 2 % of the distance")
    print(f"{'method':<32} {'outliers':>8} {'success':>8} {'median ms':>10} {'median err deg':>15}")
    peers = ["PoseLib estimate_absolute_pose_pnpl"] if a.pnpl else ["PoseLib estimate_absolute_pose", "OpenCV solvePnPRansac"]
    table = []
    for frac in [0.2, 0.4, 0.6, 0.7, 0.8]:
        probs = []
        for _ in range(40):
            p = random_problem(rng, n_pts, 1.0)
            if a.pnpl:
                add_lines(rng, p, 100)
            mismatch(rng, p, frac)
            probs.append(p)
        rows = {k: {"ok": 0, "ms": [], "deg": [], "overhead": []} for k in ["waymark msac"] + peers}

        def score(name, p, r, c, ms):
            s = rows[name]
            s["ms"].append(ms)
            deg = angle_deg(r, p["R"])
            s["deg"].append(deg)
            dist = np.mean(np.linalg.norm(p["xyz"] - p["C"], axis=1))
            if deg < 1.0 and np.linalg.norm(c - p["C"]) < 0.02 * dist:
                s["ok"] += 1

        payload = pose_payload(probs)
        if a.pnpl:
            for item, p in zip(payload["problems"], probs):
                item["lines"] = [{"a": list(x1), "b": list(x2), "uv": [*u1, *u2]}
                                 for x1, x2, u1, u2 in zip(p["l3d_1"], p["l3d_2"], p["l2d_1"], p["l2d_2"])]
        res = waymark(["pose", "--variant", "msac"], payload)["results"]
        for p, r in zip(probs, res):
            if r.get("q") is None:
                # a failure: no success, and the time it took (never 0 ms)
                rows["waymark msac"]["ms"].append(r["time_ms"])
                continue
            score("waymark msac", p, quat_to_mat(np.array(r["q"])), np.array(r["center"]), r["time_ms"])
        for p in probs:
            cam = {"model": "PINHOLE", "width": p["width"], "height": p["height"],
                   "params": [p["K"][0, 0], p["K"][1, 1], p["K"][0, 2], p["K"][1, 2]]}
            if a.pnpl:
                def call(ransac, p=p, cam=cam):
                    return poselib.estimate_absolute_pose_pnpl(
                        p["uv"], p["xyz"], p["l2d_1"], p["l2d_2"], p["l3d_1"], p["l3d_2"], cam, ransac, {})
                opts = {"max_reproj_error": 3.0, "max_epipolar_error": 3.0}
                name = "PoseLib estimate_absolute_pose_pnpl"
            else:
                def call(ransac, p=p, cam=cam):
                    return poselib.estimate_absolute_pose(p["uv"], p["xyz"], cam, ransac, {})
                opts = {"max_reproj_error": 3.0}
                name = "PoseLib estimate_absolute_pose"
            t0 = time.perf_counter()
            pose, _ = call(opts)
            ms = (time.perf_counter() - t0) * 1e3
            # the call's overhead: the same call with no RANSAC iteration
            overhead, _ = best_of(lambda: call({**opts, "min_iterations": 0, "max_iterations": 0}))
            rows[name]["overhead"].append(overhead)
            score(name, p, pose.R, -pose.R.T @ pose.t, max(ms - overhead, 0.0))
            if a.pnpl:
                continue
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
            net = f"  (call overhead {np.median(s['overhead']) * 1e3:.1f} us taken off)" if s["overhead"] else ""
            print(f"{k:<32} {frac * 100:>7.0f}% {s['ok']:>5}/40 {np.median(s['ms']):>10.3f} {deg:>15}{net}")
        table.append((frac, rows))
    return table


if a.no_initial:
    table = no_initial()
    if a.check:
        failures = []
        peer = "PoseLib estimate_absolute_pose_pnpl" if a.pnpl else "PoseLib estimate_absolute_pose"
        for frac, rows in table:
            w, pl = rows["waymark msac"], rows[peer]
            if w["ok"] < pl["ok"]:
                failures.append(f"{frac:.0%} outliers: {w['ok']}/40 against {pl['ok']}/40")
            ratio = np.median(w["ms"]) / np.median(pl["ms"])
            if ratio > a.time_ratio:
                failures.append(f"{frac:.0%} outliers: median time {ratio:.2f}x PoseLib's, over {a.time_ratio}")
        for f in failures:
            print("CLAIM FAILED:", f)
        print(f"peer_timing --no-initial: {2 * len(table) - len(failures)} passed, {len(failures)} failed")
        sys.exit(1 if failures else 0)
    sys.exit(0)
rng = np.random.default_rng(a.seed)
probs = [random_problem(rng, a.points, 1.0) for _ in range(a.problems)]
starts = [offset_start(p, 10.0, 0.10, rng) for p in probs]


# PoseLib refines with a Cauchy loss by default; plain least squares is ours.
LSQ = {"loss_type": "TRIVIAL"}
stats = {k: {"ms": [], "deg": [], "iters": []} for k in ["waymark r_and_t", "OpenCV solvePnP", "PoseLib refine"]}
overheads = []
# waymark timed as the peers are: the least of REPS solves of each problem
# (enough that PoseLib's net time, its refine less its zero-iteration call,
# holds from run to run: docs/benchmarks.md)
REPS = 20
res = waymark(["pose", "--variant", "r_and_t", "--repeat", str(REPS)], pose_payload(probs, starts))["results"]
for p, (r0, t0), r in zip(probs, starts, res):
    s = stats["waymark r_and_t"]
    s["ms"].append(r["time_ms"])
    s["deg"].append(angle_deg(quat_to_mat(np.array(r["q"])), p["R"]))
    s["iters"].append(r["iterations"])

    rvec0, tvec0 = cv2.Rodrigues(r0)[0], t0.reshape(3, 1).copy()
    ms, out = best_of(lambda: cv2.solvePnP(p["xyz"], p["uv"], p["K"], None, rvec0.copy(), tvec0.copy(), True,
                                           cv2.SOLVEPNP_ITERATIVE), REPS)
    stats["OpenCV solvePnP"]["ms"].append(ms)
    stats["OpenCV solvePnP"]["deg"].append(angle_deg(cv2.Rodrigues(out[1])[0], p["R"]))

    cam = {"model": "PINHOLE", "width": p["width"], "height": p["height"],
           "params": [p["K"][0, 0], p["K"][1, 1], p["K"][0, 2], p["K"][1, 2]]}
    init = poselib.CameraPose()
    init.R = r0
    init.t = t0
    ms, (pose, info) = best_of(lambda: poselib.refine_absolute_pose(p["uv"], p["xyz"], init, cam, LSQ), REPS)
    # the call's own cost (arrays converted, one cost evaluation): zero iterations
    zero, (_, zinfo) = best_of(lambda: poselib.refine_absolute_pose(p["uv"], p["xyz"], init, cam,
                                                                      {**LSQ, "max_iterations": 0}), REPS)
    assert zinfo.get("iterations", 0) == 0, zinfo
    overheads.append(zero)
    stats["PoseLib refine"]["ms"].append(max(ms - zero, 0.0))
    stats["PoseLib refine"]["deg"].append(angle_deg(pose.R, p["R"]))
    stats["PoseLib refine"]["iters"].append(info.get("iterations", 0))

print(f"{a.problems} problems, {a.points} points, 1 px noise, start 10 deg / 10 % off")
print(f"{'method':<18} {'median ms':>10} {'p90 ms':>8} {'median err deg':>15} {'max err deg':>12} {'median iters':>13}")
for k, s in stats.items():
    it = f"{np.median(s['iters']):.0f}" if s["iters"] else "-"
    print(f"{k:<18} {np.median(s['ms']):>10.4f} {np.percentile(s['ms'], 90):>8.4f} {np.median(s['deg']):>15.5f} "
          f"{np.max(s['deg']):>12.5f} {it:>13}")

print(f"PoseLib's call overhead (zero iterations, taken off above): median {np.median(overheads) * 1e3:.1f} us")
print(f"waymark / PoseLib median time: {np.median(stats['waymark r_and_t']['ms']) / np.median(stats['PoseLib refine']['ms']):.2f}x")

if a.check:
    w, pl, cv = stats["waymark r_and_t"], stats["PoseLib refine"], stats["OpenCV solvePnP"]
    failures = []
    for f, name in [(np.median, "median"), (np.max, "largest")]:
        if abs(f(w["deg"]) - f(pl["deg"])) > 1e-6:
            failures.append(f"{name} error {f(w['deg']):.7f} deg against PoseLib's {f(pl['deg']):.7f}")
    if np.median(w["ms"]) > a.refine_ratio * np.median(pl["ms"]):
        failures.append(f"median time {np.median(w['ms']) * 1e3:.1f} us, over {a.refine_ratio}x PoseLib's "
                        f"{np.median(pl['ms']) * 1e3:.1f}")
    if np.median(w["ms"]) >= np.median(cv["ms"]):
        failures.append(f"median time {np.median(w['ms']) * 1e3:.1f} us, not below OpenCV's {np.median(cv['ms']) * 1e3:.1f}")
    for f in failures:
        print("CLAIM FAILED:", f)
    print(f"peer_timing: {4 - len(failures)} passed, {len(failures)} failed")
    sys.exit(1 if failures else 0)
