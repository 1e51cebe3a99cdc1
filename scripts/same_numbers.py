"""The same numbers before and after a restructuring: save the outputs of a fixed set of runs, or
compare them with a saved set (bit for bit; the optimizer's objective to 6 digits).

Usage:
    python scripts/same_numbers.py --save DIR [--skip-ocp]
    python scripts/same_numbers.py --compare DIR [--skip-ocp]

The runs: the paper basis and the default model, each at lam = 0, 0.5 and 1, 50 s on the trapezoid,
on the ``fixed`` path uncompiled and compiled (u1, theta1, theta(l), q, qd, multipliers); the natural
frequencies of the default model at l = 4, 100 and 244 m; the exported C tree (every file's
SHA-256) at n = 10; and the optimizer's default objective (T = 45 s, about a minute).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def runs(skip_ocp: bool) -> dict:
    """name -> array (or JSON-able value) of every output of the fixed set."""
    import hoist_ocp as ho
    from hoist_ocp.export import export_c

    out = {}
    for basis in ("paper", "enriched"):
        for lam in (0.0, 0.5, 1.0):
            p = ho.load_model("paper", basis=basis, lam=lam)
            prof = ho.trapezoid_profile(p)
            for compiled in (False, True):
                r = ho.simulate(p, prof, method="fixed", compiled=compiled)
                key = f"{basis}_lam{lam:g}_{'compiled' if compiled else 'numpy'}"
                for name in ("u1", "theta1", "theta_end", "q", "qd", "multipliers"):
                    out[f"{key}_{name}"] = np.asarray(getattr(r, name))
    p = ho.load_model("paper")
    for length in (4.0, 100.0, 244.0):
        out[f"frequencies_l{length:g}"] = np.asarray(ho.natural_frequencies(p, length=length))
    with tempfile.TemporaryDirectory() as tmp:
        files = export_c(p, Path(tmp) / "c")
        out["c_tree"] = {f: hashlib.sha256((Path(tmp) / "c" / f).read_bytes()).hexdigest() for f in files}
    if not skip_ocp:
        from hoist_ocp.planning.ocp import optimize_profile

        out["ocp_objective"] = float(optimize_profile(p, 45.0, verbose=False).stats["objective"])
    return out


def save(directory: Path, values: dict):
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in values.items() if isinstance(v, np.ndarray)}
    np.savez(directory / "arrays.npz", **arrays)
    (directory / "values.json").write_text(json.dumps({k: v for k, v in values.items() if k not in arrays}, indent=1))


def compare(directory: Path, values: dict) -> list:
    """The rows of the comparison table: (output, verdict)."""
    saved = dict(np.load(directory / "arrays.npz"))
    saved.update(json.loads((directory / "values.json").read_text()))
    rows = []
    for key, now in values.items():
        if key not in saved:
            rows.append((key, "not in the saved set"))
        elif key == "ocp_objective":
            same = f"{now:.6g}" == f"{saved[key]:.6g}"
            rows.append((key, f"{'equal to 6 digits' if same else 'DIFFERS'}: {now!r} against {saved[key]!r}"))
        elif isinstance(now, dict):
            diff = sorted(f for f in set(now) | set(saved[key]) if now.get(f) != saved[key].get(f))
            rows.append((key, "byte-identical" if not diff else f"DIFFERS: {', '.join(diff)}"))
        else:
            same = now.shape == saved[key].shape and np.array_equal(now, saved[key])
            rows.append((key, "bit-identical" if same else
                         f"DIFFERS (max |diff| {np.max(np.abs(now - saved[key])) if now.shape == saved[key].shape else 'shape'})"))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--save", type=Path)
    what.add_argument("--compare", type=Path)
    ap.add_argument("--skip-ocp", action="store_true", help="leave out the optimizer (about a minute)")
    args = ap.parse_args(argv)
    values = runs(args.skip_ocp)
    if args.save:
        save(args.save, values)
        print(f"saved {len(values)} outputs to {args.save}")
        return 0
    rows = compare(args.compare, values)
    print("| output | verdict |\n|---|---|")
    for key, verdict in rows:
        print(f"| {key} | {verdict} |")
    bad = [k for k, v in rows if "DIFFERS" in v or "not in" in v]
    print(f"\n{len(rows) - len(bad)} of {len(rows)} outputs the same")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
