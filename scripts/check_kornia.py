#!/usr/bin/env python3
"""Cross-check waymark's projection and point pose against kornia and OpenCV
on the same random problems; exits non-zero when they disagree.

    target/venv/bin/python scripts/check_kornia.py [--problems 50] [--seed 1]

Tolerances, and why:
- projection: the three agree to 1e-6 px (float64 arithmetic, same pinhole).
- pose, exact data: waymark (no initial estimate: rotation sampling, then
  r_and_t), OpenCV's solvePnP (EPnP + LM) and kornia's solve_pnp_dlt (linear
  DLT, in float64) all recover the truth to 1e-6 deg (measured: about 1e-13).
- pose, 0.5 px noise: waymark and OpenCV minimize the same reprojection
  error, so they agree to 1e-3 deg and 1e-4 of the scene distance; the DLT
  minimizes an algebraic error, so it only agrees within 1 deg and 2 %.
- lens models (`waymark project` with a `lens`): every model of the
  sequence format against OpenCV (cv2.projectPoints with the coefficients,
  cv2.fisheye.projectPoints for the fisheye) to 1e-6 px over the whole
  image, and the undistortion against cv2.undistortPointsIter /
  cv2.fisheye.undistortPoints run to convergence, to 1e-6 px.
- two-view triangulation (`waymark triangulate`, section 4.3) against
  OpenCV's triangulatePoints and kornia's triangulate_points: 1e-6 of the
  depth on exact data, 2e-3 with 0.5 px noise (DLT against the image-space
  least squares).
"""
import argparse
import sys

import cv2
import numpy as np
import torch
import kornia.geometry as kg
from kornia.geometry.camera.perspective import project_points

from common import angle_deg, camera_json, mat_to_quat, pose_payload, quat_to_mat, random_problem, waymark

ap = argparse.ArgumentParser()
ap.add_argument("--problems", type=int, default=50)
ap.add_argument("--seed", type=int, default=1)
a = ap.parse_args()
rng = np.random.default_rng(a.seed)
failures = []
checks = 0


def check(name, value, tol):
    global checks
    checks += 1
    if not (value <= tol):
        failures.append(f"{name}: {value:.3g} > {tol:g}")
    return value


# 1. projection
worst = 0.0
for i in range(a.problems):
    p = random_problem(rng, 20, 0.0)
    payload = {"camera": camera_json(p), "pose": {"q": list(mat_to_quat(p["R"])), "t": list(p["t"])},
               "points": [list(x) for x in p["xyz"]]}
    ours = np.array(waymark(["project"], payload)["uv"], dtype=float)
    pc = (p["R"] @ p["xyz"].T).T + p["t"]
    kor = project_points(torch.from_numpy(pc), torch.from_numpy(p["K"])[None]).numpy()
    ocv, _ = cv2.projectPoints(p["xyz"], cv2.Rodrigues(p["R"])[0], p["t"], p["K"], None)
    worst = max(worst, np.abs(ours - kor).max(), np.abs(ours - ocv.reshape(-1, 2)).max())
check("projection, waymark vs kornia/OpenCV (px)", worst, 1e-6)
print(f"projection: {a.problems} problems x 20 points, largest difference {worst:.2e} px")

