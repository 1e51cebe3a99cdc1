"""The paper case under the turning head sheave: when and how large the bucket's bounce resonance is,
against the paper's fixed excitation, for the trapezoid, the S-curve and any given profiles.

Usage: python scripts/sheave_case.py [--diameter 0.955] [--after 7] [PROFILE.csv ...]
Prints a table (converged default model, fixed step, each run to arrival + ``after`` s): per
excitation and profile the peak dynamic bounce |u1 - u1_qs| and when, the time the 2 Hz component
of u1 peaks (the resonance, by complex demodulation), the residual bounce after arrival, the peak
bucket torsion and the smallest rope force; and the bounce-mode crossing of the Campbell diagram.
"""

import argparse
import os

import numpy as np

import hoist_ocp as ho
from hoist_ocp.analysis import excitation_crossings, family_frequencies
from hoist_ocp.excitation import excitation_frequency, frequency_along


def row(p, name, prof, after):
    r = ho.simulate(p, prof, t_end=prof.arrival + after, method="fixed")
    m = ho.profile_metrics(p, r, prof.arrival)
    dyn = np.abs(r.u1 - ho.quasi_static_u1(p, r.l, r.a))
    k = int(np.argmax(dyn))
    return (f"| {p.excitation} | {name} | {m['peak_u1_dyn']:.4f} at {r.t[k]:.2f} s ({r.l[k]:.0f} m) | "
            f"{ho.resonance_time(r.t, r.u1, 2.0):.2f} s | {m['residual_u1']:.4f} | {m['peak_theta1']:.4f} | "
            f"{m['min_rope_force'] / 1e3:.2f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--diameter", type=float, default=0.955, help="sheave diameter D (m)")
    ap.add_argument("--after", type=float, default=ho.planning.AFTER_ARRIVAL, help="seconds simulated after arrival")
    ap.add_argument("profiles", nargs="*", help="more profiles (CSV t, l[, v, a])")
    args = ap.parse_args()
    fixed = ho.load_model("paper")
    turning = fixed.replace(excitation="sheave", sheave_diameter=args.diameter)
    profiles = {"trapezoid": ho.trapezoid_profile(fixed), "S-curve (1 m/s^3)": ho.scurve_profile(fixed, 1.0)}
    profiles.update({os.path.basename(f): ho.profile_from_csv(f) for f in args.profiles})
    print(f"Paper case, default model (n = {fixed.n}); sheave D = {args.diameter:g} m "
          f"({excitation_frequency(turning, fixed.v_max):.3f} Hz at v_max)\n")
    print("| excitation | profile | peak dynamic bounce (m), when, where | 2 Hz component peaks | "
          "residual bounce (m) | peak theta1 (rad) | smallest rope force (kN) |")
    print("|---|---|---|---|---|---|---|")
    for p in (fixed, turning):
        for name, prof in profiles.items():
            print(row(p, name, prof, args.after), flush=True)
    lengths = np.linspace(fixed.l0, fixed.l_end, 121)
    bounce = family_frequencies(fixed, lengths)[1]["longitudinal"][:, :1]
    for p in (fixed, turning):
        prof = profiles["trapezoid"]
        for lc, _, tc, fc in excitation_crossings(lengths, bounce, frequency_along(p, prof, lengths), prof):
            print(f"\n{p.excitation}: the bounce crosses {fc:.3g} Hz at l = {lc:.1f} m (trapezoid at t = {tc:.2f} s)",
                  end="")
    print()


if __name__ == "__main__":
    main()
