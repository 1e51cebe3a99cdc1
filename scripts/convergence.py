"""Modal convergence of the paper case: peaks and resonance time against the number of modes.

Usage: python scripts/convergence.py [--n 4 6 8 10 14 20 30 40] [--lam 0 0.5 1] [--basis paper enriched]
                                    [--profile trapezoid|scurve] [--json F]
Prints a markdown table (fixed-step Radau IIA, dt = 0.01 s, 50 s; the guide-mode count follows n).
A basis written ``enriched:sine`` is the enriched hoisting cable with the guides' plain sines
(no static-correction shape), to show what the sleeve-load shape does for theta1.
"""

import argparse
import json
import time

import numpy as np

import hoist_ocp as ho
from hoist_ocp.analysis import resonance_time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[4, 6, 8, 10, 14, 20, 30, 40])
    ap.add_argument("--lam", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--basis", nargs="+", default=["paper", "enriched"])
    ap.add_argument("--profile", choices=["trapezoid", "scurve"], default="trapezoid",
                    help="trapezoid (2 m/s^2, 6 m/s) or S-curve (jerk 1 m/s^3, 45 s)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    print(f"Profile: {args.profile}\n")
    print("| basis | λ | n | max\\|u1\\| (m) | max\\|θ1\\| (rad) | max\\|θ(l,t)\\| (rad) | 2 Hz resonance of u1 (s) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for basis in args.basis:
        for lam in args.lam:
            for n in args.n:
                cable, _, guides = basis.partition(":")
                p = ho.load_model("paper", lam=lam, n=n, basis=cable, guide_basis=guides or "auto")
                profile = (ho.trapezoid_profile(p) if args.profile == "trapezoid"
                           else ho.scurve_profile(p, jerk_max=1.0, duration=45.0))
                t0 = time.perf_counter()
                r = ho.simulate(p, profile, method="fixed")
                row = dict(basis=basis, lam=lam, n=n, u1=float(np.abs(r.u1).max()),
                           theta1=float(np.abs(r.theta1).max()), theta_end=float(np.abs(r.theta_end).max()),
                           resonance=resonance_time(r.t, r.u1, p.e_omega / (2 * np.pi)),
                           wall=time.perf_counter() - t0)
                rows.append(row)
                print(f"| {basis} | {lam:g} | {n} | {row['u1']:.4f} | {row['theta1']:.4f} | {row['theta_end']:.3f} | "
                      f"{row['resonance']:.2f} | {row['wall']:.1f} |", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
