"""Speed of the C export: per-call time of the exported step and ODE right-hand side in C against
the same CasADi Functions called from Python, and the whole 50 s paper simulation in C.

Usage: python scripts/bench_codegen.py [--modes 10] [--repeat 5] [--json FILE]
Needs a C compiler (cc) and POSIX threads (the example's default build). The one-thread rows are the
example built without HOIST_THREADS (plain C99, serial), the two-thread rows the Makefile's build.
Prints a markdown table; the export and build go to scripts/.cache/. The C program is timed as a
whole process (start, CSV to /dev/null), median of at least 15 runs.
"""

import argparse
import json
import platform
import shutil
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

import hoist_ocp as ho
from hoist_ocp.simulation.radau import FREEZE_STEPS
from hoist_ocp.export.codegen import export_functions
from hoist_ocp.simulation.cstep import step_function
from hoist_ocp.model import physical_vector

BENCH_C = r"""
#include <stdio.h>
#include <time.h>
#include "hoist.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(void) {
    static hoist_work work;
    static hoist_factor factor;
    double xi[HOIST_N_XI] = {0}, out[HOIST_N_XI], drive4[20], h = 0.01, phys[HOIST_N_PHYS] = {%PHYS%};
    int k, reps = 2000;
    double t0, t_step, t_ode, t_factor, t_apply;
    for (k = 0; k < 4; ++k) { drive4[5*k] = 120.0; drive4[5*k+1] = 6.0; drive4[5*k+2] = 0.0;
                              drive4[5*k+3] = 0.01; drive4[5*k+4] = -0.1; }
    for (k = 0; k < HOIST_N_XI; ++k) xi[k] = 1e-4 * (k %% 7);
    t0 = now(); for (k = 0; k < reps; ++k) hoist_step_eval(xi, &h, drive4, phys, out, &factor, &work); t_step = (now() - t0) / reps;
    t0 = now(); for (k = 0; k < reps; ++k) hoist_ode_eval(xi, drive4, phys, out, &work); t_ode = (now() - t0) / reps;
    t0 = now(); for (k = 0; k < reps; ++k) hoist_step_factor(&h, drive4, phys, &factor, &work); t_factor = (now() - t0) / reps;
    t0 = now(); for (k = 0; k < reps; ++k) hoist_step_apply(&factor, xi, drive4 + 5, phys, out, &work); t_apply = (now() - t0) / reps;
    printf("%.9g %.9g %.9g %.9g\n", t_step, t_ode, t_factor, t_apply);
    return 0;
}
""".replace("%%", "%")


