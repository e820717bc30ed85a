"""Shared helpers for the cross-check and timing scripts: random point-pose
problems in waymark's conventions (world to camera p_c = R p + t, pixels from
the top-left corner) and a runner for the waymark binary."""
import json
import os
import subprocess
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("WAYMARK_BIN", os.path.join(ROOT, "target", "release", "waymark"))


def rot_exp(w):
    """Rodrigues: rotation vector to 3x3 matrix."""
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def mat_to_quat(r):
    """3x3 rotation to (w, x, y, z)."""
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def quat_to_mat(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def angle_deg(ra, rb):
    """Angle of ra rb^T in degrees, by atan2 (arccos of the trace loses
    precision near 0: about 1e-6 deg in float64)."""
    d = ra @ rb.T
    s = np.linalg.norm([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / 2
    return np.degrees(np.arctan2(s, (np.trace(d) - 1) / 2))


def random_problem(rng, n_points, sigma, width=640, height=480, f=600.0):
    """Points 4-12 units in front of a randomly posed camera, seen with
    Gaussian noise of `sigma` px. Returns a dict with everything."""
    k = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    r = rot_exp(rng.normal(size=3) * 0.5)
    c = rng.normal(size=3) * 2.0
    t = -r @ c
    uv_true = np.column_stack([rng.uniform(20, width - 20, n_points), rng.uniform(20, height - 20, n_points)])
    z = rng.uniform(4, 12, n_points)
    rays = (np.linalg.inv(k) @ np.column_stack([uv_true, np.ones(n_points)]).T).T
    pc = rays * z[:, None]
    xyz = (r.T @ (pc - t).T).T
    uv = uv_true + rng.normal(size=uv_true.shape) * sigma
    return {"K": k, "R": r, "t": t, "C": c, "xyz": xyz, "uv": uv, "width": width, "height": height, "sigma": sigma}


def camera_json(p):
    k = p["K"]
    return {"width": p["width"], "height": p["height"], "fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}


def offset_start(p, deg, frac, rng):
    """The true pose turned `deg` degrees about a random axis and its center
    moved by `frac` of the mean point distance."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    r0 = p["R"] @ rot_exp(axis * np.radians(deg))
    d = rng.normal(size=3)
    dist = np.mean(np.linalg.norm(p["xyz"] - p["C"], axis=1))
    c0 = p["C"] + d / np.linalg.norm(d) * frac * dist
    return r0, -r0 @ c0


def waymark(args, payload):
    """Runs `waymark ARGS FILE` on a JSON payload and returns its parsed stdout."""
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(payload, f)
        path = f.name
    try:
        out = subprocess.run([BIN] + args + [path], capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(f"waymark {' '.join(args)} failed ({out.returncode}): {out.stderr.strip()}\n"
                               f"payload: {json.dumps(payload)[:2000]}")
        return json.loads(out.stdout)
    finally:
        os.unlink(path)


def pose_payload(problems, starts=None):
    items = []
    for i, p in enumerate(problems):
        item = {
            "camera": camera_json(p),
            "points": [{"xyz": list(x), "uv": list(u)} for x, u in zip(p["xyz"], p["uv"])],
            "pixel_sigma": max(p["sigma"], 1e-3),
        }
        if starts is not None:
            r0, t0 = starts[i]
            item["initial"] = {"q": list(mat_to_quat(r0)), "t": list(t0)}
        items.append(item)
    return {"problems": items}


def sequence_cameras(seq):
    """A sequence folder's intrinsics: (sequence.toml's camera table, {frame: K}
    from cameras.csv, the default K), each K 3x3 with its skew."""
    import csv
    import tomllib
    cam = tomllib.load(open(os.path.join(seq, "sequence.toml"), "rb"))["camera"]

    def k_of(row):
        return np.array([[float(row["fx"]), float(row.get("skew") or 0), float(row["cx"])],
                         [0, float(row["fy"]), float(row["cy"])], [0, 0, 1.0]])

    per_frame = {}
    if os.path.exists(os.path.join(seq, "cameras.csv")):
        for r in csv.DictReader(open(os.path.join(seq, "cameras.csv"))):
            per_frame[int(r["frame"])] = k_of(r)
    if "fx" not in cam:
        cam["fx"] = cam["width"] / 2 / np.tan(np.radians(cam["fov_x_deg"]) / 2)
        cam["fy"] = cam["height"] / 2 / np.tan(np.radians(cam["fov_y_deg"]) / 2)
    default = k_of({"fx": cam["fx"], "fy": cam["fy"], "cx": cam.get("cx", cam["width"] / 2),
                    "cy": cam.get("cy", cam["height"] / 2), "skew": cam.get("skew", 0)})
    return cam, per_frame, default
