"""Sweep throughput: points per second of a 40-point ``fixed``-method sweep (lam x m on the paper
case, trapezoid profile, metrics over the trip + 7 s) with 1 and 2 local worker processes.

Usage: python scripts/bench_sweep.py [--workers 1 2] [--lam 0,0.25,0.5,0.75,1] [--m 1500:2500:8]
                                     [--set n=10 ...] [--json FILE] [--keep DIR]
The sweep files of every worker count must hold the same metrics, point by point, or the script
refuses to report; ``--keep DIR`` keeps them (``s_w1.csv``, ``s_w2.csv``, ...).
Each run starts cold (fresh worker processes, each building the model once), as a user's sweep does;
the in-process run (1 worker) also builds its model inside the timed region. Prints a markdown table.
"""

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from hoist_ocp.sweeps import METRIC_NAMES, SweepSpec, parse_vary, read_sweep

# 1 worker runs in this process: measure it in a fresh interpreter too, so no model is cached yet
CHILD = r"""
import json, sys, time
from hoist_ocp.sweeps import SweepSpec, parse_vary, sweep
args = json.loads(sys.argv[1])
spec = SweepSpec(axes=tuple(parse_vary(v) for v in args["vary"]), overrides=tuple(args["set"]))
t0 = time.perf_counter()
res = sweep(spec, args["out"], workers=args["workers"])
print(json.dumps({"wall": time.perf_counter() - t0, "ok": sum(r["status"] == "ok" for r in res.rows),
                  "points": len(res.rows), "point_time": sum(r["wall_time"] for r in res.rows)}))
"""


def run(vary, overrides, workers, out):
    import subprocess

    payload = json.dumps({"vary": vary, "set": overrides, "workers": workers, "out": str(out)})
    proc = subprocess.run([sys.executable, "-c", CHILD, payload], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def same_metrics(files):
    """Raise SystemExit unless every file holds the same metrics for every point."""
    tables = [[{m: r[m] for m in METRIC_NAMES} for r in read_sweep(f)] for f in files]
    for f, table in zip(files[1:], tables[1:]):
        if table != tables[0]:
            raise SystemExit(f"{f} holds other metrics than {files[0]}: the workers disagree")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--lam", default="0,0.25,0.5,0.75,1")
    ap.add_argument("--m", default="1500:2500:8")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="fixed model overrides")
    ap.add_argument("--json", default=None)
    ap.add_argument("--keep", type=Path, default=None, help="keep the sweep files in this directory")
    args = ap.parse_args()
    vary = [f"lam={args.lam}", f"m={args.m}"]
    overrides = [tuple(s.split("=", 1)) for s in args.set]
    spec = SweepSpec(axes=tuple(parse_vary(v) for v in vary), overrides=tuple(overrides))  # validates early
    n_points = len(spec.points())
    rows = []
    keep = args.keep or Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    keep.mkdir(exist_ok=True)
    files = [keep / f"s_w{w}.csv" for w in args.workers]
    for w, out in zip(args.workers, files):
        out.unlink(missing_ok=True)
        r = run(vary, overrides, w, out)
        if r["ok"] != n_points:
            raise SystemExit(f"{n_points - r['ok']} of {n_points} points failed with {w} worker(s)")
        rows.append({"workers": w, "points": r["points"], "wall_time": r["wall"],
                     "points_per_s": r["points"] / r["wall"], "mean_point_time": r["point_time"] / r["points"]})
    same_metrics(files)
    base = rows[0]["points_per_s"]
    for r in rows:
        r["speedup"] = r["points_per_s"] / base
        r["efficiency"] = r["speedup"] / r["workers"] * rows[0]["workers"]
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    print(f"Sweep of {n_points} points ({' x '.join(vary)}; {', '.join('='.join(o) for o in overrides) or 'paper model'}),"
          f" fixed method, trapezoid; {machine}\n")
    print("| workers | points | wall time (s) | points/s | mean time per point (s) | speed-up | efficiency |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['workers']} | {r['points']} | {r['wall_time']:.1f} | {r['points_per_s']:.3f} | "
              f"{r['mean_point_time']:.2f} | {r['speedup']:.2f}x | {100 * r['efficiency']:.0f} % |")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine, "rows": rows,
                                               "measured": time.strftime("%Y-%m-%d")}, indent=2))


if __name__ == "__main__":
    main()
