"""The ``hoist-ocp`` command line.

Exit status: 0 success, 1 solver failure, 2 bad input (one line on stderr, no traceback,
no output file written).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import re
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .analysis import check_convergence, excitation_crossings, family_frequencies, rayleigh_damping, rope_design
from .excitation import frequency_along
from .export import export_c, export_fmu
from .outputs import check_file, check_outputs, commit
from .parallel import check_workers

from .params import FIELD_NAMES, ParameterError, load_model, model_path
from .scenarios import check_scenarios, load_scenarios, parse_scenario, scenario_path
from .profiles import SCURVE_JERK, profile_from_csv, scurve_profile, trapezoid_profile
from . import planning
from .planning import SOLVERS as OCP_SOLVERS
from .planning import LINE_SEARCHES, MU_STRATEGIES, ROBUST_MODES, ROBUST_STARTS, OcpError, OcpOptions
from .simulation import MAX_STEPS, METHODS, RTOL, SimulationError, simulate
from .sweeps import METRIC_NAMES as SWEEP_METRICS
from .sweeps import SWEEP_PROFILES, SweepSpec, check_points, metric_unit, parse_vary, sweep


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
        if key in out:
            raise InputError(f"--set {key}: given twice ({out[key]}, {value})")
        out[key] = value
    return out


def _overrides_from_args(args):
    """The model fields changed by --set, --swivel and --modes (each field given once)."""
    overrides = _parse_set(args.set)
    for option, name in (("swivel", "lam"), ("modes", "n")):
        value = getattr(args, option)
        if value is None:
            continue
        if name in overrides:
            raise InputError(f"--{option} {value} and --set {name}={overrides[name]}: give {name} once")
        overrides[name] = value
    return overrides


def _model_from_args(args):
    return load_model(args.model, **_overrides_from_args(args))


#: --profile values that name a built-in profile rather than a file.
PROFILE_KEYWORDS = ("trapezoid", "scurve", "optimize")


def _profile_from_args(args, p):
    if args.profile == "trapezoid":
        return trapezoid_profile(p)
    if args.profile == "scurve":
        return scurve_profile(p, jerk_max=args.jerk_max)
    return profile_from_csv(args.profile, p)


def _scenarios_from_args(args):
    """The scenarios of --scenarios FILE then of each --scenario KEY=VALUE,..., or None for neither."""
    scenarios = load_scenarios(args.scenarios) if args.scenarios is not None else []
    scenarios += [parse_scenario(text) for text in args.scenario or ()]
    return check_scenarios(scenarios) if scenarios else None


def _add_scenario_options(sp):
    sp.add_argument("--scenario", action="append", metavar="KEY=VALUE[,KEY=VALUE...]",
                    help="a scenario: model fields changed from --model (repeatable), e.g. m=3000,lam=0.25")
    sp.add_argument("--scenarios", default=None, metavar="NAME|FILE.toml",
                    help="a scenario set: a name in models/ (paper_scenarios) or a .toml file of [[scenario]] tables")


def _scenario_progress(quiet):
    def progress(done, total, record):
        if not quiet:
            print(f"[{done}/{total}] scenario {record['scenario']!r} ({record['wall_time']:.1f} s)", file=sys.stderr,
                  flush=True)
    return progress


class SweepProgress:
    """``[k/N] point i ok (3.2 s), ETA`` on stderr after each point."""

    def __init__(self, quiet=False, stream=None):
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.count = 0

    def __call__(self, done, total, row):
        self.count += 1
        if self.quiet:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.count * (total - done)
        what = row["status"] if row["status"] == "ok" else f"FAILED: {row['message']}"
        print(f"[{done}/{total}] point {row['point']} {what} ({row['wall_time']:.2f} s); "
              f"elapsed {elapsed:.0f} s, about {eta:.0f} s left", file=self.stream, flush=True)


class Progress:
    """Simulated time reached, on stderr, once a run has taken longer than about two seconds
    (the delay is read from the environment variable HOIST_OCP_PROGRESS_AFTER, in s)."""

    def __init__(self, quiet):
        self.quiet = quiet
        self.after = float(os.environ.get("HOIST_OCP_PROGRESS_AFTER", "2.0"))
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, t_reached, t_end, item=None):
        if self.quiet or time.perf_counter() - self.start < self.after:
            return
        print(f"\rsimulated {t_reached:7.2f} s of {t_end:.2f} s", end="", file=sys.stderr, flush=True)
        self.shown = True

    def done(self):
        if self.shown:
            print(file=sys.stderr)


def _check_out(args, suffixes, option="--out"):
    """The output file of ``option`` checked before any work (:func:`hoist_ocp.outputs.check_file`),
    or None when the option is not given."""
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    if value is None:
        return None
    return check_file(value, suffixes, force=args.force, what=option)


def _input_files(args) -> dict:
    """{option: path} of the files a command reads (the model file, a profile file, a scenario
    file); none of them may be an output."""
    inputs = {}
    model = getattr(args, "model", None)
    if model is not None:
        inputs["--model"] = model_path(model)
    profile = getattr(args, "profile", None)
    if profile is not None and profile not in PROFILE_KEYWORDS:
        inputs["--profile"] = Path(profile)
    if getattr(args, "scenarios", None) is not None:
        inputs["--scenarios"] = scenario_path(args.scenarios)
    if getattr(args, "warm_start", None) is not None:
        inputs["--warm-start"] = Path(args.warm_start)
    return inputs


def _check_distinct(args, **outputs):
    """The outputs (``out=path, plot=path, ...``) differ from each other and from every input file."""
    check_outputs({f"--{k}": v for k, v in outputs.items()}, _input_files(args))


def _table_report_plot(args):
    """The checked, distinct outputs --out (.csv), --report (.md), --plot (.png) of a command."""
    outputs = (_check_out(args, (".csv",)), _check_out(args, (".md",), "--report"), _check_out(args, (".png",), "--plot"))
    _check_distinct(args, out=outputs[0], report=outputs[1], plot=outputs[2])
    return outputs


def cmd_simulate(args):
    p = _model_from_args(args)
    if args.damping_ratio is not None:
        p = rayleigh_damping(p, args.damping_ratio)
    prof = _profile_from_args(args, p)
    out, plot = _check_out(args, (".npz", ".csv")), _check_out(args, (".png",), "--plot")
    _check_distinct(args, out=out, plot=plot)
    progress = Progress(args.quiet)
    try:
        res = simulate(p, prof, t_end=args.t_end, dt_out=args.dt, method=args.method, rtol=args.rtol,
                       max_steps=args.max_steps, freeze_steps=args.freeze_steps, progress=progress,
                       compiled=args.compiled, max_order=args.max_order, atol_velocity=args.atol_velocity)
    finally:
        progress.done()
    res.stats["rope"] = rope_design(res)  # a SlackRopeWarning on stderr when the force goes below zero
    if args.check_convergence:
        report = check_convergence(p, prof, method=args.method, base=res, warn=False, t_end=args.t_end,
                                   dt_out=args.dt)
        for msg in report["warnings"]:
            print(f"hoist-ocp: warning: not converged in modes: {msg}", file=sys.stderr)
    outputs = [(out, *res.writer(out))]
    if plot:
        from .plots import plot_simulation  # matplotlib only when a plot is asked for

        outputs.append((plot, lambda fh: plot_simulation(res, fh), "wb"))
    commit(outputs)
    if not args.quiet:
        print(f"{args.out}: {res.t.size} samples, max|u1| = {abs(res.u1).max():.4g} m, "
              f"max|theta1| = {abs(res.theta1).max():.4g} rad, max|theta(l)| = {abs(res.theta_end).max():.4g} rad, "
              f"{res.stats['wall_time']:.2f} s", file=sys.stderr)
        print(rope_table(res.stats["rope"], p), file=sys.stderr)
    return 0


def rope_table(q: dict, p) -> str:
    """The rope's design quantities (:func:`hoist_ocp.analysis.rope_design`) as a short table."""
    pushes = p.rope == "linear" and q["min_rope_force"] < 0
    slack = "  <- below zero: the rope goes slack, outside the model's validity (try --set rope=tension_only)" \
        if pushes else ""
    safety = f"{q['safety_factor']:.2f}" if q["safety_factor"] == q["safety_factor"] else "- (no rope_breaking_force)"
    lines = ["rope:" + ("  (tension-only: it goes slack instead of pushing)" if p.rope == "tension_only" else ""),
             f"  peak sheave force      {q['peak_sheave_force']:10.4g} N    (dynamic load factor {q['dynamic_load_factor']:.3f})",
             f"  sheave load range      {q['dynamic_load_range']:10.4g} N",
             f"  peak rope force        {q['peak_rope_force']:10.4g} N",
             f"  smallest rope force    {q['min_rope_force']:10.4g} N    at t = {q['min_rope_force_t']:.2f} s, "
             f"x = {q['min_rope_force_x']:.1f} m{slack}"]
    intervals = q.get("slack_intervals", [])
    if p.rope == "tension_only" and intervals:
        lines.append(f"  slack                  {len(intervals)} interval(s), {q['slack_time']:.2f} s in all, up to "
                     f"{q['max_slack_length']:.1f} m of rope")
        for r in intervals[:5]:
            lines.append(f"    {r['start']:8.2f} - {r['end']:8.2f} s  slack {r['max_slack_length']:6.1f} m "
                         f"(x = {r['x_top']:.0f}-{r['x_bottom']:.0f} m)  snap {r['snap_force']:10.4g} N at "
                         f"t = {r['snap_force_t']:.2f} s")
        if len(intervals) > 5:
            lines.append(f"    ... {len(intervals) - 5} more (all in the result's stats['rope']['slack_intervals'])")
        lines.append(f"  snap force             {q['snap_force']:10.4g} N    at t = {q['snap_force_t']:.2f} s")
    elif p.rope == "tension_only":
        lines.append("  slack                  never (the rope stays taut)")
    lines += [f"  peak rope torque       {q['peak_rope_torque']:10.4g} N*m",
              f"  peak guide-sleeve force {q['peak_guide_force']:9.4g} N",
              f"  safety factor          {safety}"]
    if p.basis == "paper":
        lines.append("  (paper basis: the force at the bucket is m g by construction; use the default basis)")
    return "\n".join(lines)


