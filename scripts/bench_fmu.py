"""FMU benchmark: the cost of fmi2DoStep of the exported FMU on one core, against the communication step.

Usage: python scripts/bench_fmu.py [--modes 10 20] [--step 0.01] [--t-end 50] [--repeats 3]

The paper case (trapezoid, fixed excitation) driven tick by tick through FMPy's FMU2Slave: per
communication step set the acceleration, fmi2DoStep, read all outputs. Each call is timed with
perf_counter around the ctypes call (the Python call's few microseconds included: an upper bound on
the C's own cost; Python's garbage collector off while timing). The process is pinned to one core where the OS allows it. Prints a markdown
table: per n the median, 99th percentile and worst fmi2DoStep and outputs read, and the worst as a
share of the communication step (the target: <= 10 % of 10 ms at n = 10).
"""

import argparse
import gc
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks

import hoist_ocp as ho


def run_once(path, unzipped, accelerations, H):
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="bench")
    quiet = fmi2CallbackLoggerTYPE(lambda *args: None)  # the paper case's slack-rope warning is not timed
    callbacks = fmi2CallbackFunctions(logger=quiet, allocateMemory=defaultCallbacks.allocateMemory,
                                      freeMemory=defaultCallbacks.freeMemory)
    s.instantiate(callbacks=callbacks)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["step"]], [H])
    s.exitInitializationMode()
    steps, reads = np.empty(len(accelerations)), np.empty(len(accelerations))
    gc.disable()  # Python's collector must not pause inside a timed call: the C's cost is measured
    for k, a in enumerate(accelerations):
        s.setReal([vr["a"]], [float(a)])
        t0 = time.perf_counter()
        s.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        t1 = time.perf_counter()
        s.getReal(outs)
        steps[k], reads[k] = t1 - t0, time.perf_counter() - t1
    gc.enable()
    s.terminate()
    s.freeInstance()
    return steps, reads


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, nargs="*", default=[10])
    ap.add_argument("--step", type=float, default=0.01, help="communication step = internal step (s)")
    ap.add_argument("--t-end", type=float, default=50.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores (pinned to one), Python {platform.python_version()}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; communication step {args.step * 1e3:g} ms, "
          f"{args.t_end:g} s, {args.repeats} runs\n")
    print("| n | export (s) | fmi2DoStep median (µs) | p99 (µs) | worst (µs) | worst / step | outputs read median (µs) | worst (µs) |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.modes:
            p = ho.load_model("paper", n=n)
            path = Path(tmp) / f"hoist{n}.fmu"
            t0 = time.perf_counter()
            ho.export_fmu(p, path)
            built = time.perf_counter() - t0
            unzipped = extract(str(path))
            count = int(round(args.t_end / args.step))
            acc = ho.trapezoid_profile(p).evaluate(np.arange(count) * args.step + 0.5 * args.step)[2]
            runs = [run_once(path, unzipped, acc, args.step) for _ in range(args.repeats)]
            steps = np.concatenate([r[0] for r in runs]) * 1e6
            reads = np.concatenate([r[1] for r in runs]) * 1e6
            print(f"| {n} | {built:.1f} | {np.median(steps):.0f} | {np.percentile(steps, 99):.0f} | {steps.max():.0f} | "
                  f"{steps.max() / (args.step * 1e6):.1%} | {np.median(reads):.0f} | {reads.max():.0f} |")


if __name__ == "__main__":
    main()
