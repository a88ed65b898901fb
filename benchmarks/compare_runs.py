"""Whether two ``cstrctl run`` output folders hold the same results: summary.json and PNGs.

A change for speed must leave every number of ``summary.json`` as it was, except the
timings (keys named in :data:`TIMING_KEYS`, and ``metadata.git_commit``), and should leave
the report's figures as they were. Prints the values that differ (timings counted apart)
and, per PNG file of both folders, whether its pixels are identical (else how many
pixels differ). Exits with 1 when a non-timing value differs.

Run from the repository root, e.g. after ``bench_run.py --out`` before and after::

    python benchmarks/compare_runs.py /tmp/before/full /tmp/after/full
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import sys

import numpy as np

#: Keys whose values are times measured on the machine (they differ from run to run).
TIMING_KEYS = ("fit_time", "solve_ms_median", "solve_ms_p95", "timings_s", "git_commit")


def differences(a, b, path=""):
    """The (path, a, b) of every leaf where the JSON values `a` and `b` differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += (differences(a[key], b[key], f"{path}/{key}") if key in a and key in b
                    else [(f"{path}/{key}", a.get(key), b.get(key))])
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in differences(x, y, f"{path}[{i}]")]
    both_nan = all(isinstance(v, float) and math.isnan(v) for v in (a, b))
    return [] if a == b or both_nan else [(path, a, b)]


def is_timing(path):
    return any(part in TIMING_KEYS for part in path.split("/"))


def compare_pngs(folder_a, folder_b):
    """Per PNG file present in both folders: the number of differing pixels (-1: sizes)."""
    import matplotlib.pyplot as plt

    out = {}
    for path in sorted(glob.glob(os.path.join(folder_a, "*.png"))):
        other = os.path.join(folder_b, os.path.basename(path))
        if os.path.exists(other):
            x, y = plt.imread(path), plt.imread(other)
            out[os.path.basename(path)] = (int(np.any(x != y, axis=-1).sum())
                                           if x.shape == y.shape else -1)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    args = parser.parse_args(argv)
    summaries = []
    for folder in (args.before, args.after):
        with open(os.path.join(folder, "summary.json"), encoding="utf-8") as f:
            summaries.append(json.load(f))
    found = differences(*summaries)
    other = [d for d in found if not is_timing(d[0])]
    print(f"summary.json: {len(found) - len(other)} timing values differ, "
          f"{len(other)} other values differ")
    for path, a, b in other:
        print(f"  {path}: {a!r} != {b!r}")
    pixels = compare_pngs(args.before, args.after)
    same = [name for name, n in pixels.items() if n == 0]
    print(f"PNG files: {len(same)} of {len(pixels)} identical pixel for pixel")
    for name, n in pixels.items():
        if n:
            print(f"  {name}: " + ("other size" if n < 0 else f"{n} pixels differ"))
    return 1 if other else 0


if __name__ == "__main__":
    sys.exit(main())
