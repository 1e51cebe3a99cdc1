"""Robust planner benchmark: one profile for the first 1, 3, ... scenarios of a set, its solve time, and
its verified metrics in every scenario of the set, in combinations between and beyond them, and over a
band of excitation frequencies.

Usage: python scripts/bench_robust.py [--duration 47] [--scenarios paper_scenarios] [--counts 1,3,7] [--full-space]
                                      [--line-search filter|cg-penalty] [--robust worst|mean] [--intervals 225]
                                      [--start nominal|scurve]
                                      [--save-profiles DIR]
       python scripts/bench_robust.py --evaluate PROFILE.csv [PROFILE.csv ...]   (no solve: judge given profiles)
Prints a table: per profile the solver's iterations and times (when solved), the worst case over the set
and over the combinations (each metric in % of that scenario's own trapezoid, converged default model),
its design-point worst, and the band rms of the residual bounce relative to the trapezoid's.
"""

import argparse
import os
import platform

import numpy as np

import hoist_ocp as ho
from hoist_ocp.planning import evaluate_profile, optimize_robust, write_profile_csv
from hoist_ocp.scenarios import load_scenarios, make_scenario, parse_scenario

#: Scenario combinations not in the default set: inside its ranges, and at its corners.
COMBINATIONS = ("lam=0.4,e_omega=12.88", "lam=0.75,m=2500,e_omega=12.25", "lam=0.3,m=1750,e_omega=13.2",
                "m=1500,e_omega=11.31", "m=3000,e_omega=13.82", "lam=0.25,m=3000,e_omega=11.31",
                "lam=1,m=1500,e_omega=13.82")
#: The excitation band of the default set: 17 frequencies from 1.8 to 2.2 Hz.
BAND_HZ = np.linspace(1.8, 2.2, 17)


def band_rms(p, profile, metric="residual_u1"):
    """rms over :data:`BAND_HZ` of ``metric`` of the profile, over the trapezoid's rms (and the S-curve's)."""
    band = [make_scenario({"e_omega": 2 * np.pi * f}, f"{f:.3f} Hz") for f in BAND_HZ]
    ev = evaluate_profile(p, profile, band, workers=2)
    rms = {label: np.sqrt(np.mean([ev.metrics[s.name][label][metric] ** 2 for s in band]))
           for label in ("profile", "trapezoid", "scurve")}
    return rms["profile"] / rms["trapezoid"], rms["scurve"] / rms["trapezoid"]


def judge(p, profile, every, combos):
    """(worst over the set, worst over the combinations, design-point worst %, band rms ratios)."""
    on_set = evaluate_profile(p, profile, every, workers=2)
    beyond = evaluate_profile(p, profile, combos, workers=2)
    design = max(on_set.percent(every[0].name, "profile", m) for m in on_set.target_metrics(every[0]))
    return on_set.worst_target(), beyond.worst_target(), design, band_rms(p, profile)


def row(label, solve, judged):
    (w_set, w_beyond, design, (band, band_s)) = judged
    return (f"| {label} | {solve} | {w_set[0]:.1f} % ({w_set[1]}, {w_set[2]}) | {w_beyond[0]:.1f} % ({w_beyond[1]}, "
            f"{w_beyond[2]}) | {design:.1f} % | {band:.2f} (S-curve {band_s:.2f}) |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=47.0)
    ap.add_argument("--scenarios", default="paper_scenarios")
    ap.add_argument("--counts", default="1,3,7", help="solve with the first k scenarios, for each k")
    ap.add_argument("--robust", choices=("worst", "mean"), default="worst")
    ap.add_argument("--intervals", type=int, default=ho.planning.OcpOptions.intervals)
    ap.add_argument("--save-profiles", default=None, help="directory for the optimized profiles (.csv)")
    ap.add_argument("--full-space", action="store_true", help="IPOPT on the full NLP, not the condensed one")
    ap.add_argument("--span", type=int, default=None,
                    help="trip intervals per condensed block (default: the planner's, 3 for several scenarios)")
    ap.add_argument("--line-search", choices=ho.planning.LINE_SEARCHES, default=None,
                    help="IPOPT's line search (default: cg-penalty under a turning sheave, else filter)")
    ap.add_argument("--start", choices=ho.planning.ROBUST_STARTS, default=None,
                    help="the robust NLP's start (default: scurve)")
    ap.add_argument("--evaluate", nargs="+", default=None, metavar="PROFILE.csv", help="judge these, solve nothing")
    args = ap.parse_args()
    p = ho.load_model("paper")
    every = load_scenarios(args.scenarios)
    combos = [parse_scenario(c) for c in COMBINATIONS]
    print(f"{platform.machine()}, Python {platform.python_version()}, {os.cpu_count()} cores; verified on the "
          f"{p.basis} model, n = {p.n}; set {args.scenarios}\n")
    print("| profile | iterations (inertia corrections), build + solve (s) [the nominal start's] | worst over the set | worst over the combinations | "
          "design point | band rms of residual_u1 / trapezoid |")
    print("|---|---|---|---|---|---|")
    if args.evaluate:
        for path in args.evaluate:
            print(row(os.path.basename(path), "—", judge(p, ho.profile_from_csv(path, p), every, combos)), flush=True)
        return
    for k in (int(c) for c in args.counts.split(",")):
        sol = optimize_robust(p, every[:k], args.duration, robust=args.robust, intervals=args.intervals,
                              condensed=False if args.full_space else None, span=args.span, line_search=args.line_search,
                              warm_start=args.start, verbose=False)
        st = sol.stats
        solve = f"{st['iterations']} ({st['regularized_iterations']} corrected), {st['build_time']:.1f} + {st['solve_time']:.1f}"
        if st["start"] == "nominal":
            first = st["start_plan"]
            solve += f" [{first['iterations']}, {first['build_time']:.1f} + {first['solve_time']:.1f}]"
        print(row(f"robust, {k} scenario(s), T = {args.duration:g} s", solve,
                  judge(p, sol.profile, every, combos)), flush=True)
        if args.save_profiles:
            write_profile_csv(os.path.join(args.save_profiles, f"robust_{k}_{args.duration:g}.csv"), sol.profile)


if __name__ == "__main__":
    main()