def parse_lengths(text, p):
    """``A:B:K``: K lengths from A to B (m), inside (0, L)."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        a, b, k = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise InputError(f"--lengths {text!r}: expected START:STOP:COUNT, e.g. 4:244:41") from None
    if not 2 <= k <= MAX_LENGTHS:
        raise InputError(f"--lengths {text!r}: COUNT must be in [2, {MAX_LENGTHS}] (one modal analysis each)")
    for v in (a, b):
        if not 0 < v < p.L:
            raise InputError(f"--lengths {text!r}: {v:g} m is outside (0, L) = (0, {p.L:g}) m")
    return np.linspace(a, b, k)


FORCE_HELP = ("replace an existing output (a directory: only the files hoist-ocp writes there; "
              "one holding anything else is refused)")

#: The most lengths of ``frequencies`` (each is one eigenvalue problem of the model).
MAX_LENGTHS = 10_000

def cmd_frequencies(args):
    p = _model_from_args(args)
    lengths = parse_lengths(args.lengths, p)
    out, plot = _check_out(args, (".csv",)), _check_out(args, (".png",), "--plot")
    _check_distinct(args, out=out, plot=plot)
    prof = _profile_from_args(args, p)
    freqs, families = family_frequencies(p, lengths)
    header = ["l"] + [f"f{k + 1}" for k in range(freqs.shape[1])]
    outputs = [(out, lambda fh: np.savetxt(fh, np.column_stack([lengths, freqs]), delimiter=",",
                                           header=",".join(header), comments="", fmt="%.10g"), "w")]
    # the fixed excitation's frequency, or a turning sheave's |v| / (pi D) where the profile reaches l
    f_exc = frequency_along(p, prof, lengths)
    # Marked: the longitudinal family (bucket bounce, the paper's u1 resonance). Torsion-dominated
    # modes veer with the bucket-guide modes, so their family changes identity along l; they are
    # drawn, not marked.
    crossings = {"longitudinal": excitation_crossings(lengths, families["longitudinal"], f_exc, prof)}
    if plot:
        from .plots import plot_campbell

        label = (f"turning head sheave |v|/(\u03c0D), D = {p.sheave_diameter:g} m, {prof.name} profile"
                 if p.excitation == "sheave" else None)
        outputs.append((plot, lambda fh: plot_campbell(lengths, freqs, families, f_exc, crossings, fh, label), "wb"))
    commit(outputs)
    if not args.quiet:
        for name, rows in crossings.items():
            for lc, k, tc, fc in rows:
                when = f", reached by the {prof.name} profile at t = {tc:.2f} s" if tc is not None else ""
                print(f"{name} mode {k + 1} crosses {fc:.3g} Hz at l = {lc:.1f} m{when}", file=sys.stderr)
    return 0


def cmd_optimize(args):
    ocp = planning.ocp
    p = _model_from_args(args)
    out, report, plot = _table_report_plot(args)
    saved = _check_out(args, (".npz",), "--solution")
    _check_distinct(args, out=out, report=report, plot=plot, solution=saved)
    if args.jerk_max < 0:
        raise InputError(f"--jerk-max {args.jerk_max:g}: must be > 0 (m/s^3), or 0 for no limit")
    if args.warm_max_iter < 0:
        raise InputError(f"--warm-max-iter {args.warm_max_iter}: must be >= 1, or 0 for no fallback to the S-curve")
    options = dict(free_time=args.free_time, time_weight=args.time_weight,
                   jerk_max=args.jerk_max if args.jerk_max > 0 else None, ocp_modes=args.ocp_modes,
                   degree=args.degree, w_u=args.w_u, hold=args.hold, w_hold=args.w_hold, tol=args.tol,
                   intervals=args.intervals, solver=args.solver, verbose=not args.quiet, theta_max=args.theta_max,
                   force_max=args.force_max, force_min=args.force_min, mu_strategy=args.mu_strategy,
                   line_search=args.line_search, compiled=args.compiled, condensed=False if args.full_space else None,
                   robust=args.robust, span=args.span, warm_max_iter=args.warm_max_iter or None)
    scenarios = _scenarios_from_args(args)
    if scenarios is None and args.robust is not None:
        raise InputError(f"--robust {args.robust}: combines scenarios' objectives; give --scenario or --scenarios")
    ocp.OcpOptions(duration=args.duration, **options)  # every option checked before the solve
    warm = _warm_start_from_args(args, p)
    if args.robust_start is not None and (scenarios is None or warm is not None):
        raise InputError(f"--robust-start {args.robust_start}: the start of a plan over scenarios (--scenario or "
                         "--scenarios) without --warm-start")
    if scenarios is not None:
        return _optimize_robust(args, p, scenarios, dict(options, warm_start=warm if warm is not None else
                                                         args.robust_start), (out, report, plot, saved))
    sol = ocp.optimize_profile(p, args.duration, warm_start=warm, **options)
    refs = planning.reference_profiles(p, sol.profile)  # the trapezoid and the S-curve of the same trip
    profiles = {"trapezoid": refs["trapezoid"], "scurve": refs["scurve"], "optimized": sol.profile}
    if not args.quiet:
        print(f"verifying with the {p.basis} model, n = {p.n} (fixed step)", file=sys.stderr)
    verified = ocp.verify(p, profiles)
    predicted = ocp.predicted_metrics(sol)
    internal = ocp.collocation_check(sol)
    sheave = verified["optimized"]["result"].sheave_force
    line, warned = ocp.force_bound_check(args.force_min, args.force_max, {"optimized": (sheave.min(), sheave.max())})
    text = ocp.report_markdown(verified, predicted, sol.stats, internal) + line
    _warn(warned + [ocp.grid_check(predicted, internal, p.lam)])
    outputs = [(out, ocp.profile_csv_writer(sol.profile), "w")] + _solution_output(saved, sol)
    if report:
        outputs.append((report, lambda fh: fh.write(text), "w"))
    if plot:
        from .plots import plot_profile_comparison

        outputs.append((plot, lambda fh: plot_profile_comparison(fh, {k: v["result"] for k, v in verified.items()}),
                        "wb"))
    commit(outputs)
    if not args.quiet:
        print(text, file=sys.stderr)
    return 0


def _warm_start_from_args(args, p):
    """The plan --warm-start names: a saved solution (.npz, its primal-dual point), else a profile file."""
    if not args.warm_start:
        return None
    if Path(args.warm_start).suffix == ".npz":
        return planning.read_solution(args.warm_start)
    return profile_from_csv(args.warm_start, p)


def _solution_output(path, sol) -> list:
    """[(path, writer, mode)] of --solution (none when not given)."""
    return [(path, planning.solution_writer(sol), "wb")] if path else []


def _warn(messages):
    """Each message (None: none) as a warning line on stderr."""
    for message in messages:
        if message:
            print(f"hoist-ocp: warning: {message}", file=sys.stderr)


def _optimize_robust(args, p, scenarios, options, paths):
    """optimize --scenario/--scenarios: one profile for all, verified by evaluating it in every scenario,
    with every check of a single-scenario plan made in each scenario."""
    out, report, plot, saved = paths
    ocp = planning.ocp
    sol = planning.optimize_robust(p, scenarios, args.duration, **options)
    if not args.quiet:
        print(f"verifying in {len(scenarios)} scenarios with the {p.basis} model, n = {p.n} (fixed step)",
              file=sys.stderr)
    evaluation = planning.evaluate_profile(p, sol.profile, scenarios, progress=_scenario_progress(args.quiet))
    ranges = {s.name: (evaluation.metrics[s.name]["profile"]["min_sheave_force"],
                       evaluation.metrics[s.name]["profile"]["peak_sheave_force"]) for s in scenarios}
    line, warned = ocp.force_bound_check(args.force_min, args.force_max, ranges)
    for s in scenarios:  # the collocation grid against each scenario's internal model re-simulated
        ps = s.apply(p)
        own = dataclasses.replace(sol, params=ps, predicted=sol.scenarios[s.name])
        warned.append(ocp.grid_check(ocp.predicted_metrics(own), ocp.collocation_check(own), ps.lam, s.name))
    _warn(warned)
    st = sol.stats
    text = (f"Robust profile ({st['robust']} case over {len(scenarios)} scenarios), T = {sol.profile.arrival:g} s, "
            "verified by simulation; % of each scenario's trapezoid:\n\n" + evaluation.markdown()
            + f"\nSolver {st['solver']}: {st['status']}, {st['iterations']} iterations, {st['solve_time']:.1f} s "
            f"(+ {st['build_time']:.1f} s to build); {st['variables']} variables, {st['constraints']} constraints.\n"
            + _start_line(st) + line)
    return _write_evaluated(args, (out, ocp.profile_csv_writer(sol.profile)), report, plot, text, evaluation,
                            _solution_output(saved, sol))


def _start_line(stats) -> str:
    """The report's line on where a robust plan started (and on a warm start abandoned for the S-curve)."""
    plan = stats.get("start_plan") or {}
    abandoned = planning.ocp.warm_start_line(stats).strip()
    more = abandoned + "\n" if abandoned else ""
    if stats.get("start") == "nominal":
        return (f"Started from the first scenario's own optimum: {plan['iterations']} iterations, "
                f"{plan['solve_time']:.1f} s (+ {plan['build_time']:.1f} s to build).\n" + more)
    failed = f" (the nominal start failed: {plan['error']})" if "error" in plan else ""
    return {"scurve": f"Started from the S-curve{failed}.\n", "given plan": "Started from the given plan.\n"}.get(
        stats.get("start"), "") + more


