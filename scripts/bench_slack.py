"""Tension-only rope benchmark: the paper case (trapezoid, 50 s) with ``rope = "tension_only"``.

Usage: python scripts/bench_slack.py [--modes 10 20] [--methods fixed idas] [--basis elements] [--dt S] [--t-end 50]

Per (elements n, method): the simulation's wall time (model build and compilation apart, their own
column), the steps, and the rope's answers — the snap force, when, the slack intervals and the longest
slack length (:func:`hoist_ocp.analysis.rope_design`). Prints a markdown table (target: <= 30 s for the
paper case on two cores).
"""

import argparse
import time
import warnings

import hoist_ocp as ho
from hoist_ocp.analysis import rope_design


def run(n, method, t_end, basis, dt):
    p = ho.load_model("paper", rope="tension_only", basis=basis, n=n, t_end=t_end)
    prof = ho.trapezoid_profile(p)
    options = {"dt": dt} if dt is not None and method == "fixed" else {}
    started = time.perf_counter()
    ho.simulate(p, prof, t_end=0.05, method=method)  # builds (and compiles) the model once
    build = time.perf_counter() - started
    res = ho.simulate(p, prof, method=method, **options)
    design = rope_design(res)
    steps = res.stats.get("steps", res.stats.get("nsteps"))
    return {"n": n, "method": method, "dt": res.stats.get("dt_max", float("nan")), "build": build, "wall": res.stats["wall_time"], "steps": steps,
            "snap": design["snap_force"], "snap_t": design["snap_force_t"], "intervals": len(design["slack_intervals"]),
            "first": design["slack_intervals"][0]["start"] if design["slack_intervals"] else float("nan"),
            "last": design["slack_intervals"][-1]["end"] if design["slack_intervals"] else float("nan"),
            "length": design["max_slack_length"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--methods", nargs="+", default=["fixed", "idas"])
    ap.add_argument("--basis", default="elements", choices=["elements", "enriched", "paper"])
    ap.add_argument("--dt", type=float, default=None, help="the fixed path's step (s; default its own)")
    ap.add_argument("--t-end", type=float, default=50.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(f"| n ({args.basis}) | method | step (ms) | build (s) | simulate (s) | steps | snap force (kN) | at (s) | slack intervals | "
          "slack from - to (s) | longest slack (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.modes:
        for method in args.methods:
            r = run(n, method, args.t_end, args.basis, args.dt)
            print(f"| {r['n']} | {r['method']} | {1e3 * r['dt']:.3g} | {r['build']:.1f} | {r['wall']:.1f} | {r['steps']} | {r['snap'] / 1e3:.2f} | "
                  f"{r['snap_t']:.2f} | {r['intervals']} | {r['first']:.2f} - {r['last']:.2f} | {r['length']:.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
