"""C export: compiled with the system compiler, against the Python functions and the fixed path."""

import filecmp
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hoist_ocp as ho
from hoist_ocp.export.codegen import FUNCTIONS, ExportError, export_c, export_functions
from hoist_ocp.simulation.cstep import column_runs, elimination_order, step_function, step_system_functions
from step_twin import step_reference
from hoist_ocp.model import physical_vector

CC = shutil.which("cc") or shutil.which("gcc")
# the C export and the C toolchain: the whole module is slow
pytestmark = [pytest.mark.slow, pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc) on PATH")]
N = 3  # mode count of the export under test (compile time grows fast with n; n = 10 in the benchmark)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    p = ho.load_model("paper", n=N)
    out = tmp_path_factory.mktemp("export") / "c"
    files = export_c(p, out)
    build = subprocess.run(["make", "-C", str(out), f"CC={CC}", "CFLAGS=-O2 -Wall -Werror -std=c99"],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr[-4000:]
    return p, out, files


def test_export_is_deterministic_and_complete(exported, tmp_path):
    p, out, files = exported
    assert {"hoist_model.c", "hoist_model.h", "hoist.h", "hoist.c", "example_main.c", "Makefile"} <= set(files)
    again = export_c(p, tmp_path / "again")
    assert again == files
    for name in files:
        assert filecmp.cmp(out / name, tmp_path / "again" / name, shallow=False), name
    header = (out / "hoist.h").read_text()
    for name in FUNCTIONS:
        assert f"int {name}_eval(" in header
    assert "phys = (lam, m, J, Q1, Q23, Q4, rho1, J1, rho2, Tb1, Tb2, a, b, L, g" in header


def _random_inputs(f, rng, p):
    args = []
    for i in range(f.n_in()):
        name, shape = f.name_in(i), f.size_in(i)
        if name == "phys":
            base = physical_vector(p)
            x = base * rng.uniform(0.8, 1.2, base.size)
            x[0] = rng.uniform(0.0, 1.0)  # any swivel: the library takes it at run time
        elif name == "drive":
            x = np.array([rng.uniform(4.0, 244.0), rng.uniform(-6, 6), rng.uniform(-2, 2),
                          rng.uniform(-0.04, 0.04), rng.uniform(-0.5, 0.5)])
        elif name in ("drive3", "drive4"):
            x = np.column_stack([[rng.uniform(4.0, 244.0), rng.uniform(-6, 6), rng.uniform(-2, 2),
                                  rng.uniform(-0.04, 0.04), rng.uniform(-0.5, 0.5)] for _ in range(shape[1])])
        elif name == "h":
            x = np.array([0.01])
        else:
            x = 1e-3 * rng.standard_normal(shape)
        args.append(np.reshape(x, shape))
    return args


def test_every_exported_function_matches_python(exported):
    p, out, _ = exported
    rng = np.random.default_rng(7)
    lib = str(out / "libhoist.so")
    for f in export_functions(ho.model_for(p)):
        compiled = ca.external(f.name(), lib)
        for _ in range(5):
            args = _random_inputs(f, rng, p)
            for ref, got in zip(f.call(args), compiled.call(args)):
                ref, got = np.asarray(ref), np.asarray(got)
                scale = max(np.abs(ref).max(), 1e-300)
                assert np.abs(got - ref).max() <= 1e-12 * scale, f.name()


def test_hand_written_step_matches_its_python_twin(exported):
    """hoist_step_eval (LU in C) against step_reference (the same LU in numpy) to 1e-12 on random
    inputs, and against the CasADi Function with QR solves to the rounding the stage matrices
    amplify (condition ~1e7 unscaled: measured <= 5e-10 relative at n = 3 and 10)."""
    import ctypes

    p, out, _ = exported
    lib = ctypes.CDLL(str(out / "libhoist.so"))
    lib.hoist_work_size.restype = lib.hoist_factor_size.restype = ctypes.c_size_t
    work = ctypes.create_string_buffer(lib.hoist_work_size())
    factor = ctypes.create_string_buffer(lib.hoist_factor_size())  # zeroed: no factorisation yet
    model = ho.model_for(p)
    system, qr_step = step_system_functions(model), step_function(model)
    order = elimination_order(model)
    assert sorted(order) == list(range(model.n_reduced)) and order != sorted(order)
    ptr = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(11)
    for trial in range(10):
        xi, h, drive4, phys = (np.asarray(a, dtype=float) for a in _random_inputs(qr_step, rng, p))
        got = np.zeros(xi.size)
        flat = np.asfortranarray(drive4).ravel(order="F")
        args = [np.ascontiguousarray(x).ravel() for x in (xi, h, flat, phys)]
        if trial == 0:  # applying a factor that holds no factorisation is refused
            assert lib.hoist_step_apply(factor, args[0].ctypes.data_as(ptr), flat[5:].ctypes.data_as(ptr),
                                        args[3].ctypes.data_as(ptr), got.ctypes.data_as(ptr), work) == 2
        assert lib.hoist_step_eval(*(a.ctypes.data_as(ptr) for a in args), got.ctypes.data_as(ptr), factor, work) == 0
        twin = step_reference(system, xi, float(h.ravel()[0]), drive4, phys, order)
        assert np.abs(got - twin).max() <= 1e-12 * np.abs(twin).max()
        ref = np.asarray(qr_step(xi, h, drive4, phys)).ravel()
        assert np.abs(got - ref).max() <= 1e-8 * np.abs(ref).max()


def test_example_program_matches_python_fixed_path(exported):
    """The C program's CSV (paper case, trapezoid, 50 s) against ho.simulate(method='fixed'), with
    the matrices frozen over the default blocks, per step, and over up to 8 steps (the program's
    third argument; 8 steps exceed the bounce limit of the blocks while the cable is short, so the
    two block rules are compared where they cut runs differently)."""
    p, out, _ = exported
    for freeze in (None, 1, 8):
        args = [str(out / "example")] + ([] if freeze is None else [str(p.t_end), str(p.dt_out), str(freeze)])
        run = subprocess.run(args, capture_output=True, text=True, check=True)
        lines = run.stdout.splitlines()
        assert lines[0] == "t,u1,theta1,theta_end"
        data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
        r = ho.simulate(p, ho.trapezoid_profile(p), method="fixed", freeze_steps=freeze)
        np.testing.assert_allclose(data[:, 0], r.t, atol=1e-9)
        for col, series in ((1, r.u1), (2, r.theta1), (3, r.theta_end)):
            assert np.abs(data[:, col] - series).max() <= 1e-9 * np.abs(series).max(), (freeze, col)


def test_example_program_runs_the_turning_sheave(exported, tmp_path):
    """The excitation is a runtime parameter of the export (hoist_excitation_eval): the example's
    fifth argument, a sheave diameter, runs the turning sheave, as ho.simulate does; 0 is the
    fixed excitation again; a model exported with the sheave runs it by default."""
    p, out, _ = exported
    ps = p.replace(excitation="sheave", sheave_diameter=0.6)
    case = [str(p.t_end), str(p.dt_out), "4", "1"]

    def run(program, extra):
        lines = subprocess.run([str(program), *case, *extra], capture_output=True, text=True, check=True).stdout
        return np.array([[float(x) for x in line.split(",")] for line in lines.splitlines()[1:]])

    r = ho.simulate(ps, ho.trapezoid_profile(ps), method="fixed")
    data = run(out / "example", ["0.6"])
    for col, series in ((1, r.u1), (2, r.theta1)):
        assert np.abs(data[:, col] - series).max() <= 1e-9 * np.abs(series).max(), col
    fixed = ho.simulate(p, ho.trapezoid_profile(p), method="fixed")
    assert np.abs(run(out / "example", ["0"])[:, 1] - fixed.u1).max() <= 1e-9 * np.abs(fixed.u1).max()
    bad = subprocess.run([str(out / "example"), *case, "-1"], capture_output=True, text=True)
    assert bad.returncode == 1 and "sheave_diameter" in bad.stderr
    header = (out / "hoist.h").read_text()
    assert "#define HOIST_DEFAULT_EXCITATION HOIST_EXCITATION_FIXED" in header
    assert "int hoist_excitation_eval(const hoist_excitation *exc, double t, double *drive);" in header
    export_c(ps, tmp_path / "sheave")
    header = (tmp_path / "sheave" / "hoist.h").read_text()
    assert "#define HOIST_DEFAULT_EXCITATION HOIST_EXCITATION_SHEAVE" in header
    assert "#define HOIST_DEFAULT_SHEAVE_DIAMETER 0.6" in header


def test_threaded_example_factorises_ahead_and_prints_the_serial_csv(exported, tmp_path):
    """The example as the Makefile builds it (POSIX threads: the blocks factorised ahead, in chunks,
    by whichever thread is free, while thread 0 steps and the last thread prints) prints the CSV of
    the plain-C99 serial build (no HOIST_THREADS) byte for byte with 1, 2, 3 and 5 threads, with the
    default blocks and per-step matrices; bad arguments are refused with the usage line; a singular
    stage matrix ends the run on every thread (none left at a barrier) with a message and status 1."""
    p, out, _ = exported
    serial_program = tmp_path / "example_serial"
    subprocess.run([CC, "-O2", "-Wall", "-Werror", "-std=c99", "-o", str(serial_program), str(out / "example_main.c"),
                    str(out / "hoist.o"), str(out / "hoist_model.o"), "-lm"], check=True)
    case = [str(p.t_end), str(p.dt_out)]
    for freeze in ("4", "1"):
        serial = subprocess.run([str(serial_program), *case, freeze], capture_output=True, check=True).stdout
        assert serial.count(b"\n") == round(p.t_end / p.dt_out) + 2
        # a serial build accepts the thread count and runs one thread
        assert subprocess.run([str(serial_program), *case, freeze, "2"], capture_output=True, check=True).stdout == serial
        for threads in ("1", "2", "3", "5"):
            got = subprocess.run([str(out / "example"), *case, freeze, threads], capture_output=True, check=True,
                                 timeout=120).stdout
            assert got == serial, (freeze, threads)
    for bad in (["50", "0"], ["50", "0.01", "0"], ["50", "0.01", "4", "0"], ["0.001", "0.01"]):
        run = subprocess.run([str(out / "example"), *bad], capture_output=True, text=True)
        assert run.returncode == 1 and "usage:" in run.stderr and run.stdout == "", bad
    # a failing factorisation (all parameters zero: MG = 0) stops every thread, with a message
    src = (out / "example_main.c").read_text()
    zero = src.replace("PHYS[HOIST_N_PHYS] = HOIST_DEFAULT_PHYS;", "PHYS[HOIST_N_PHYS] = {0};")
    assert zero != src
    (tmp_path / "singular.c").write_text(zero)
    subprocess.run([CC, "-O2", "-std=c99", "-DHOIST_THREADS", "-pthread", f"-I{out}", "-o", str(tmp_path / "singular"),
                    str(tmp_path / "singular.c"), str(out / "hoist.o"), str(out / "hoist_model.o"), "-lm"], check=True)
    for threads in ("1", "2"):
        run = subprocess.run([str(tmp_path / "singular"), "1", "0.01", "4", threads], capture_output=True, text=True,
                             timeout=60)
        assert run.returncode == 1 and "a step failed after t = 0 s (status 1" in run.stderr, run.stderr
        assert len(run.stdout.splitlines()) == 2  # the header and t = 0


def test_threaded_example_has_no_data_race(exported, tmp_path):
    """ThreadSanitizer on the threaded example (2 and 3 threads, blocks of 4 and per step, 5 s):
    no report, and the serial CSV; skipped where the compiler or the kernel cannot run TSan."""
    p, out, _ = exported
    program = tmp_path / "example_tsan"
    build = subprocess.run([CC, "-O1", "-g", "-std=c99", "-DHOIST_THREADS", "-pthread", "-fsanitize=thread",
                            f"-I{out}", "-o", str(program), str(out / "example_main.c"), str(out / "hoist.c"),
                            str(out / "hoist_model.o"), "-lm"], capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"no ThreadSanitizer with {CC}: {build.stderr.strip()[-200:]}")
    for freeze in ("4", "1"):
        serial = subprocess.run([str(out / "example"), "5", str(p.dt_out), freeze, "1"], capture_output=True,
                                check=True).stdout
        for threads in ("2", "3"):
            run = subprocess.run([str(program), "5", str(p.dt_out), freeze, threads], capture_output=True, timeout=300)
            if b"FATAL: ThreadSanitizer" in run.stderr:
                pytest.skip(f"ThreadSanitizer cannot run here: {run.stderr.decode()[-200:]}")
            assert b"ThreadSanitizer" not in run.stderr, run.stderr.decode()[-3000:]
            assert run.returncode == 0 and run.stdout == serial, (freeze, threads)


def test_column_runs_cover_the_nonzeros_with_short_gaps():
    """The static runs of the C products: every nonzero inside a run, gaps of < 4 zeros merged,
    an empty column without runs."""
    dense = np.zeros((9, 3))
    dense[[0, 3, 8], 0] = 1.0
    dense[[0, 2, 8], 2] = 1.0
    ptr, run = column_runs(ca.sparsify(ca.DM(dense)).sparsity())
    assert ptr == [0, 2, 2, 4]
    assert run == [0, 4, 8, 9, 0, 3, 8, 9]


def test_refuses_non_empty_directory_and_leaves_nothing_on_failure(tmp_path, monkeypatch):
    p = ho.load_model("paper", n=2)
    target = tmp_path / "busy"
    target.mkdir()
    (target / "keep.txt").write_text("x")
    with pytest.raises(ExportError, match="not empty"):
        export_c(p, target)
    assert (target / "keep.txt").exists()

    import hoist_ocp.export.codegen as cg

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(cg, "_example", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        export_c(p, tmp_path / "fresh")
    assert not (tmp_path / "fresh").exists()
    assert [x.name for x in tmp_path.iterdir()] == ["busy"]  # no temporary left behind


def test_cli_codegen(tmp_path):
    from test_cli import run

    out = tmp_path / "c"
    r = run("codegen", "--model", "paper", "--swivel", "0.5", "--modes", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "hoist.h").exists() and "make -C" in r.stderr
    r = run("codegen", "--modes", "2", "--out", str(out))
    assert r.returncode == 2 and "not empty" in r.stderr and "--force" in r.stderr
    r = run("codegen", "--modes", "2", "--out", str(out), "--force", "--quiet")
    assert r.returncode == 0 and r.stderr == ""


JUNK = st.sampled_from(["abc", "inf", "-inf", "nan", "1e999", "0.955x", "", " 1", "0x10", "1e-9", "-1", "0", "+2",
                        "1.5e0", "2 ", "1,5"])
ARGUMENTS = (st.one_of(JUNK, st.floats(0.0, 2.0).map(repr)), st.one_of(JUNK, st.floats(1e-3, 0.5).map(repr)),
             st.one_of(JUNK, st.integers(-2, 10).map(str)), st.one_of(JUNK, st.integers(-2, 4).map(str)),
             st.one_of(JUNK, st.floats(-1.0, 3.0).map(repr)), JUNK)


def _canonical(tokens):
    """The arguments as Python reads them, written plainly; None if Python reads one as no number."""
    out = []
    for k, token in enumerate(tokens):
        try:
            value = int(token) if k in (2, 3) else float(token)
        except ValueError:
            return None
        if not np.isfinite(value) or token != token.strip() or "x" in token.lower():
            return None
        out.append(repr(value) if isinstance(value, float) else str(value))
    return out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_example_argv_is_refused_with_the_usage_or_runs_as_its_plain_form(exported, data):
    """Random argv: status 1 with one line on stderr and nothing on stdout, or the CSV of the same
    arguments written plainly (so a token the program accepts is read whole, as a number)."""
    _, out, _ = exported
    count = data.draw(st.integers(0, 6))
    tokens = [data.draw(ARGUMENTS[k]) for k in range(count)]
    run = subprocess.run([str(out / "example"), *tokens], capture_output=True, text=True, timeout=60)
    plain = _canonical(tokens) if count <= 5 else None
    if run.returncode != 0:
        assert run.returncode == 1 and run.stdout == "" and len(run.stderr.strip().splitlines()) == 1, run.stderr
        if plain is not None:  # refused for its range: so is its plain form
            assert subprocess.run([str(out / "example"), *plain], capture_output=True).returncode == 1
        return
    assert plain is not None, tokens
    again = subprocess.run([str(out / "example"), *plain], capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and again.stdout == run.stdout, (tokens, plain)
