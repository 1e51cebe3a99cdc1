"""Re-planning benchmark: the default problem solved once, then re-planned from that optimum for other
payloads and swivels (a warm start: primal and multipliers) against a cold solve of each, both
verified with the converged model.

Usage: python scripts/bench_replan.py [--duration 45] [--cases m=1500 m=2500 m=3000 lam=0.25]
                                      [--intervals 225] [--degree 5] [--ocp-modes 3] [--set FIELD=VALUE,...]
                                      [--robust N] [--scenarios paper_scenarios]
Prints a markdown table: per case the warm and cold iterations and solve times, and the verified
metrics of both (% of the case's trapezoid) with their largest difference. ``--set``: the paper model's
fields changed. ``--robust N``: the robust plan over the first N scenarios of ``--scenarios`` instead
(each case changes the hoist they all modify; the table then gives the worst case over the scenarios,
% of each one's trapezoid).
"""

import argparse
import functools
import platform
import time

import hoist_ocp as ho
from hoist_ocp.planning import evaluate_profile, ocp, optimize_robust
from hoist_ocp.scenarios import load_scenarios, parse_scenario

TARGETS = ("peak_theta1", "peak_u1_dyn", "residual_u1", "residual_theta1")


def verified(p, profile):
    """The targets of ``profile`` on ``p`` as % of p's trapezoid."""
    runs = ocp.verify(p, {"trapezoid": ho.trapezoid_profile(p), "plan": profile})
    trap, plan = runs["trapezoid"]["metrics"], runs["plan"]["metrics"]
    key = {"peak_theta1": "peak_theta1" if p.lam > 0 else "peak_theta_end"}
    return {m: 100.0 * plan[key.get(m, m)] / trap[key.get(m, m)] for m in TARGETS}


def robust_verified(scenarios):
    """A function (p, profile) -> the targets' worst case over ``scenarios`` (% of each one's trapezoid)."""
    def judge(p, profile):
        worst = evaluate_profile(p, profile, scenarios).worst()
        return {m: worst[m][0] for m in TARGETS}
    return judge


def robust_plan(scenarios, q, duration, **options):
    """The robust plan over ``scenarios`` of the hoist ``q``."""
    return optimize_robust(q, scenarios, duration, **options)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=45.0)
    ap.add_argument("--cases", nargs="*", default=["m=1500", "m=2500", "m=3000", "lam=0.25"])
    ap.add_argument("--intervals", type=int, default=ocp.OcpOptions.intervals)
    ap.add_argument("--degree", type=int, default=ocp.OcpOptions.degree)
    ap.add_argument("--ocp-modes", type=int, default=ocp.OcpOptions.ocp_modes)
    ap.add_argument("--set", default=None, help="model fields changed, FIELD=VALUE[,FIELD=VALUE...]")
    ap.add_argument("--robust", type=int, default=0, help="plan over the first N of --scenarios (0: nominal)")
    ap.add_argument("--scenarios", default="paper_scenarios", help="scenario set (models/*.toml or a file)")
    args = ap.parse_args()
    kw = dict(intervals=args.intervals, degree=args.degree, ocp_modes=args.ocp_modes, verbose=False)
    p = ho.load_model("paper", **(dict(item.split("=", 1) for item in args.set.split(",")) if args.set else {}))
    plan, judge = ocp.optimize_profile, verified
    if args.robust:
        scenarios = load_scenarios(args.scenarios)[:args.robust]
        judge = robust_verified(scenarios)
        plan = functools.partial(robust_plan, scenarios)
        print(f"robust plans over {', '.join(s.name for s in scenarios)}")
    started = time.perf_counter()
    base = plan(p, args.duration, **kw)
    st = base.stats
    print(f"{platform.machine()}, Python {platform.python_version()}; T = {args.duration:g} s; the saved optimum "
          f"(m = {p.m:g} kg, lam = {p.lam:g}): {st['iterations']} iterations, {st['solve_time']:.1f} s solve + "
          f"{st['build_time']:.1f} s build ({time.perf_counter() - started:.1f} s wall)\n")
    again = plan(p, args.duration, warm_start=base, **kw)
    print(f"unchanged problem re-solved from its optimum: {again.stats['iterations']} iterations, "
          f"{again.stats['solve_time']:.2f} s solve, objective {again.stats['objective']:.10g} "
          f"(cold {st['objective']:.10g})\n")
    print("| case | warm: iterations | warm: solve + build (s) | cold: iterations | cold: solve + build (s) | "
          + " | ".join(f"{m} warm / cold (%)" for m in TARGETS) + " | largest difference (pp) |")
    print("|---|---|---|---|---|" + "---|" * len(TARGETS) + "---|")
    for text in args.cases:
        q = parse_scenario(text).apply(p)
        warm, warm_stats = attempt(plan, q, args.duration, warm_start=base, **kw)
        cold, cold_stats = attempt(plan, q, args.duration, **kw)
        vw = judge(q, warm.profile) if warm else None
        vc = judge(q, cold.profile) if cold else None
        cells = [f"{vw[m]:.2f} / {vc[m]:.2f}" if vw and vc else "—" for m in TARGETS]
        diff = f"{max(abs(vw[m] - vc[m]) for m in TARGETS):.2f}" if vw and vc else "—"
        print(f"| {text} | {solve_cells(warm_stats)} | {solve_cells(cold_stats)} | " + " | ".join(cells) + f" | {diff} |",
              flush=True)


def attempt(plan, *args, **kw):
    """(the plan, its statistics), or (None, the failed solve's statistics)."""
    try:
        sol = plan(*args, **kw)
    except ocp.OcpError as exc:
        return None, dict(exc.stats, failed=str(exc))
    return sol, sol.stats


def solve_cells(st: dict) -> str:
    """The iterations and the solve + build times of a table row (a failure says so; a warm start the
    planner abandoned for the S-curve counts with its own iterations and times)."""
    iterations = f"{st['iterations']}" + (f" ({st['status']})" if "failed" in st else "")
    solve, build = st["solve_time"], st["build_time"]
    record = st.get("warm_start")
    if isinstance(record, dict):
        iterations = f"{record['iterations']} abandoned + {iterations} cold"
        solve, build = solve + record["solve_time"], build + record["build_time"]
    return f"{iterations} | {solve:.1f} + {build:.1f}"


if __name__ == "__main__":
    main()