def _write_evaluated(args, main_output, report, plot, text, evaluation, more=()):
    """The main output (path, writer), the report's ``text``, the evaluation's plot and ``more``
    outputs ((path, writer, mode)), written together."""
    outputs = [(*main_output, "w"), *more]
    if report:
        outputs.append((report, lambda fh: fh.write(text), "w"))
    if plot:
        from .plots import plot_evaluation

        outputs.append((plot, lambda fh: plot_evaluation(fh, evaluation), "wb"))
    commit(outputs)
    if not args.quiet:
        print(text, file=sys.stderr)
    return 0


def cmd_evaluate(args):
    p = _model_from_args(args)
    out, report, plot = _table_report_plot(args)
    if args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be >= 1")
    scenarios = _scenarios_from_args(args) or [parse_scenario("")]
    profile = _profile_from_args(args, p)
    planning.check_evaluation(p, profile, scenarios, after=args.after, comparison_jerk=args.jerk_max,  # before the header
                              workers=args.workers, scheduler=args.scheduler)
    if not args.quiet:
        print(f"evaluate: {len(scenarios)} scenario(s), the profile against the trapezoid and the S-curve "
              f"(jerk {args.jerk_max:g} m/s^3), {p.basis} model, n = {p.n}", file=sys.stderr)
    evaluation = planning.evaluate_profile(p, profile, scenarios, after=args.after, comparison_jerk=args.jerk_max,
                                           workers=args.workers, scheduler=args.scheduler,
                                           progress=_scenario_progress(args.quiet))
    text = evaluation.markdown()
    return _write_evaluated(args, (out, evaluation.csv_writer()), report, plot, text, evaluation)