def median_time(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("bench_codegen: no C compiler (cc) on PATH")
    p = ho.load_model("paper", n=args.modes)
    out = Path(__file__).resolve().parent / ".cache" / f"codegen_n{args.modes}"
    t0 = time.perf_counter()
    files = ho.export_c(p, out, force=True)
    t_export = time.perf_counter() - t0
    size = {f: (out / f).stat().st_size for f in files}
    t0 = time.perf_counter()
    subprocess.run(["make", "-C", str(out), f"CC={cc}", "example"], check=True, capture_output=True)
    t_build = time.perf_counter() - t0
    phys = physical_vector(p)
    (out / "bench_main.c").write_text(BENCH_C.replace("%PHYS%", ", ".join(repr(float(x)) for x in phys)))
    subprocess.run([cc, "-O2", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-o", str(out / "bench"),
                    str(out / "bench_main.c"), str(out / "hoist.o"), str(out / "hoist_model.o"), "-lm"],
                   check=True, capture_output=True)
    c_step, c_ode, c_factor, c_apply = (
        float(x) for x in subprocess.run([str(out / "bench")], capture_output=True, text=True, check=True).stdout.split())
    # the serial build of the example (no HOIST_THREADS): its CSV must be the threaded one's, byte for byte
    subprocess.run([cc, "-O2", "-Wall", "-Werror", "-std=c99", "-o", str(out / "example_serial"),
                    str(out / "example_main.c"), str(out / "hoist.o"), str(out / "hoist_model.o"), "-lm"], check=True)
    serial_csv = subprocess.run([str(out / "example_serial")], capture_output=True, check=True).stdout
    for threads in ("1", "2"):
        csv = subprocess.run([str(out / "example"), str(p.t_end), str(p.dt_out), str(FREEZE_STEPS), threads],
                             capture_output=True, check=True).stdout
        if csv != serial_csv:
            raise SystemExit(f"bench_codegen: the example on {threads} thread(s) differs from the serial build")
    reps = max(args.repeat, 15)

    def program(*argv):
        return median_time(lambda: subprocess.run([str(out / argv[0]), *argv[1:]], stdout=subprocess.DEVNULL,
                                                  check=True), reps)

    case = (str(p.t_end), str(p.dt_out))
    c_sim = program("example_serial")
    c_sim1 = program("example_serial", *case, "1")
    c_sim2 = program("example", *case, str(FREEZE_STEPS), "2")
    c_sim21 = program("example", *case, "1", "2")
    fns = {f.name(): f for f in export_functions(ho.model_for(p))}
    fns["hoist_step"] = step_function(ho.model_for(p))  # the CasADi Function a Python user calls
    xi = 1e-4 * (np.arange(2 * ho.model_for(p).n_reduced) % 7)
    drive = np.array([120.0, 6.0, 0.0, 0.01, -0.1])
    drive4 = np.tile(drive[:, None], (1, 4))

    def per_call(fn, argv, reps=200):
        return median_time(lambda: [fn.call(argv) for _ in range(reps)], args.repeat) / reps

    py_step = per_call(fns["hoist_step"], [xi, 0.01, drive4, phys])
    py_ode = per_call(fns["hoist_ode"], [xi, drive, phys])
    py_sim = median_time(lambda: ho.simulate(p, ho.trapezoid_profile(p), method="fixed"), args.repeat)
    py_sim1 = median_time(lambda: ho.simulate(p, ho.trapezoid_profile(p), method="fixed", freeze_steps=1), args.repeat)
    k = FREEZE_STEPS
    rows = [
        ("hoist_step (factor + apply), one call", c_step, py_step),
        ("hoist_step_factor, once per block", c_factor, float("nan")),
        ("hoist_step_apply, every step", c_apply, float("nan")),
        ("hoist_ode, one call", c_ode, py_ode),
        (f"paper case, 50 s at dt = 0.01 s (5,000 steps, CSV out), blocks of {k} steps, one thread", c_sim, py_sim),
        ("the same, matrices per step (freeze 1), one thread", c_sim1, py_sim1),
        (f"paper case, blocks of {k} steps, two threads (factorised ahead)", c_sim2, py_sim),
        ("the same, matrices per step (freeze 1), two threads", c_sim21, py_sim1),
    ]
    print(f"C export, n = {args.modes} (basis {p.basis}), {platform.processor() or platform.machine()}, "
          f"{platform.python_version()}; export {t_export:.2f} s, build (cc -O2) {t_build:.1f} s; "
          f"sources {sum(size.values()) / 1e6:.2f} MB ({', '.join(f'{k} {v / 1e3:.0f} kB' for k, v in size.items())})\n")
    print("| what | C | Python (CasADi Function / ho.simulate fixed) | speed-up |")
    print("|---|---|---|---|")
    for name, c, py in rows:
        if np.isnan(py):
            print(f"| {name} | {c * 1e3:.3f} ms | | |")
        else:
            print(f"| {name} | {c * 1e3:.3f} ms | {py * 1e3:.3f} ms | {py / c:.1f}x |")
    target = 0.050

    def verdict(t):
        return f"{'met' if t <= target else 'NOT met'} ({t * 1e3:.0f} ms)"

    print(f"\nTarget: the C simulation of the paper case in <= {target * 1e3:.0f} ms (process start and CSV "
          f"included): two threads {verdict(c_sim2)}; one thread {verdict(c_sim)}.")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "export_s": t_export, "build_s": t_build,
                                               "sizes": size}, indent=1))


if __name__ == "__main__":
    main()