# 1b. lens models against OpenCV, over the whole image (a 60-degree field)
LENSES = {
    "simple_radial": {"k1": -0.25},
    "radial": {"k1": -0.25, "k2": 0.08},
    "opencv": {"k1": -0.25, "k2": 0.08, "p1": 0.001, "p2": -0.0005},
    "full_opencv": {"k1": -0.2, "k2": 0.05, "p1": 0.001, "p2": -0.0005, "k3": 0.01, "k4": 0.1, "k5": 0.01, "k6": 0.001},
    "opencv_fisheye": {"k1": 0.05, "k2": -0.01, "k3": 0.002, "k4": -0.0003},
}
W, H, F = 640, 480, 554.0
K = np.array([[F, 0, 319.5], [0, F, 239.5], [0, 0, 1.0]])
cam = {"width": W, "height": H, "fx": F, "fy": F, "cx": 319.5, "cy": 239.5}
gu, gv = np.meshgrid(np.linspace(0, W - 1, 17), np.linspace(0, H - 1, 13))
grid = np.column_stack([gu.ravel(), gv.ravel()])
# points whose undistorted pixels cover the image (the pinhole image, 4 units away)
xyz = np.column_stack([(grid - K[:2, 2]) / F * 4.0, np.full(len(grid), 4.0)])
crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
for model, coef in LENSES.items():
    payload = {"camera": cam, "pose": {"q": [1, 0, 0, 0], "t": [0, 0, 0]}, "points": xyz.tolist(),
               "lens": {"model": model, **coef}, "undistort": grid.tolist()}
    out = waymark(["project"], payload)
    ours = np.array(out["uv"], dtype=float)
    und = np.array([u if u is not None else [np.nan, np.nan] for u in out["undistorted"]], dtype=float)
    if model == "opencv_fisheye":
        d = np.array([coef[k] for k in ["k1", "k2", "k3", "k4"]])
        ocv, _ = cv2.fisheye.projectPoints(xyz.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, d)
        ocv_und = cv2.fisheye.undistortPoints(grid.reshape(-1, 1, 2), K, d, P=K, criteria=crit)
    else:
        d = np.array([coef.get(k, 0.0) for k in ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]])
        ocv, _ = cv2.projectPoints(xyz, np.zeros(3), np.zeros(3), K, d)
        ocv_und = cv2.undistortPointsIter(grid.reshape(-1, 1, 2), K, d, None, K, crit)
    dist_err = np.abs(ours - ocv.reshape(-1, 2)).max()
    und_err = np.nanmax(np.abs(und - ocv_und.reshape(-1, 2))) if np.isfinite(und).all() else np.inf
    check(f"{model}: distortion vs OpenCV (px)", dist_err, 1e-6)
    check(f"{model}: undistortion vs OpenCV (px)", und_err, 1e-6)
    print(f"lens {model}: {len(grid)} pixels over the image, distortion {dist_err:.1e} px, undistortion {und_err:.1e} px from OpenCV")


def solve_all(problems):
    res = waymark(["pose", "--variant", "r_and_t"], pose_payload(problems))["results"]
    rows = []
    for p, r in zip(problems, res):
        # a pose, ok or suspect (a 99.9 % test fails 0.1 % of correct fits)
        if r["status"].startswith("failed"):
            check(f"waymark solved the problem ({r['status']})", 1, 0)
            continue
        rw = quat_to_mat(np.array(r["q"]))
        cw = np.array(r["center"])
        ok, rvec, tvec = cv2.solvePnP(p["xyz"], p["uv"], p["K"], None, flags=cv2.SOLVEPNP_EPNP)
        ok, rvec, tvec = cv2.solvePnP(p["xyz"], p["uv"], p["K"], None, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE)
        ro = cv2.Rodrigues(rvec)[0]
        co = -ro.T @ tvec.ravel()
        rt = kg.solve_pnp_dlt(torch.from_numpy(p["xyz"])[None], torch.from_numpy(p["uv"])[None],
                              torch.from_numpy(p["K"])[None])[0].numpy()
        rk, ck = rt[:, :3], -rt[:, :3].T @ rt[:, 3]
        dist = np.mean(np.linalg.norm(p["xyz"] - p["C"], axis=1))
        rows.append({
            "ours_truth_deg": angle_deg(rw, p["R"]), "ocv_truth_deg": angle_deg(ro, p["R"]), "dlt_truth_deg": angle_deg(rk, p["R"]),
            "ours_ocv_deg": angle_deg(rw, ro), "ours_ocv_c": np.linalg.norm(cw - co) / dist,
            "ours_dlt_deg": angle_deg(rw, rk), "ours_dlt_c": np.linalg.norm(cw - ck) / dist,
        })
    return rows


exact = solve_all([random_problem(rng, 20, 0.0) for _ in range(a.problems)])
mx = lambda rows, k: max(r[k] for r in rows)
check("exact: waymark vs truth (deg)", mx(exact, "ours_truth_deg"), 1e-6)
check("exact: OpenCV vs truth (deg)", mx(exact, "ocv_truth_deg"), 1e-6)
check("exact: kornia DLT vs truth (deg)", mx(exact, "dlt_truth_deg"), 1e-6)
print(f"exact data: largest rotation error waymark {mx(exact, 'ours_truth_deg'):.1e}, OpenCV "
      f"{mx(exact, 'ocv_truth_deg'):.1e}, kornia DLT {mx(exact, 'dlt_truth_deg'):.1e} deg")