def _sweep_spec(args):
    overrides = _overrides_from_args(args)
    axes = tuple(parse_vary(v) for v in args.vary)
    return SweepSpec(model=args.model, axes=axes, overrides=tuple(sorted(overrides.items())), profile=args.profile,
                     method=args.method, jerk_max=args.jerk_max, duration=args.duration, after=args.after,
                     compiled=args.compiled)


def cmd_sweep(args):
    spec = _sweep_spec(args)
    try:  # the fixed part must be valid before any point runs ...
        spec.model_at({})
    except ParameterError:
        check_points(spec)  # ... unless every point completes it (a varied sheave_diameter, say)
    if args.resume and args.force:
        raise InputError("--resume and --force exclude each other: continue the file, or start it anew")
    out = _check_out(args, (".csv",)) if not args.resume else _check_sweep_out(args)
    plot = _check_out(args, (".png",), "--plot")
    _check_distinct(args, out=out, plot=plot)
    metric_unit(args.metric)
    if args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be >= 1")
    check_workers(args.workers, args.scheduler)
    check_points(spec)
    total = spec.size
    if not args.quiet:
        where = f"dask scheduler {args.scheduler}" if args.scheduler else (
            f"{args.workers} local processes" if args.workers > 1 else "in-process")
        print(f"sweep: {total} points ({' x '.join(f'{a.name}[{len(a.values)}]' for a in spec.axes)}), "
              f"{spec.profile} profile, {spec.method} method, {where}", file=sys.stderr)
    try:
        res = sweep(spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                    progress=SweepProgress(args.quiet), force=args.force)
    except KeyboardInterrupt:
        print(f"hoist-ocp: interrupted; the finished points are in {out}: rerun the same command with --resume",
              file=sys.stderr)
        return 130
    failed = [r for r in res.rows if r["status"] != "ok"]
    if plot:
        from .plots import plot_sweep

        commit([(plot, lambda fh: plot_sweep(res.rows, spec.names, args.metric, fh), "wb")])
    if not args.quiet:
        print(f"{out}: {len(res.rows)} points ({res.computed} computed now, {res.skipped} already there), "
              f"{len(failed)} failed, {res.wall_time:.1f} s", file=sys.stderr)
    for r in failed:
        print(f"hoist-ocp: point {r['point']} failed: {r['message']}", file=sys.stderr)
    return 1 if res.rows and len(failed) == len(res.rows) else 0


