"""Profile optimizer benchmark: the default problem (paper case, lam = 0.5, T = 45 s) solved, then
verified by re-simulating the trapezoid, the S-curve and the optimum with the converged model.

Usage: python scripts/bench_ocp.py [--model paper] [--set FIELD=VALUE,...] [--swivel 0.5] [--duration 45] [--intervals 225]
                                   [--jerk-max 20] [--ocp-modes 3] [--ocp-guide-modes 4] [--degree 5] [--w-u 2.5] [--w-theta 1] [--theta-max RAD] [--hold 3]
                                   [--w-hold 10] [--solver ipopt|fatrop] [--derivatives chain_rule|ad] [--full-space]
                                   [--mu-strategy adaptive|monotone] [--line-search filter|cg-penalty] [--json FILE]
Prints the solver's time and iterations and the metrics table (markdown).
"""

import argparse
import json
import platform
import time

import hoist_ocp as ho
from hoist_ocp.planning import ocp, reference_profiles


def timing_table(st) -> str:
    """Where the solve's time goes: IPOPT's own work and the NLP functions it calls (per iteration);
    condensed, the full NLP's Functions the condensed ones evaluate."""
    it = max(st["iterations"], 1)
    t = st["timings"]
    calls = sum(v for k, v in t.items() if k.startswith("nlp_") or k == "callback_fun")
    rows = [("IPOPT's own work (the KKT factorisations and solves, the line search)", t.get("total", st["solve_time"]) - calls)]
    rows += [(f"IPOPT's calls of {k}", v) for k, v in t.items() if k.startswith("nlp_") and v > 0]
    if st.get("condensing"):
        for name, f in st["condensing"]["functions"].items():
            rows.append((f"  of which the full NLP's {name} ({f['calls']} calls)", f["seconds"]))
    lines = ["| part | total (s) | per iteration (s) |", "|---|---|---|"]
    lines += [f"| {name} | {v:.2f} | {v / it:.3f} |" for name, v in rows]
    regularized = st.get("regularized_iterations")
    if regularized is not None:
        lines += ["", f"IPOPT corrected the KKT matrix's inertia in {regularized} of {st['iterations']} iterations "
                  "(a Hessian shift: one or more extra factorisations each)."]
    return "\n".join(["", f"Where the solve's time goes ({it} iterations):", ""] + lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="paper", help="named model (models/*.toml)")
    ap.add_argument("--set", default=None, help="model fields changed, FIELD=VALUE[,FIELD=VALUE...]")
    ap.add_argument("--swivel", type=float, default=0.5)
    defaults = ocp.OcpOptions
    ap.add_argument("--duration", type=float, default=defaults.duration)
    ap.add_argument("--intervals", type=int, default=defaults.intervals)
    ap.add_argument("--jerk-max", type=float, default=defaults.jerk_max)
    ap.add_argument("--ocp-modes", type=int, default=defaults.ocp_modes, help="cable trial functions of the internal model")
    ap.add_argument("--ocp-guide-modes", type=int, default=defaults.ocp_guide_modes,
                    help="sine modes per guiding cable of the internal model")
    ap.add_argument("--degree", type=int, default=defaults.degree, help="Radau collocation degree")
    ap.add_argument("--w-u", type=float, default=defaults.w_u, help="weight of the dynamic-bounce term")
    ap.add_argument("--w-theta", type=float, default=defaults.w_theta, help="weight of the torsion term")
    ap.add_argument("--theta-max", type=float, default=None, help="bound on the penalised torsion (rad)")
    ap.add_argument("--hold", type=float, default=ocp.OcpOptions.hold, help="seconds after arrival kept in the NLP")
    ap.add_argument("--w-hold", type=float, default=ocp.OcpOptions.w_hold, help="factor on the integrands over the hold")
    ap.add_argument("--solver", choices=ocp.SOLVERS, default=defaults.solver)
    ap.add_argument("--derivatives", choices=ocp.DERIVATIVES, default=None,
                    help="chain_rule (default with IPOPT and a fixed duration) or ad (CasADi's AD of the NLP)")
    ap.add_argument("--full-space", action="store_true",
                    help="IPOPT on the full NLP (the collocation coordinates kept), not the condensed one")
    ap.add_argument("--mu-strategy", choices=ho.planning.MU_STRATEGIES, default=None)
    ap.add_argument("--line-search", choices=ho.planning.LINE_SEARCHES, default=None,
                    help="IPOPT's line search (default: cg-penalty under a turning sheave, else filter)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    overrides = dict(item.split("=", 1) for item in args.set.split(",")) if args.set else {}
    p = ho.load_model(args.model, **{"lam": args.swivel, **overrides})
    t0 = time.perf_counter()
    sol = ocp.optimize_profile(p, args.duration, intervals=args.intervals, ocp_modes=args.ocp_modes,
                               ocp_guide_modes=args.ocp_guide_modes,
                               degree=args.degree, w_u=args.w_u, w_theta=args.w_theta, hold=args.hold, w_hold=args.w_hold,
                               jerk_max=args.jerk_max or None, solver=args.solver, derivatives=args.derivatives,
                               theta_max=args.theta_max, mu_strategy=args.mu_strategy, line_search=args.line_search,
                               condensed=False if args.full_space else None, verbose=False)
    wall = time.perf_counter() - t0
    refs = reference_profiles(p, sol.profile)  # the trapezoid and the S-curve of the same trip
    verified = ocp.verify(p, {"trapezoid": refs["trapezoid"], "scurve": refs["scurve"], "optimized": sol.profile})
    predicted = ocp.predicted_metrics(sol)
    internal = ocp.collocation_check(sol)
    st = sol.stats
    space = "condensed" if st["condensed"] else "full space"
    print(f"{platform.machine()}, Python {platform.python_version()}; {args.model} {args.set or ''}, "
          f"lam = {args.swivel:g}, T = {args.duration:g} s, "
          f"{args.intervals} intervals, {args.ocp_modes} internal modes ({args.ocp_guide_modes} guide modes), degree {args.degree}, w_u {args.w_u:g}, "
          f"w_theta {args.w_theta:g}, theta_max {args.theta_max}, hold {args.hold:g} s (x{args.w_hold:g}), "
          f"{st['solver']} ({space}, line search {st['line_search']}): {st['status']}, {st['iterations']} iterations, "
          f"{st['solve_time']:.1f} s solve + {st['build_time']:.1f} s build ({wall:.1f} s wall incl. warm start)\n")
    print(ocp.report_markdown(verified, predicted, st, internal))
    if st.get("timings"):
        print(timing_table(st))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"stats": {k: v for k, v in st.items()}, "predicted": predicted, "internal": internal,
                       "verified": {k: v["metrics"] for k, v in verified.items()}}, fh, indent=1)


if __name__ == "__main__":
    main()
