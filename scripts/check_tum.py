#!/usr/bin/env python3
"""The results' TUM trajectories read by evo (when it is installed; evo is
not a dependency): `waymark run` on the shipped hallway, then evo's reader
on `trajectory_ground_truth.tum` and `trajectory_r_and_t_mod.tum`, and its
absolute pose error, which must be the summary's center error (to 1e-9).

    target/venv/bin/python scripts/check_tum.py
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

from common import BIN

try:
    from evo.core import metrics, sync
    from evo.tools import file_interface
except ImportError:
    print("check_tum: evo is not installed (pip install evo): skipped")
    sys.exit(0)

seq = os.path.join(os.path.dirname(__file__), "..", "sequences", "hallway")
with tempfile.TemporaryDirectory() as tmp:
    subprocess.run([BIN, "run", seq, "--variants", "r_and_t_mod", "--results", tmp], check=True, capture_output=True)
    ref = file_interface.read_tum_trajectory_file(os.path.join(tmp, "trajectory_ground_truth.tum"))
    est = file_interface.read_tum_trajectory_file(os.path.join(tmp, "trajectory_r_and_t_mod.tum"))
    ref, est = sync.associate_trajectories(ref, est)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    poses = json.load(open(os.path.join(tmp, "poses.json")))
    ours = []
    for p, e in zip(sorted(poses, key=lambda p: p["frame"]), ape.error):
        ours.append(abs(e - np.linalg.norm(np.array(p["center"]) - ref.positions_xyz[p["frame"]])))
    worst = max(ours)
    ok = len(ape.error) == 10 and worst < 1e-9
    print(f"check_tum: evo read {ref.num_poses} reference and {est.num_poses} estimated poses; "
          f"APE translation max {ape.get_statistic(metrics.StatisticsType.max):.4f}, agrees with poses.json to {worst:.1e}")
    print(f"check_tum: {1 if ok else 0} passed, {0 if ok else 1} failed")
    sys.exit(0 if ok else 1)