def _check_sweep_out(args):
    """--resume: the file may exist (it is continued), but must be a writable file in a writable directory."""
    return check_file(args.out, (".csv",), force=True, what="--out")


def cmd_codegen(args):
    p = _model_from_args(args)
    files = export_c(p, Path(args.out), force=args.force)
    if not args.quiet:
        size = sum((Path(args.out) / f).stat().st_size for f in files)
        print(f"{args.out}: {', '.join(files)} ({size / 1e6:.2f} MB; n = {p.n}, basis {p.basis}); "
              f"build with: make -C {args.out} (THREADS=0: the example plain C99, serial)", file=sys.stderr)
    return 0


def cmd_fmu(args):
    p = _model_from_args(args)
    out = _check_out(args, (".fmu",))
    _check_distinct(args, out=out)
    done = export_fmu(p, out, force=args.force, binary=args.binary)
    if not args.quiet:
        what = done.binary if done.binary is not None else f"none ({done.note})"
        print(f"{out}: FMI 2.0 Co-Simulation, n = {p.n}, basis {p.basis}, {out.stat().st_size / 1e6:.2f} MB, "
              f"binary: {what}", file=sys.stderr)
    return 0


def cmd_reproduce(args):
    from .reproduce import reproduce  # matplotlib only for this command

    reproduce(Path(args.out), quiet=args.quiet, force=args.force)
    return 0


def _common(sp, profile=True):
    sp.add_argument("--model", default="paper", help="model name in models/ or path to a .toml file")
    sp.add_argument("--swivel", type=float, default=None, help="swivel coefficient lam in [0, 1] (-); default: the model's")
    sp.add_argument("--modes", type=int, default=None, help="trial functions per field n (-); default: the model's")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a model field (repeatable)")
    if profile:
        sp.add_argument("--profile", default="trapezoid", help="trapezoid | scurve | FILE.csv (columns t, l[, v, a])")
        sp.add_argument("--jerk-max", type=float, default=SCURVE_JERK, help="jerk limit of the S-curve (m/s^3)")
    sp.add_argument("--quiet", action="store_true", help="no progress or summary on stderr")
    sp.add_argument("--force", action="store_true", help=FORCE_HELP)


