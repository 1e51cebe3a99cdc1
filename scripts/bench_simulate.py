"""Simulation speed benchmark: hoist_ocp's three paths against a hand-written numpy/scipy baseline.

Usage:
    python scripts/bench_simulate.py [--modes 10] [--t-end 50] [--repeat 5] [--json FILE]
                                     [--scaling 5 10 20 30] [--skip-slow] [--only TEXT ...] [--defaults]

First a table of what a user gets without options (``--defaults``: that table alone): the default
Python call and the default CLI call in fresh processes after one warm-up run, and ``method="idas"``
at its defaults, each against its target.

Every row runs in its own subprocess (so its peak resident memory is its own), builds the model
once (build time reported apart), warms up, then times ``--repeat`` integrations and reports the
median. Accuracy: peaks of u1 and theta1 and the whole u1(t) trace against a converged reference
(fixed-step Radau IIA at 1 ms), computed once and cached in scripts/.cache/.
Rows slower than about 30 s per run are timed once (``slow``), and left out with ``--skip-slow``.
``compiled`` rows (``simulate(..., compiled=True)``: for ``fixed`` the step loop in C and the other
Functions compiled, for ``idas`` the DAE and its Jacobian compiled)
compile into a fresh temporary cache: their build time includes the compilation, and the time to load
the cached objects again is shown beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache"


def _case(modes, t_end, damping=0.0):
    import hoist_ocp as ho
    from hoist_ocp.analysis import rayleigh_damping

    p = ho.load_model("paper", n=modes, lam=0.5, basis="paper")
    if damping:
        p = rayleigh_damping(p, damping)
    return p, ho.trapezoid_profile(p)


def reference(modes, t_end, damping=0.0):
    """u1, theta1 of the converged reference for the same model (cached)."""
    import hoist_ocp as ho

    CACHE.mkdir(exist_ok=True)
    path = CACHE / f"ref_n{modes}_t{t_end:g}_z{damping:g}.npz"
    if not path.exists():
        p, prof = _case(modes, t_end, damping)
        r = ho.simulate(p, prof, t_end=t_end, dt_out=0.01, method="fixed", dt=0.001)
        np.savez(path, t=r.t, u1=r.u1, theta1=r.theta1)
    d = np.load(path)
    return d["u1"], d["theta1"]


def run_row(spec):
    """Executed in the child process: build, warm up, time; returns the row as a dict."""
    import hoist_ocp as ho

    modes, t_end, repeat = spec["modes"], spec["t_end"], spec["repeat"]
    p, prof = _case(modes, t_end, spec.get("damping", 0.0))
    kind = spec["kind"]
    t0 = time.perf_counter()
    steps = None
    if kind == "hoist_ocp":
        model = ho.model_for(p)  # symbolic model and its Functions
        cached_load = None
        if spec.get("options", {}).get("compiled"):
            # the row's build includes compiling into a fresh cache (the first run of a discretisation);
            # loading the cached objects again (generate, hash, load) is timed apart
            from hoist_ocp.simulation import compiled as _compiled
            from hoist_ocp.simulation.idas import compiled_dae_of

            os.environ["HOIST_OCP_CACHE"] = tempfile.mkdtemp(prefix="hoist_ocp_bench_")
            # fixed: the Functions and the C step loop, compiled in parallel; idas: the DAE and its Jacobian
            prepare = _compiled.compiled_model if spec["method"] == "fixed" else compiled_dae_of
            prepare(model)
            build = time.perf_counter() - t0
            t1 = time.perf_counter()
            _compiled._LOADED.clear()  # as a new process would: generate, hash, find in the cache, load
            prepare(model)
            cached_load = time.perf_counter() - t1
        else:
            build = time.perf_counter() - t0

        def once():
            # uncompiled unless the row says so (simulate's default compiles automatically)
            options = {"compiled": False, **spec.get("options", {})}
            r = ho.simulate(p, prof, t_end=t_end, dt_out=0.01, method=spec["method"], **options)
            st = r.stats
            return r.u1, r.theta1, st.get("nsteps", st.get("steps"))
    else:
        sys.path.insert(0, str(HERE / "baselines"))
        import paper_numpy as pn

        base = pn.PaperModel(p, modes)
        build = time.perf_counter() - t0
        ind = base.ind
        from hoist_ocp.simulation import TimeGrid  # only for the output grid, as the paths use

        t_out = TimeGrid.build(prof, t_end, 0.01).t
        t_out = t_out[np.isclose((t_out / 0.01) - np.round(t_out / 0.01), 0, atol=1e-6)]

        def outputs(qi):
            q = np.zeros((qi.shape[0], base.N))
            q[:, ind] = qi
            theta = qi[:, [ind.index(i) for i in range(base.n, 2 * base.n)]]
            u = qi[:, [ind.index(i) for i in range(base.n)]]
            return u @ base.U1, p.lam * theta @ base.U1

        def once():
            if kind == "trapezoid":
                ts, qs = pn.trapezoid_baseline(base, prof, t_end, spec["dt"])
                sel = np.searchsorted(ts, t_out - 1e-9)
                u1, th1 = outputs(qs[sel])
                return u1, th1, len(ts) - 1
            qi, st = pn.solve_ivp_baseline(base, prof, t_end, t_out, method=kind, rtol=spec["rtol"],
                                           atol=spec["atol"])
            u1, th1 = outputs(qi)
            return u1, th1, int(st["njev"])

    if not spec.get("slow"):
        once()  # warm-up (the slow rows are timed once, cold)
    times = []
    for _ in range(repeat):
        s = time.perf_counter()
        u1, th1, steps = once()
        times.append(time.perf_counter() - s)
    if kind == "hoist_ocp" and cached_load is not None:
        shutil.rmtree(os.environ["HOIST_OCP_CACHE"], ignore_errors=True)
    ref_u1, ref_th1 = reference(modes, t_end, spec.get("damping", 0.0))
    m = min(len(u1), len(ref_u1))
    peak = np.abs(ref_u1).max()
    return {
        "build_s": build, "median_s": statistics.median(times), "runs": len(times),
        "steps": None if steps is None else int(steps), "t_end": t_end,
        "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "u1_peak_err": abs(np.abs(u1).max() / peak - 1),
        "theta1_peak_err": abs(np.abs(th1).max() / np.abs(ref_th1).max() - 1),
        "u1_trace_err": float(np.abs(u1[:m] - ref_u1[:m]).max() / peak),
        "cached_load_s": cached_load if kind == "hoist_ocp" else None,
    }


def rows(modes, t_end, repeat, scaling, skip_slow, ivp_t_end=2.0):
    out = [
        ("fixed dt=0.01", dict(kind="hoist_ocp", method="fixed", options={"dt": 0.01})),
        ("fixed dt=0.01, matrices per step (freeze 1)", dict(kind="hoist_ocp", method="fixed",
                                                             options={"dt": 0.01, "freeze_steps": 1})),
        ("fixed dt=0.01, freeze 8", dict(kind="hoist_ocp", method="fixed", options={"dt": 0.01, "freeze_steps": 8})),
        ("fixed dt=0.01, compiled", dict(kind="hoist_ocp", method="fixed", options={"dt": 0.01, "compiled": True})),
        ("fixed dt=0.005", dict(kind="hoist_ocp", method="fixed", options={"dt": 0.005})),
        ("idas 1% Rayleigh", dict(kind="hoist_ocp", method="idas", damping=0.01, options={"rtol": 1e-6, "atol": 1e-8})),
        ("idas 1% Rayleigh, compiled", dict(kind="hoist_ocp", method="idas", damping=0.01,
                                            options={"rtol": 1e-6, "atol": 1e-8, "compiled": True})),
        # the damped row's target names no tolerance: the same at a tenth of the accuracy, for the trade
        ("idas 1% Rayleigh, compiled, rtol=1e-5", dict(kind="hoist_ocp", method="idas", damping=0.01,
                                                       options={"rtol": 1e-5, "atol": 1e-7, "compiled": True})),
        # undamped, with the high rope modes left to BDF2's damping (a loose velocity tolerance, see
        # simulate's atol_velocity) instead of resolved: the tolerance tightened for the slow modes
        ("idas undamped, order 2, rtol=2e-7, atol_velocity=1e-3, compiled",
         dict(kind="hoist_ocp", method="idas", options={"rtol": 2e-7, "atol": 2e-10, "atol_velocity": 1e-3,
                                                        "max_order": 2, "compiled": True})),
        ("numpy trapezoid dt=2ms", dict(kind="trapezoid", dt=0.002)),
    ]
    slow = [
        ("idas undamped rtol=1e-6", dict(kind="hoist_ocp", method="idas", options={"rtol": 1e-6, "atol": 1e-9})),
        ("idas undamped rtol=1e-6, compiled", dict(kind="hoist_ocp", method="idas",
                                                   options={"rtol": 1e-6, "atol": 1e-9, "compiled": True})),
        ("nullspace rtol=1e-6", dict(kind="hoist_ocp", method="nullspace", options={"rtol": 1e-6, "atol": 1e-9})),
        # scipy's solve_ivp takes minutes per simulated second here: timed over a shorter horizon
        (f"solve_ivp LSODA, first {min(t_end, ivp_t_end):g} s", dict(kind="LSODA", rtol=1e-6, atol=1e-9,
                                                                   t_end=min(t_end, ivp_t_end))),
        (f"solve_ivp BDF, first {min(t_end, ivp_t_end):g} s", dict(kind="BDF", rtol=1e-6, atol=1e-9,
                                                                 t_end=min(t_end, ivp_t_end))),
    ]
    for n in scaling:
        if n == modes:
            continue
        out.append((f"fixed dt=0.01, n={n}", dict(kind="hoist_ocp", method="fixed", options={"dt": 0.01}, modes=n)))
        out.append((f"fixed dt=0.01, compiled, n={n}", dict(kind="hoist_ocp", method="fixed",
                                                            options={"dt": 0.01, "compiled": True}, modes=n)))
    if not skip_slow:
        out += [(name, dict(spec, repeat=1, slow=True)) for name, spec in slow]
        out += [(f"idas 1% Rayleigh, n={n}", dict(kind="hoist_ocp", method="idas", damping=0.01, repeat=1, slow=True,
                                                  options={"rtol": 1e-6, "atol": 1e-8}, modes=n))
                for n in scaling if n != modes]
    for name, spec in out:
        spec.setdefault("modes", modes)
        spec.setdefault("t_end", t_end)
        spec.setdefault("repeat", repeat)
    return out


#: What a user gets without options: (row, target (s), command run in a fresh process). The Python
#: calls print the seconds of the ``simulate`` call alone (model build and loading included); the
#: CLI rows are timed as whole processes.
DEFAULT_CALLS = (
    ("Python: ho.simulate(p, prof), paper basis", 1.0,
     "import hoist_ocp as ho, time; p = ho.load_model('paper', basis='paper'); prof = ho.trapezoid_profile(p); "
     "s = time.perf_counter(); ho.simulate(p, prof); print(time.perf_counter() - s)"),
    ("Python: ho.simulate(p, prof), default model", 1.0,
     "import hoist_ocp as ho, time; p = ho.load_model('paper'); prof = ho.trapezoid_profile(p); "
     "s = time.perf_counter(); ho.simulate(p, prof); print(time.perf_counter() - s)"),
    ("CLI: hoist-ocp simulate --set basis=paper --out F", 1.0, ["simulate", "--set", "basis=paper"]),
    ("CLI: hoist-ocp simulate --out F (default model)", 1.0, ["simulate"]),
)
IDAS_DEFAULT = ("import hoist_ocp as ho, time, json; p = ho.load_model('paper', basis='paper'); "
                "prof = ho.trapezoid_profile(p); ho.simulate(p, prof, t_end=0.2, method='idas'); "
                "s = time.perf_counter(); r = ho.simulate(p, prof, method='idas'); w = time.perf_counter() - s; "
                "print(json.dumps([w, r.u1.tolist(), r.stats.get('compiled')]))")


def default_calls_table(repeat):
    """The default calls, each in fresh processes after one warm-up run (the disk cache of compiled
    code then holds this discretisation: "after the first build"): median wall time against target."""
    lines = ["| default call (paper case, 50 s) | median (s) | runs | target (s) | met |", "|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "run.npz")
        for name, target, call in DEFAULT_CALLS:
            times = []
            for k in range(repeat + 1):
                s = time.perf_counter()
                if isinstance(call, str):
                    proc = subprocess.run([sys.executable, "-c", call], capture_output=True, text=True, check=True)
                    took = float(proc.stdout.strip().splitlines()[-1])
                else:
                    subprocess.run([sys.executable, "-m", "hoist_ocp.cli", *call, "--out", out, "--force", "--quiet"],
                                   check=True)
                    took = time.perf_counter() - s
                if k:  # the first run warms the cache
                    times.append(took)
            med = statistics.median(times)
            lines.append(f"| {name} | {med:.3f} | {len(times)} | {target:g} | {'yes' if med <= target else 'NO'} |")
        proc = subprocess.run([sys.executable, "-c", IDAS_DEFAULT], capture_output=True, text=True, check=True)
        wall, u1, compiled = json.loads(proc.stdout.strip().splitlines()[-1])
        ref_u1, _ = reference(10, 50.0)
        u1 = np.asarray(u1)
        m = min(len(u1), len(ref_u1))
        err = float(np.abs(u1[:m] - ref_u1[:m]).max() / np.abs(ref_u1).max())
        lines.append(f"| Python: method='idas' at its defaults (compiled: {compiled}), u1 trace err {err:.1e} "
                     f"(target 2e-3) | {wall:.2f} | 1 | 10 | {'yes' if wall <= 10 and err <= 2e-3 else 'NO'} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, default=10)
    ap.add_argument("--t-end", type=float, default=50.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scaling", type=int, nargs="*", default=[5, 10, 20, 30])
    ap.add_argument("--skip-slow", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--only", nargs="*", default=None, metavar="TEXT",
                    help="run only the rows whose name contains one of these texts (e.g. compiled)")
    ap.add_argument("--defaults", action="store_true",
                    help="only the table of the default calls (Python and CLI, fresh processes) against their targets")
    ap.add_argument("--row", default=None, help=argparse.SUPPRESS)  # child modes
    ap.add_argument("--reference", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.reference:
        spec = json.loads(args.reference)
        reference(spec["modes"], spec["t_end"], spec.get("damping", 0.0))
        return 0
    if args.row:
        print(json.dumps(run_row(json.loads(args.row))))
        return 0
    if args.defaults or args.only is None:
        subprocess.run([sys.executable, __file__, "--reference", json.dumps({"modes": 10, "t_end": 50.0})], check=True)
        print(default_calls_table(args.repeat) + "\n")
        if args.defaults:
            return 0
    table = []
    for name, spec in rows(args.modes, args.t_end, args.repeat, args.scaling, args.skip_slow):
        if args.only is not None and not any(text in name for text in args.only):
            continue
        print(f"running {name} ...", file=sys.stderr, flush=True)
        # The reference is computed (and cached) in a child too: a child forked from a large parent
        # would report the parent's resident memory as its own peak.
        subprocess.run([sys.executable, __file__, "--reference", json.dumps(spec)], check=True)
        proc = subprocess.run([sys.executable, __file__, "--row", json.dumps(spec)], capture_output=True, text=True)
        if proc.returncode:
            row = {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
        else:
            row = json.loads(proc.stdout.strip().splitlines()[-1])
        table.append(dict(name=name, n=spec["modes"], **row))
        print(f"  {json.dumps(table[-1])}", file=sys.stderr, flush=True)
    machine = f"{platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}"
    print(f"Paper case (λ = 0.5, paper basis, trapezoid, {args.t_end:g} s, output 0.01 s); {machine}\n")
    print("| row | n | simulated (s) | build (s) | integration, median (s) | runs | steps / Jacobians | peak RSS (MB) | "
          "u1 peak err | θ1 peak err | u1 trace err |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in table:
        if "error" in r:
            print(f"| {r['name']} | {r['n']} | failed: {r['error']} |||||||")
            continue
        build = f"{r['build_s']:.2f}" + (f" (cached: {r['cached_load_s']:.2f})" if r.get("cached_load_s") else "")
        print(f"| {r['name']} | {r['n']} | {r['t_end']:g} | {build} | {r['median_s']:.3f} | {r['runs']} | {r['steps']} | "
              f"{r['peak_rss_MB']:.0f} | {r['u1_peak_err']:.2e} | {r['theta1_peak_err']:.2e} | {r['u1_trace_err']:.2e} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine, "rows": table}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
