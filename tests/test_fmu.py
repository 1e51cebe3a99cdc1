"""The FMI 2.0 Co-Simulation FMU, checked in FMPy (a client no one here wrote) against the fixed path."""

import shutil
import zipfile

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

import hoist_ocp as ho  # noqa: E402
from hoist_ocp.excitation import excitation_at  # noqa: E402
from hoist_ocp.export.codegen import SIGNALS  # noqa: E402
from hoist_ocp.export.fmu import FmuError, export_fmu, fmu_variables  # noqa: E402
from hoist_ocp.model.hoist import MULTIPLIERS  # noqa: E402
from hoist_ocp.simulation.radau import default_step  # noqa: E402

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc) on PATH")
OUTPUTS = ["l", "v", "e"] + [s[0] for s in SIGNALS]


# ------------------------------------------------------------------ the model description (no compiler needed)
@pytest.fixture(scope="module")
def sources_only(tmp_path_factory):
    p = ho.load_model("paper", n=3).replace(excitation="sheave", sheave_diameter=0.955)
    path = tmp_path_factory.mktemp("fmu") / "src.fmu"
    return p, export_fmu(p, path, binary=False)


def test_sources_only_fmu_validates_and_lists_units(sources_only, capsys):
    p, done = sources_only
    assert done.binary is None and "sources-only" in done.note
    assert validate_fmu(str(done.path)) == []
    names = zipfile.ZipFile(done.path).namelist()
    assert {"sources/fmi2Functions.c", "sources/hoist_model.c", "sources/fmi2Functions.h",
            "documentation/index.html"} <= set(names)
    with zipfile.ZipFile(done.path) as z:  # fit for a real-time target: no allocation, I/O or exit in the C
        code = {n: z.read(n).decode() for n in names if n.endswith(".c")}
    for name, text in code.items():
        body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith(("/*", "*")))
        for call in ("malloc(", "calloc(", "realloc(", "printf(", "fopen(", "exit(", "abort("):
            assert call not in body.replace("snprintf(", ""), (name, call)
    fmpy.dump(str(done.path))
    listing = capsys.readouterr().out
    for name, unit in (("a", "m/s2"), ("sheave_force", "N"), ("swivel_torque", "N.m"), ("theta1", "rad")):
        line = next(x for x in listing.splitlines() if x.split()[:1] == [name])
        assert unit in line.split(), line


def test_parameters_carry_the_models_values_and_ranges(sources_only):
    p, done = sources_only
    md = read_model_description(str(done.path))
    var = {v.name: v for v in md.modelVariables}
    assert float(var["lam"].start) == p.lam and (var["lam"].min, var["lam"].max) == ("0.0", "1.0")
    assert float(var["m"].max) == 1e6 and var["m"].unit == "kg"
    assert float(var["a_guide"].start) == p.a and var["a"].causality == "input"  # the input owns the name a
    assert float(var["step"].start) == default_step(p, min(p.l0, p.l_end), p.dt_out)
    assert int(var["excitation"].start) == 1 and var["excitation"].type == "Integer"
    assert {v.name for v in md.modelVariables if v.causality == "output"} == set(OUTPUTS)
    assert all(v.variability == "fixed" for v in md.modelVariables if v.causality == "parameter")


def test_a_failing_compiler_gives_a_sources_only_fmu(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "false")  # found on the PATH, fails on every call
    monkeypatch.setenv("HOIST_OCP_CACHE", str(tmp_path / "cache"))
    done = export_fmu(ho.load_model("paper", n=2), tmp_path / "h.fmu")
    assert done.binary is None and "could not be built" in done.note and validate_fmu(str(done.path)) == []


def test_existing_file_refused_without_force(tmp_path):
    path = tmp_path / "h.fmu"
    path.write_text("mine")
    with pytest.raises(FmuError, match="exists"):
        export_fmu(ho.load_model("paper", n=2), path, binary=False)
    assert path.read_text() == "mine"
    with pytest.raises(FmuError, match="suffix"):
        export_fmu(ho.load_model("paper", n=2), tmp_path / "h.zip", binary=False)


# ------------------------------------------------------------------ against the fixed path
def acceleration_table(profile, t_end, dt):
    """The profile's acceleration held over each communication step, as FMPy's input table (a
    repeated time stamp at each jump)."""
    t = np.arange(int(round(t_end / dt))) * dt
    a = profile.evaluate(t + 0.5 * dt)[2]
    times, values = [0.0], [a[0]]
    for k in np.flatnonzero(np.diff(a)) + 1:
        times += [t[k], t[k]]
        values += [a[k - 1], a[k]]
    times.append(t_end)
    values.append(a[-1])
    return np.array(list(zip(times, values)), dtype=[("time", float), ("a", float)])