def build_parser():
    """The argument parser of every subcommand (one function each)."""
    parser = OneLineParser(
        prog="hoist-ocp",
        description="Coupled longitudinal-torsional vibration of a cable-guided hoist (SI units).")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_simulate(sub)
    _add_frequencies(sub)
    _add_optimize(sub)
    _add_evaluate(sub)
    _add_codegen(sub)
    _add_fmu(sub)
    _add_sweep(sub)
    _add_reproduce(sub)
    return parser


def _add_simulate(sub):
    sim = sub.add_parser("simulate", help="simulate a hoisting trip and save the time series",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(sim)
    sim.add_argument("--method", choices=METHODS, default="fixed", help="integration path")
    sim.add_argument("--t-end", type=float, default=None, help="simulated time (s); default: the model's t_end")
    sim.add_argument("--dt", type=float, default=None, help="output step (s); default: the model's dt_out")
    sim.add_argument("--freeze-steps", type=int, default=None,
                     help="fixed: steps sharing the frozen reduced matrices and one factorisation (-); "
                          "default 4, 1 = per step (as the exported C step run alone)")
    sim.add_argument("--compiled", action=argparse.BooleanOptionalAction, default=None,
                     help="fixed: run the step loop and the model in C; idas: the DAE residual and Jacobian in C; "
                          "compiled with cc (or $CC), cached in ~/.cache/hoist_ocp (or $HOIST_OCP_CACHE); "
                          "the first run per discretisation compiles; default: automatic (compiled for n <= 12 "
                          "when a compiler is found, unless HOIST_OCP_COMPILED=0)")
    sim.add_argument("--max-order", type=int, default=None,
                     help="idas: largest BDF order 1-5; default 3 with Rayleigh damping (beta >= 1.5e-5 s), else 5")
    sim.add_argument("--rtol", type=float, default=RTOL, help="relative tolerance of idas and nullspace (-)")
    sim.add_argument("--atol-velocity", type=float, default=None,
                     help="idas: absolute tolerance of the velocities (m/s, rad/s); default: the absolute tolerance, "
                          "rtol * 1e-3; with --max-order 2 a loose one lets BDF damp the undamped model's high rope modes")
    sim.add_argument("--max-steps", type=int, default=MAX_STEPS, help="step limit of idas and nullspace (-), >= 1")
    sim.add_argument("--damping-ratio", type=float, default=None,
                     help="Rayleigh damping ratio (-) at the excitation frequency and 10x it; default: undamped")
    sim.add_argument("--check-convergence", action="store_true",
                     help="rerun with 1.5 n and 2 n modes and warn when a peak moves by more than 2 %%")
    sim.add_argument("--out", required=True, help="output file, .npz or .csv")
    sim.add_argument("--plot", default=None, help="also plot l/v, u1, theta1, theta(l,t) to this .png")
    sim.set_defaults(func=cmd_simulate)


def _add_frequencies(sub):
    fr = sub.add_parser("frequencies", help="natural frequencies against cable length (Campbell diagram)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(fr)
    fr.add_argument("--lengths", default="4:244:41", help="START:STOP:COUNT cable lengths (m)")
    fr.add_argument("--out", required=True, help="output .csv: columns l, f1, f2, ... (m, Hz)")
    fr.add_argument("--plot", default=None, help="Campbell diagram .png with the excitation frequency and crossings")
    fr.set_defaults(func=cmd_frequencies)


def _add_optimize(sub):
    op = sub.add_parser("optimize", help="optimal hoisting profile by direct collocation, verified by simulation",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(op, profile=False)
    op.add_argument("--duration", type=float, default=OcpOptions.duration,
                    help="trip time T (s); the initial guess with --free-time")
    op.add_argument("--free-time", action="store_true", help="optimise T too, with --time-weight")
    op.add_argument("--time-weight", type=float, default=None,
                    help="with --free-time: weight of T / T_guess in the objective (-); default 1")
    op.add_argument("--jerk-max", type=float, default=OcpOptions.jerk_max, help="jerk limit (m/s^3); 0: none")
    op.add_argument("--ocp-modes", type=int, default=OcpOptions.ocp_modes,
                    help="cable trial functions per field of the internal model")
    op.add_argument("--degree", type=int, default=OcpOptions.degree, help="collocation points per interval (Radau)")
    op.add_argument("--w-u", type=float, default=OcpOptions.w_u, help="weight of the dynamic-bounce term (-)")
    op.add_argument("--theta-max", type=float, default=None,
                    help="bound on |theta1| (|theta(l)| for swivel 0) at the collocation points (rad); default: none")
    op.add_argument("--hold", type=float, default=OcpOptions.hold,
                    help="seconds after arrival kept in the NLP (l held, excitation on), so the residual "
                         "vibration is optimised too (s; whole intervals; default %(default)s, 0: none)")
    op.add_argument("--w-hold", type=float, default=OcpOptions.w_hold,
                    help="factor on the torsion and bounce integrands over the hold (-; default %(default)s)")
    op.add_argument("--intervals", type=int, default=OcpOptions.intervals, help="collocation intervals")
    op.add_argument("--tol", type=float, default=OcpOptions.tol,
                    help="the NLP solver's convergence tolerance (-); a looser one is faster on some problems and "
                         "moves the answer on others (docs/planner.md)")
    op.add_argument("--solver", choices=OCP_SOLVERS, default=OcpOptions.solver,
                    help="NLP solver: ipopt, or fatrop (the stage structure declared, condensed like IPOPT's; fixed "
                         "duration, one scenario, no sheave-force bounds)")
    op.add_argument("--full-space", action="store_true",
                    help="the solver on the full NLP (collocation coordinates kept as variables) instead of the "
                         "condensed one (the default): the same optimum, slower")
    op.add_argument("--span", type=int, default=OcpOptions.span,
                    help="trip intervals per block of the condensed solve (the states inside a block eliminated "
                         "with it): the same optimum; default 1 for one scenario, 3 for several")
    op.add_argument("--mu-strategy", choices=MU_STRATEGIES, default=None,
                    help="IPOPT's barrier update (monotone: fewer iterations with a turning sheave, docs/planner.md); "
                         "default adaptive")
    op.add_argument("--compiled", action=argparse.BooleanOptionalAction, default=None,
                    help="the collocation point's residual and derivatives in C (condensed solve only; cached in "
                         "~/.cache/hoist_ocp or $HOIST_OCP_CACHE); default: from 1000 collocation points on when a "
                         "compiler is found, unless HOIST_OCP_COMPILED=0")
    op.add_argument("--line-search", choices=LINE_SEARCHES, default=None,
                    help="IPOPT's line search: its filter, or the Chen-Goldfarb penalty function; default cg-penalty "
                         "under a turning sheave (a third of the filter's iterations there, docs/planner.md), else filter")
    op.add_argument("--force-max", type=float, default=None,
                    help="bound on the sheave force of the internal model at every collocation point (N); default: none")
    op.add_argument("--force-min", type=float, default=None,
                    help="lower bound on the sheave force (N), e.g. > 0 against a slack rope; default: none")
    op.add_argument("--warm-start", default=None, metavar="P.csv|S.npz",
                    help="start from this plan (an optimize --out of the same trip time, e.g. for another payload, "
                         "or its --solution, which adds the multipliers) instead of the S-curve (with "
                         "--scenario/--scenarios: in every scenario)")
    op.add_argument("--warm-max-iter", type=int, default=OcpOptions.warm_max_iter, metavar="N",
                    help="iterations the --warm-start solve may take; one that fails or needs more is solved again "
                         "from the S-curve (default %(default)s; 0: no second solve, the failure is an error)")
    op.add_argument("--solution", default=None, metavar="S.npz",
                    help="also save the whole solution (.npz: profile, predictions, the NLP's primal-dual point) "
                         "for --warm-start")
    _add_scenario_options(op)
    op.add_argument("--robust", choices=ROBUST_MODES, default=None,
                    help="with scenarios: minimise the worst scenario's objective, or the mean; default worst")
    op.add_argument("--robust-start", choices=ROBUST_STARTS, default=None,
                    help="with scenarios and no --warm-start: start from the S-curve (default) or from the first "
                         "scenario's own optimum, planned first (fewer iterations at times, but it may lead to "
                         "another local optimum: docs/planner.md)")
    op.add_argument("--out", required=True, help="profile .csv: t, l, v, a, jerk every 0.01 s")
    op.add_argument("--report", default=None, help="metrics table .md (trapezoid, S-curve, optimized)")
    op.add_argument("--plot", default=None, help=".png: profiles and u1, theta1 side by side "
                                                 "(with scenarios: the metrics per scenario)")
    op.set_defaults(func=cmd_optimize)


def _add_evaluate(sub):
    ev = sub.add_parser("evaluate", help="a profile's metrics in several scenarios, each against its own trapezoid",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(ev)
    _add_scenario_options(ev)
    ev.add_argument("--after", type=float, default=planning.AFTER_ARRIVAL, help="time simulated after arrival (s)")
    ev.add_argument("--out", required=True, help="table .csv: every metric per scenario and profile, absolute and "
                                                 "as %% of the scenario's trapezoid; worst-case rows last")
    ev.add_argument("--report", default=None, help="markdown table .md (the profile's targets per scenario)")
    ev.add_argument("--plot", default=None, help=".png: the target metrics per scenario, %% of the trapezoid")
    where = ev.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, help="local worker processes")
    where.add_argument("--scheduler", default=None, help="address of a running dask.distributed scheduler")
    ev.set_defaults(func=cmd_evaluate)


def _add_codegen(sub):
    cg = sub.add_parser("codegen", help="export the dynamics as self-contained C99 sources",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(cg, profile=False)
    cg.add_argument("--out", required=True, help="output directory (created; refused if not empty; with --force "
                                                 "its own files replaced, refused if it holds anything else)")
    cg.set_defaults(func=cmd_codegen)


def _add_fmu(sub):
    fm = sub.add_parser("fmu", help="export the dynamics as an FMI 2.0 Co-Simulation FMU (input: the acceleration)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(fm, profile=False)
    fm.add_argument("--out", required=True, help="the .fmu file (refused if it exists, unless --force)")
    fm.add_argument("--binary", action=argparse.BooleanOptionalAction, default=True,
                    help="build binaries/<platform>/hoist.so with cc (or $CC); without a compiler, or with "
                         "--no-binary, the FMU carries its sources only")
    fm.set_defaults(func=cmd_fmu)


def _add_sweep(sub):
    sw = sub.add_parser("sweep", help="profile metrics over a grid of model parameters (in-process, processes, dask)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(sw, profile=False)
    sw.add_argument("--vary", action="append", required=True, metavar="NAME=V1,V2|NAME=START:STOP:COUNT",
                    help="a varied model field (repeatable; the grid is the product; the last varies fastest)")
    sw.add_argument("--profile", choices=SWEEP_PROFILES, default="trapezoid",
                    help="the profile at each point, built for that point's limits")
    sw.add_argument("--method", choices=METHODS, default="fixed", help="integration path")
    sw.add_argument("--jerk-max", type=float, default=SCURVE_JERK,
                    help="jerk limit of the S-curve (m/s^3); --profile optimize plans with optimize's own limit")
    sw.add_argument("--duration", type=float, default=None,
                    help="trip time (s) of scurve/optimize; default: shortest S-curve, trapezoid time + 2 s")
    sw.add_argument("--after", type=float, default=planning.AFTER_ARRIVAL, help="time simulated after arrival (s)")
    sw.add_argument("--compiled", action=argparse.BooleanOptionalAction, default=None,
                    help="simulate compiled to C (fixed, idas; see simulate --compiled): one compilation per "
                         "discretisation, shared by all points; default: automatic, as simulate's")
    sw.add_argument("--out", required=True, help="output .csv, one row per point, appended as points complete")
    sw.add_argument("--resume", action="store_true", help="continue --out: compute only the points not in it "
                                                          "(the file must hold this same sweep)")
    sw.add_argument("--plot", default=None, help=".png: heat map over the first two varied fields, lines for one")
    sw.add_argument("--metric", default="peak_theta1", help=f"metric of the plot: {', '.join(SWEEP_METRICS)}")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, help="local worker processes")
    where.add_argument("--scheduler", default=None,
                       help="address of a running dask.distributed scheduler (pip install 'hoist_ocp[distributed]')")
    sw.set_defaults(func=cmd_sweep)


def _add_reproduce(sub):
    rp = sub.add_parser("reproduce", help="the paper's Figs. 2-7 and a summary table",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    rp.add_argument("--out", required=True, help="output directory (created; files fig2.png ... fig7.png, summary.md)")
    rp.add_argument("--quiet", action="store_true", help="no progress on stderr")
    rp.add_argument("--force", action="store_true", help=FORCE_HELP)
    rp.set_defaults(func=cmd_reproduce)

class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors in one line (and where to find the usage)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class StderrHandler(logging.Handler):
    """The library's log records (its progress) as lines on the current stderr, each in one write;
    warnings marked as the command's other warnings are."""

    def emit(self, record):
        prefix = "hoist-ocp: warning: " if record.levelno >= logging.WARNING else ""
        sys.stderr.write(prefix + self.format(record) + "\n")
        sys.stderr.flush()


@contextlib.contextmanager
def progress_on_stderr(show: bool):
    """While a command runs, the ``hoist_ocp`` loggers' INFO records (the planner's iterations) on
    stderr, or with ``show`` False (``--quiet``) their warnings only."""
    logger, handler = logging.getLogger("hoist_ocp"), StderrHandler()
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO if show else logging.WARNING)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"hoist-ocp: warning: {message}", file=sys.stderr)


def main(argv=None):
    """Run the command line; returns the exit status (0 success, 1 failure, 2 bad input, 130
    interrupted). Errors are one line on stderr; ``HOIST_OCP_DEBUG=1`` shows the traceback of an
    unexpected one."""
    parser = build_parser()
    args = parser.parse_args(join_negative_numbers(sys.argv[1:] if argv is None else list(argv)))
    with warnings.catch_warnings(), progress_on_stderr(not getattr(args, "quiet", False)):
        warnings.showwarning = _show_warning
        try:
            return args.func(args)
        except (InputError, ValueError, FileNotFoundError) as exc:  # ParameterError, ProfileError, OutputError
            hint = " (--force replaces it)" if getattr(exc, "needs_force", False) else ""
            print(f"hoist-ocp: error: {_first_line(exc)}{hint}", file=sys.stderr)
            return 2
        except OcpError as exc:
            print(f"hoist-ocp: solver failed: {_first_line(exc)}", file=sys.stderr)
            return 1
        except SimulationError as exc:
            print(f"hoist-ocp: solver failed (status {exc.status or 'unknown'}) at simulated time "
                  f"t = {exc.t_reached:g} s: {_first_line(exc)}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("hoist-ocp: interrupted; no output written", file=sys.stderr)
            return 130
        except (OSError, RuntimeError, MemoryError) as exc:  # the system or a library failed
            print(f"hoist-ocp: failed: {type(exc).__name__}: {_first_line(exc)}", file=sys.stderr)
            return 1
        except Exception as exc:  # a defect: one line, the traceback on request
            if os.environ.get("HOIST_OCP_DEBUG"):
                raise
            print(f"hoist-ocp: internal error: {type(exc).__name__}: {_first_line(exc)} (HOIST_OCP_DEBUG=1 shows "
                  "the traceback; please report it)", file=sys.stderr)
            return 1


#: A number with a minus sign (argparse takes "-1e9" for an option unless it follows "=").
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


def join_negative_numbers(argv: list) -> list:
    """``--option -1e9`` as ``--option=-1e9``: an option's value may be a negative number in any
    notation (argparse alone accepts only ``-1`` and ``-0.5`` as values)."""
    out = []
    for token in argv:
        if out and NEGATIVE_NUMBER.match(token) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def _first_line(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
