#!/usr/bin/env python3
"""Flat memory: `waymark run` on synthetic hallways of 300 and 3000 frames
(observations only, `synth --no-frames`), two variants, results written;
the peak resident memory (max RSS, from the kernel's rusage of the child)
compared, and the same with a recording, and with sequential extension.

    python3 scripts/memory_bench.py [--frames 300,3000] [--check]

With --check it exits 1 when the results-only run's peak memory at the
largest frame count is above 1.3x that at the smallest (the README's
claim). With --images, also the run with a recording that holds every
frame's image (the observations of the runs above, each frame given one of
30 rendered hallway frames in turn, so that nothing is rendered 3000 times),
checked against 1.3x too: Rerun 0.36's sink holds what was logged until it
is written, and the recorder flushes every 8 MiB of images so that the
backlog stays bounded (unflushed, 3000 frames took 2.3x the memory of 300).
The recording's and the extension's ratios are printed, not
checked: below 2000 frames the recording carries Rerun's footer (an index
of every chunk, built in memory), and extension keeps every view of its
tracks (see the README's "Long runs"). Each figure is the least of two
runs. Standard library only.
"""
import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile

BIN = os.environ.get("WAYMARK_BIN", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "target", "release", "waymark"))

ap = argparse.ArgumentParser()
ap.add_argument("--frames", default="300,3000")
ap.add_argument("--variants", default="r_and_t,r_and_t_mod")
ap.add_argument("--check", action="store_true")
ap.add_argument("--images", action="store_true",
                help="also a recording with every frame's image (checked with --check)")
a = ap.parse_args()
counts = [int(x) for x in a.frames.split(",")]


def peak_mb(args, runs=2):
    """The child's max RSS in MB (os.wait4 gives each child's own rusage),
    the least of `runs` runs (threads and the allocator move it by a few MB)."""
    best = float("inf")
    for _ in range(runs):
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, status, ru = os.wait4(p.pid, 0)
        if status != 0:
            sys.exit(f"memory_bench: {' '.join(args)} failed ({status})")
        best = min(best, ru.ru_maxrss / 1024.0)
    return best


with tempfile.TemporaryDirectory() as tmp:
    rows = {}
    rendered = os.path.join(tmp, "rendered")
    if a.images:
        subprocess.run([BIN, "synth", "hallway", "--out", rendered, "--frames", "30"], check=True, capture_output=True)
    for n in counts:
        seq = os.path.join(tmp, f"h{n}")
        subprocess.run([BIN, "synth", "hallway", "--out", seq, "--frames", str(n), "--no-frames"], check=True,
                       capture_output=True)
        size = os.path.getsize(os.path.join(seq, "observations.csv")) / 1e6
        base = [BIN, "run", seq, "--variants", a.variants, "--results", os.path.join(tmp, f"r{n}")]
        rrd = os.path.join(tmp, f"r{n}.rrd")
        rows[n] = {
            "observations.csv MB": size,
            "results": peak_mb(base),
            "results + recording": peak_mb(base + ["--out", rrd]),
            "results + extension sequential:10": peak_mb(base + ["--extend", "sequential:10"]),
        }
        rows[n]["recording MB"] = os.path.getsize(rrd) / 1e6
        if a.images:
            # the same observations, each frame with one of 30 rendered frames
            # in turn (linked, not copied): every frame's image is logged
            seq_i = os.path.join(tmp, f"i{n}")
            shutil.copytree(seq, seq_i)
            frames = os.path.join(seq_i, "frames")
            os.makedirs(frames)
            for i in range(n):
                os.symlink(os.path.join(rendered, "frames", f"{i % 30:04d}.png"), os.path.join(frames, f"{i:06d}.png"))
            toml = os.path.join(seq_i, "sequence.toml")
            with open(toml) as f:
                text = f.read()
            with open(toml, "w") as f:
                f.write(text.replace("\n[", '\nframes = "frames"\n\n[', 1))
            rrd_i = os.path.join(tmp, f"i{n}.rrd")
            run_i = [BIN, "run", seq_i, "--variants", a.variants, "--results", os.path.join(tmp, f"ri{n}")]
            rows[n]["results + recording with images"] = peak_mb(run_i + ["--out", rrd_i])
    keys = list(rows[counts[0]].keys())
    print("| run | " + " | ".join(f"{n} frames" for n in counts) + f" | {counts[-1]} / {counts[0]} |")
    print("| --- |" + " --- |" * (len(counts) + 1))
    for k in keys:
        vals = [rows[n][k] for n in counts]
        unit = "" if "MB" in k else " MB"
        print(f"| {k} | " + " | ".join(f"{v:.1f}{unit}" for v in vals) + f" | {vals[-1] / vals[0]:.2f}x |")
    if a.check:
        checked = ["results"] + (["results + recording with images"] if a.images else [])
        ratios = {k: rows[counts[-1]][k] / rows[counts[0]][k] for k in checked}
        bad = any(r > 1.3 for r in ratios.values())
        said = ", ".join(f"{k} peak ratio {r:.2f}" for k, r in ratios.items())
        print("memory_bench: " + ("CLAIM FAILED" if bad else "claims hold") + f" ({said}, bound 1.3)")
        sys.exit(1 if bad else 0)