def reference_signals(p, r):
    """The FMU's outputs from a SimResult: the guide deflections at the sleeve from the constraints
    (y1 = a theta1, y2 = -b theta1, Eq. 10), the rest as SimResult names them."""
    ref = {"l": r.l, "v": r.v, "e": excitation_at(p, r.t, r.l, r.v, r.a)[0], "u1": r.u1, "theta1": r.theta1,
           "theta_end": r.theta_end, "y1_sleeve": p.a * r.theta1, "y2_sleeve": -p.b * r.theta1,
           "sheave_force": r.sheave_force, "bucket_force": r.bucket_force, "sheave_torque": r.sheave_torque,
           "min_rope_force": r.field("axial_force", np.linspace(0.0, 1.0, 41)).min(axis=1)}
    ref.update({name: r.multipliers[:, i] for i, (name, _, _) in enumerate(MULTIPLIERS)})
    return ref


def fmu_start_values(p):
    names = {"a": "a_guide", "b": "b_guide"}
    values = {names.get(v.name, v.name): getattr(p, v.name) for v in fmu_variables(p)
              if v.causality == "parameter" and v.name not in ("step", "excitation", "a_guide", "b_guide")}
    values.update(a_guide=p.a, b_guide=p.b, excitation=1 if p.excitation == "sheave" else 0)
    return values


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    path = tmp_path_factory.mktemp("fmu") / "paper.fmu"
    done = export_fmu(ho.load_model("paper"), path)
    assert done.binary == "binaries/linux64/hoist.so"
    return path


CASES = {"paper": {}, "free swivel, 1500 kg": {"lam": 0.0, "m": 1500.0},
         "turning sheave": {"excitation": "sheave", "sheave_diameter": 0.955, "sheave_phase": 0.7},
         "raising": {"l0": 244.0, "l_end": 4.0}}


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("case", CASES)
def test_fmu_matches_the_fixed_path(paper_fmu, case):
    """Trapezoid as an input table, 10 ms communication steps: every output within 1e-9 of its peak
    of simulate(method="fixed") with the FMU's step rule (dt = step, freeze_steps = 1); one FMU,
    the cases set through start_values."""
    p = ho.load_model("paper").replace(**CASES[case])
    assert validate_fmu(str(paper_fmu)) == []
    prof, t_end = ho.trapezoid_profile(p), 50.0
    got = fmpy.simulate_fmu(str(paper_fmu), fmi_type="CoSimulation", stop_time=t_end, output_interval=0.01,
                            input=acceleration_table(prof, t_end, 0.01), output=OUTPUTS, start_values=fmu_start_values(p))
    r = ho.simulate(p, prof, t_end=t_end, method="fixed", dt=0.01, freeze_steps=1)
    np.testing.assert_allclose(got["time"], r.t, rtol=0, atol=1e-12)
    for name, ref in reference_signals(p, r).items():
        peak = np.max(np.abs(ref))
        assert np.max(np.abs(got[name] - ref)) <= 1e-9 * peak, (case, name)


# ------------------------------------------------------------------ instances, reset, refusals
class Slave:
    """One instance of an FMU in this process, its log messages kept."""

    def __init__(self, path, unzipped, name):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages = []
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=name)
        self._logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.messages.append(msg.decode()))
        self.callbacks = fmi2CallbackFunctions(logger=self._logger, allocateMemory=defaultCallbacks.allocateMemory,
                                               freeMemory=defaultCallbacks.freeMemory)
        self.slave.instantiate(callbacks=self.callbacks)

    def start(self, **values):
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.set(**values)
        self.slave.exitInitializationMode()

    def set(self, **values):
        for name, value in values.items():
            if name == "excitation":
                self.slave.setInteger([self.vr[name]], [int(value)])
            else:
                self.slave.setReal([self.vr[name]], [float(value)])

    def get(self, names=OUTPUTS):
        return np.array(self.slave.getReal([self.vr[n] for n in names]))

    def run(self, accelerations, H=0.01):
        rows = [self.get()]
        for k, a in enumerate(accelerations):
            self.set(a=a)
            self.slave.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            rows.append(self.get())
        return np.array(rows)


