"""The ``hoist-ocp`` command line.

Exit status: 0 success, 1 solver failure, 2 bad input (one line on stderr, no traceback,
no output file written).
"""

from __future__ import annotations

import argparse
import sys
import time

from .params import FIELD_NAMES, ParameterError, load_model
from .profiles import ProfileError, profile_from_csv, scurve_profile, trapezoid_profile
from .simulate import METHODS, SimulationError, simulate


class InputError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


def _parse_set(items):
    out = {}
    for item in items or ():
        if "=" not in item:
            raise InputError(f"--set {item!r}: expected KEY=VALUE")
        key, value = (s.strip() for s in item.split("=", 1))
        if key not in FIELD_NAMES:
            raise InputError(f"--set {key}: unknown model field; known fields: {', '.join(FIELD_NAMES)}")
        out[key] = value
    return out


def _model_from_args(args):
    overrides = _parse_set(args.set)
    if args.swivel is not None:
        overrides["lam"] = args.swivel
    if args.modes is not None:
        overrides["n"] = args.modes
    return load_model(args.model, **overrides)


def _profile_from_args(args, p):
    if args.profile == "trapezoid":
        return trapezoid_profile(p)
    if args.profile == "scurve":
        return scurve_profile(p, jerk_max=args.jerk_max)
    return profile_from_csv(args.profile, p)


class Progress:
    """Simulated time reached, on stderr, for runs longer than about two seconds."""

    def __init__(self, quiet):
        self.quiet = quiet
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, t_reached, t_end):
        if self.quiet or time.perf_counter() - self.start < 2.0:
            return
        print(f"\rsimulated {t_reached:7.2f} s of {t_end:.2f} s", end="", file=sys.stderr, flush=True)
        self.shown = True

    def done(self):
        if self.shown:
            print(file=sys.stderr)


def cmd_simulate(args):
    p = _model_from_args(args)
    prof = _profile_from_args(args, p)
    if not str(args.out).endswith((".npz", ".csv")):
        raise InputError(f"--out {args.out}: the suffix must be .npz or .csv")
    from pathlib import Path

    if not Path(args.out).resolve().parent.is_dir():
        raise InputError(f"--out {args.out}: directory {str(Path(args.out).parent)!r} does not exist")
    progress = Progress(args.quiet)
    res = simulate(p, prof, t_end=args.t_end, dt_out=args.dt, method=args.method, progress=progress)
    progress.done()
    res.save(args.out)
    if not args.quiet:
        print(f"{args.out}: {res.t.size} samples, max|u1| = {abs(res.u1).max():.4g} m, "
              f"max|theta1| = {abs(res.theta1).max():.4g} rad, max|theta(l)| = {abs(res.theta_end).max():.4g} rad, "
              f"{res.stats['wall_time']:.2f} s", file=sys.stderr)
    return 0


def build_parser():
    parser = argparse.ArgumentParser(
        prog="hoist-ocp",
        description="Coupled longitudinal-torsional vibration of a cable-guided hoist (SI units).")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate a hoisting trip and save the time series",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sim.add_argument("--model", default="paper", help="model name in models/ or path to a .toml file")
    sim.add_argument("--swivel", type=float, default=None, help="swivel coefficient lam in [0, 1] (-); default: the model's")
    sim.add_argument("--modes", type=int, default=None, help="trial functions per field n (-); default: the model's")
    sim.add_argument("--method", choices=METHODS, default="fixed", help="integration path")
    sim.add_argument("--t-end", type=float, default=None, help="simulated time (s); default: the model's t_end")
    sim.add_argument("--dt", type=float, default=None, help="output step (s); default: the model's dt_out")
    sim.add_argument("--profile", default="trapezoid", help="trapezoid | scurve | FILE.csv (columns t, l[, v, a])")
    sim.add_argument("--jerk-max", type=float, default=1.0, help="jerk limit of the S-curve (m/s^3)")
    sim.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a model field (repeatable)")
    sim.add_argument("--out", required=True, help="output file, .npz or .csv")
    sim.add_argument("--quiet", action="store_true", help="no progress or summary on stderr")
    sim.set_defaults(func=cmd_simulate)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (InputError, ParameterError, ProfileError, FileNotFoundError) as exc:
        print(f"hoist-ocp: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"hoist-ocp: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"hoist-ocp: solver failed at t = {exc.t_reached:g} s: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