noisy = solve_all([random_problem(rng, 20, 0.5) for _ in range(a.problems)])
check("0.5 px: waymark vs OpenCV (deg)", mx(noisy, "ours_ocv_deg"), 1e-3)
check("0.5 px: waymark vs OpenCV (center / distance)", mx(noisy, "ours_ocv_c"), 1e-4)
check("0.5 px: waymark vs kornia DLT (deg)", mx(noisy, "ours_dlt_deg"), 1.0)
check("0.5 px: waymark vs kornia DLT (center / distance)", mx(noisy, "ours_dlt_c"), 0.02)
med = lambda rows, k: float(np.median([r[k] for r in rows]))
print(f"0.5 px noise: waymark-OpenCV largest {mx(noisy, 'ours_ocv_deg'):.1e} deg, {mx(noisy, 'ours_ocv_c'):.1e} of distance; "
      f"waymark-DLT largest {mx(noisy, 'ours_dlt_deg'):.3f} deg, {mx(noisy, 'ours_dlt_c'):.4f}; "
      f"median error vs truth: waymark {med(noisy, 'ours_truth_deg'):.4f}, OpenCV {med(noisy, 'ocv_truth_deg'):.4f}, "
      f"DLT {med(noisy, 'dlt_truth_deg'):.4f} deg")
# 3. two-view triangulation (section 4.3) against kornia and OpenCV
import kornia.geometry.epipolar as ke


def two_views(p, noise):
    """The problem's camera and a second one moved sideways; the points' pixels in both."""
    r2 = p["R"] @ cv2.Rodrigues(np.array([0.0, 0.15, 0.0]))[0]
    c2 = p["C"] + np.array([1.5, 0.2, 0.0])
    t2 = -r2 @ c2
    out = []
    for r, t in [(p["R"], p["t"]), (r2, t2)]:
        pc = (r @ p["xyz"].T).T + t
        uv = (p["K"] @ pc.T).T
        uv = uv[:, :2] / uv[:, 2:] + rng.normal(size=(len(pc), 2)) * noise
        out.append((r, t, uv))
    return out


for noise, tol_cv, tol_k in [(0.0, 1e-6, 1e-6), (0.5, 2e-3, 2e-3)]:
    worst_cv = worst_k = 0.0
    for i in range(10):
        p = random_problem(rng, 10, 0.0)
        (r1, t1, uv1), (r2, t2, uv2) = two_views(p, noise)
        P1, P2 = p["K"] @ np.c_[r1, t1], p["K"] @ np.c_[r2, t2]
        X = cv2.triangulatePoints(P1, P2, uv1.T, uv2.T)
        X = (X[:3] / X[3]).T
        Xk = ke.triangulate_points(torch.from_numpy(P1)[None], torch.from_numpy(P2)[None],
                                   torch.from_numpy(uv1)[None], torch.from_numpy(uv2)[None])[0].numpy()
        for j in range(len(uv1)):
            views = [{"camera": camera_json(p), "pose": {"q": list(mat_to_quat(r)), "t": list(t)}, "uv": list(uv[j])}
                     for r, t, uv in [(r1, t1, uv1), (r2, t2, uv2)]]
            ours = np.array(waymark(["triangulate"], {"views": views})["xyz"])
            depth = np.linalg.norm(p["xyz"][j] - p["C"])
            worst_cv = max(worst_cv, np.linalg.norm(ours - X[j]) / depth)
            worst_k = max(worst_k, np.linalg.norm(ours - Xk[j]) / depth)
    # exact data: all three recover the point; with 0.5 px noise waymark's
    # reprojection-error minimum and the DLTs' algebraic one differ, two
    # views apart by about 1.5 units at 4-12 deep: measured 2e-4 of the
    # depth, held to 2e-3
    check(f"triangulation, {noise} px: waymark vs OpenCV (of depth)", worst_cv, tol_cv)
    check(f"triangulation, {noise} px: waymark vs kornia (of depth)", worst_k, tol_k)
    print(f"triangulation, {noise} px noise: largest difference from OpenCV {worst_cv:.1e}, from kornia {worst_k:.1e} of the depth")

if failures:
    print("DISAGREEMENT:\n  " + "\n  ".join(failures))
print(f"check_kornia: {checks - len(failures)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