@pytest.fixture(scope="module")
def small_fmu(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    path = tmp_path_factory.mktemp("fmu") / "small.fmu"
    export_fmu(ho.load_model("paper", n=3), path)
    return path, extract(str(path))


def trapezoid_accelerations(p, t_end=6.0, dt=0.01):
    prof = ho.trapezoid_profile(p)
    return prof.evaluate(np.arange(int(round(t_end / dt))) * dt + 0.5 * dt)[2]


@pytest.mark.slow
@needs_cc
def test_two_instances_keep_their_own_state_and_reset_repeats_bit_for_bit(small_fmu):
    path, unzipped = small_fmu
    acc = trapezoid_accelerations(ho.load_model("paper", n=3))
    alone = {}
    for lam in (0.0, 1.0):
        s = Slave(path, unzipped, f"alone{lam}")
        s.start(lam=lam)
        alone[lam] = s.run(acc)
        s.slave.terminate()
        s.slave.freeInstance()
    a, b = Slave(path, unzipped, "a"), Slave(path, unzipped, "b")
    a.start(lam=0.0)
    b.start(lam=1.0)
    rows_a, rows_b = [a.get()], [b.get()]
    for k, x in enumerate(acc):  # interleaved, step by step
        for s, rows in ((a, rows_a), (b, rows_b)):
            s.set(a=x)
            s.slave.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            rows.append(s.get())
    assert np.array_equal(np.array(rows_a), alone[0.0]) and np.array_equal(np.array(rows_b), alone[1.0])
    assert not np.allclose(alone[0.0][:, OUTPUTS.index("theta1")], alone[1.0][:, OUTPUTS.index("theta1")])
    a.slave.reset()
    a.start(lam=0.0)
    assert np.array_equal(a.run(acc), alone[0.0])
    for s in (a, b):
        s.slave.terminate()
        s.slave.freeInstance()


@pytest.mark.slow
@needs_cc
def test_refusals_name_the_variable_and_go_through_the_logger(small_fmu):
    path, unzipped = small_fmu
    s = Slave(path, unzipped, "bad")
    with pytest.raises(FMICallException):
        s.start(lam=2.0)
    assert "lam = 2" in s.messages[-1] and "<= 1" in s.messages[-1]
    s.slave.reset()
    with pytest.raises(FMICallException):
        s.start(Q23=1e9)
    assert "Q23" in s.messages[-1] and "positive definite" in s.messages[-1]
    s.slave.reset()
    s.start()
    with pytest.raises(FMICallException):
        s.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.015)
    assert "whole multiple" in s.messages[-1] and "step = 0.01" in s.messages[-1]
    with pytest.raises(FMICallException):
        s.set(m=100.0)
    assert "fixed parameter" in s.messages[-1]
    s.set(a=-2.0)  # raising from l0 = 4 m: the length would pass through zero
    with pytest.raises(FMICallException):
        for k in range(400):
            s.slave.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
    assert "out of (0, L)" in s.messages[-1]
    s.slave.freeInstance()


@pytest.mark.slow
@needs_cc
def test_a_slack_rope_is_said_once_when_the_outputs_show_it(small_fmu):
    """The paper's trapezoid takes the linear rope below zero force (docs/model.md): the first output read
    where min_rope_force < 0 logs one warning naming its time, and only that one."""
    path, unzipped = small_fmu
    s = Slave(path, unzipped, "slack")
    s.start()
    rows = s.run(trapezoid_accelerations(ho.load_model("paper", n=3), t_end=30.0))
    force = rows[:, OUTPUTS.index("min_rope_force")]
    first = int(np.argmax(force < 0))
    assert force.min() < 0 and force[0] > 0
    slack = [m for m in s.messages if "slack" in m]
    assert len(slack) == 1 and float(slack[0].split()[2]) == pytest.approx(first * 0.01, abs=1e-9)
    s.slave.freeInstance()


@pytest.mark.slow
@needs_cc
def test_a_coarse_step_warns_once(small_fmu):
    path, unzipped = small_fmu
    s = Slave(path, unzipped, "coarse")
    s.start(step=0.05)
    s.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.05)
    s.slave.doStep(currentCommunicationPoint=0.05, communicationStepSize=0.05)
    assert sum("fewer than 8 steps per period" in m for m in s.messages) == 1
    s.slave.freeInstance()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None or CC is None, reason="FMPy builds sources with CMake")
def test_the_sources_alone_rebuild_in_fmpy(sources_only, small_fmu, tmp_path):
    """FMPy compiles the sources-only FMU (as an importing tool would) and it runs as ours does."""
    from fmpy.build import build_platform_binary

    p, done = sources_only
    unzipped = extract(str(done.path))
    build_platform_binary(unzipped)
    rebuilt = Slave(done.path, unzipped, "rebuilt")
    path, ours_dir = small_fmu
    ours = Slave(path, ours_dir, "ours")
    values = {"excitation": 1, "sheave_diameter": 0.955}
    acc = trapezoid_accelerations(p, t_end=4.0)
    rebuilt.start(**values)
    ours.start(**values)
    got, ref = rebuilt.run(acc), ours.run(acc)
    assert np.all(np.max(np.abs(got - ref), axis=0) <= 1e-12 * np.max(np.abs(ref), axis=0))  # other flags: rounding
