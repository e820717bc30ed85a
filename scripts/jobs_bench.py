#!/usr/bin/env python3
"""--jobs: four variants on a synthetic hallway with --jobs 1 and with the
default (all cores), three runs each, the median wall times compared and
the poses checked identical (time_ms aside).

    python3 scripts/jobs_bench.py [--frames 1000] [--check]

With --check it exits 1 when the default's wall time is above 0.65x that of
--jobs 1 (on two cores or more) or the poses differ. Standard library only.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

BIN = os.environ.get("WAYMARK_BIN", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "target", "release", "waymark"))

ap = argparse.ArgumentParser()
ap.add_argument("--frames", type=int, default=1000)
ap.add_argument("--variants", default="r_and_t_mod,msac_mod,med_r_and_t_mod,tukey_mod")
ap.add_argument("--check", action="store_true")
a = ap.parse_args()

with tempfile.TemporaryDirectory() as tmp:
    seq = os.path.join(tmp, "hallway")
    subprocess.run([BIN, "synth", "hallway", "--out", seq, "--frames", str(a.frames)], check=True, capture_output=True)
    times, poses = {}, {}
    for jobs in ["1", "0"] * 3:
        res = os.path.join(tmp, f"res{jobs}")
        t = time.perf_counter()
        subprocess.run([BIN, "run", seq, "--variants", a.variants, "--jobs", jobs, "--results", res], check=True,
                       capture_output=True)
        times.setdefault(jobs, []).append(time.perf_counter() - t)
        p = json.load(open(os.path.join(res, "poses.json")))
        for r in p:
            r.pop("time_ms", None)
        poses[jobs] = p
    t1, t0 = statistics.median(times["1"]), statistics.median(times["0"])
    same = poses["1"] == poses["0"]
    cores = os.cpu_count() or 1
    print(f"{a.frames} frames, {a.variants}: --jobs 1 {t1:.2f} s, default ({cores} cores) {t0:.2f} s, "
          f"ratio {t0 / t1:.2f}; poses {'identical' if same else 'DIFFER'}")
    if a.check:
        bad = not same or (cores >= 2 and t0 > 0.65 * t1)
        print("jobs_bench: " + ("CLAIM FAILED" if bad else "claims hold"))
        sys.exit(1 if bad else 0)
