#!/usr/bin/env python3
"""Re-checks the mutants a cargo-mutants run missed against the tree as it is
now (after tests were added for them): applies each missed mutant's diff
from the run's output folder to FILE in TREE, runs the crate's unit tests
(and any test targets given), reverts, and prints caught or missed for each.
Run it on a copy of the tree: the file is mutated in place while it runs.

    python3 scripts/mutants_recheck.py MUTANTS_OUT TREE [--file src/estimators/verdict.rs] [--test verdicts ...]

MUTANTS_OUT is cargo-mutants' `mutants.out` folder (its outcomes.json and diffs).
"""
import argparse
import json
import subprocess

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("tree")
ap.add_argument("--file", default="src/estimators/verdict.rs")
ap.add_argument("--test", action="append", default=[], help="an integration test target to run too")
a = ap.parse_args()

outcomes = json.load(open(f"{a.out}/outcomes.json"))["outcomes"]
missed = [o for o in outcomes if o.get("summary") == "MissedMutant"]
target = f"{a.tree}/{a.file}"
caught = 0
for o in missed:
    name, diff = o["scenario"]["Mutant"]["name"], f"{a.out}/{o['diff_path']}"
    p = subprocess.run(["patch", "-s", target, diff], capture_output=True, text=True)
    if p.returncode != 0:
        print(name, "does not apply:", p.stdout.strip(), p.stderr.strip())
        continue
    try:
        args = ["cargo", "test", "--release", "--lib"] + [f"--test={t}" for t in a.test]
        t = subprocess.run(args, cwd=a.tree, capture_output=True, text=True, timeout=900)
        killed = t.returncode != 0
    except subprocess.TimeoutExpired:
        killed = True
    finally:
        subprocess.run(["patch", "-s", "-R", target, diff], check=True)
    caught += killed
    print(name, "caught" if killed else "missed", flush=True)
print(f"mutants_recheck: {caught} of {len(missed)} missed mutants now caught")
