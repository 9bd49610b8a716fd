"""Python FMUs never refuse a host for its Python (issue 21, point 1), and their glibc
floor (point 3).

Where the host's interpreter cannot run the FMU's code (another minor version, a
free-threaded or debug build, another SOABI), the export library runs the FMU's own
Python in a child process (fmu_src/export/out_of_process.c, child_main.c). Every host
here is a real process: fmpy installed from the package index into each Python 3.x on
this machine, C hosts compiled by gcc in the test, and this venv's fmpy;
``TAYLOR_NPC_FMU_PROCESS=child`` puts an instance out of process in any host, so that
the two modes run side by side in one process and are compared call by call.

Simulated only, for what this machine cannot offer: a free-threaded or debug host (a C
host exporting the symbols such an interpreter exports) and an old glibc (a preloaded
``gnu_get_libc_version``, the function the check calls).
"""
import glob
import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmpy_tools import ERROR, FATAL, OK, Instance
from test_fmu_portable import compile_host, extract, fmu_arg, parse_results

ROOT = Path(__file__).resolve().parents[2]
HOST_ENV = {"PATH": "/usr/bin:/bin"}
CHILD = "TAYLOR_NPC_FMU_PROCESS"
MINE = "%d.%d" % sys.version_info[:2]
LOOP_STEPS, DT = 300, 1e-3
GUARD = 600  # s: a failure guard only; every wait below ends on an event


@pytest.fixture(autouse=True, scope="module")
def _host_tmpdir(tmp_path_factory):
    """The hosts' scripts call fmpy's ``extract(fmu)``, which unzips into a fresh
    ``mkdtemp`` folder and never removes it (64 MB per FMU): give them a TMPDIR that
    pytest's own temporary folders clean up."""
    HOST_ENV["TMPDIR"] = str(tmp_path_factory.mktemp("host_tmp"))
    yield
    HOST_ENV.pop("TMPDIR", None)


def child_pid(messages) -> int:
    """The child's pid from the instance's "running in a child process (pid N)" line."""
    found = [int(m) for m in re.findall(r"running in a child process \(pid (\d+)\)",
                                        "\n".join(messages))]
    assert len(found) == 1, messages
    return found[0]


def logged_errors(out: str):
    """The fmi2Error lines a C host (tests/c_host/fmi2_matrix_host.c) logged."""
    return [x for x in out.splitlines() if x.startswith("LOG") and "status=3" in x]


def wait_gone(pid: int) -> None:
    """Block until process ``pid`` (not necessarily our child) has exited."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    try:
        ready, _, _ = select.select([fd], [], [], GUARD)
        assert ready, f"process {pid} still alive after {GUARD} s"
    finally:
        os.close(fd)


def process_state(pid: int):
    """The state letter of /proc/PID/stat (Z: exited, not yet reaped), None if none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return None
    return text.rsplit(")", 1)[1].split()[0]


# ---------------------------------------------------- fmpy on every Python 3.x here
CLOSED_LOOP = r'''
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, calloc, free, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE)

folder, steps, dt = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
messages = []
def log(env, name, status, category, message):
    messages.append("%s %d %s" % (name.decode(), status, message.decode()))
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(log)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

def instantiate(name, parameters):
    md = read_model_description(folder + "/" + name + ".fmu")
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(folder + "/" + name + ".fmu"),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    vr = dict((v.name, v.valueReference) for v in md.modelVariables)
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    if parameters:
        names = sorted(parameters)
        fmu.setReal([vr[k] for k in names], [parameters[k] for k in names])
    fmu.exitInitializationMode()
    return fmu, vr

SIGNALS = ["q1", "q2", "q_dot1", "q_dot2"]
REFERENCES = ["q_ref1", "q_ref2", "q_dot_ref1", "q_dot_ref2", "q_ddot_ref1", "q_ddot_ref2"]
ref, rv = instantiate("ArmReference", {})
ctl, cv = instantiate("ArmController", {"R_11": 1e-12, "R_22": 1e-12})
arm, av = instantiate("TwoLinkArm", {})
trajectory = []
t = 0.0
for k in range(steps):
    y = arm.getReal([av[n] for n in SIGNALS])
    ctl.setReal([cv[n] for n in SIGNALS + REFERENCES], y + ref.getReal([rv[n] for n in REFERENCES]))
    tau = ctl.getReal([cv["tau1"], cv["tau2"]])
    arm.setReal([av["tau1"], av["tau2"]], tau)
    for fmu in (ref, ctl, arm):
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
    t += dt
    trajectory.append(y + tau)
for fmu in (ref, ctl, arm):
    fmu.terminate()
    fmu.freeInstance()
print(json.dumps({"python": sys.version.split()[0], "trajectory": trajectory,
                  "messages": messages}))
'''


def _interpreters():
    """(id, path) of every Python 3.x interpreter on this machine, one per real file;
    and an entry without a path for each minor version from 3.8 on that is absent."""
    found, seen = [], set()
    patterns = ["/root/.pyenv/versions/3.*/bin/python3", "/usr/bin/python3.*",
                "/usr/local/bin/python3.*", "/opt/python*/bin/python3"]
    for pattern in patterns:
        for exe in sorted(glob.glob(pattern)):
            if not re.search(r"python3(\.\d+)?$", exe) or not os.access(exe, os.X_OK):
                continue
            real = os.path.realpath(exe)
            if real in seen:
                continue
            seen.add(real)
            version = re.search(r"3\.\d+(\.\d+)?", exe.split("/versions/")[-1]).group(0)
            where = ("pyenv" if "/.pyenv/" in exe
                     else Path(exe).parent.as_posix().strip("/").replace("/", "-"))
            found.append((f"{where}-{version}", exe))
    minors = {re.match(r"\d+\.\d+", i.split("-")[-1]).group(0) for i, _ in found}
    found += [(f"python3.{m}-absent", None) for m in range(8, 15) if f"3.{m}" not in minors]
    return found


INTERPRETERS = _interpreters()


def _install_fmpy(python: str, target: Path, minor: str):
    """fmpy and what its import needs, by that interpreter's own pip, from the package
    index (pip's cache makes a second session cheap): the folder, or the reason. A host
    of the FMU's minor version joins its interpreter and computes with the host's numpy:
    that is this venv's numpy version, so that the results are comparable bit for bit."""
    import numpy
    spec = f"numpy=={numpy.__version__}" if minor == MINE else "numpy"
    for packages in (["fmpy", spec, "lxml", "attrs"], ["fmpy", spec, "lxml"]):
        proc = subprocess.run([python, "-m", "pip", "install", "-q", "--disable-pip-version-check",
                               "--no-compile", "--no-deps", "--only-binary=:all:", "--target",
                               str(target), *packages], capture_output=True, text=True,
                              env={**HOST_ENV, "HOME": os.environ.get("HOME", "/root")})
        probe = subprocess.run([python, "-c", "import fmpy.fmi2, fmpy.model_description"],
                               capture_output=True, text=True,
                               env={**HOST_ENV, "PYTHONPATH": str(target)})
        if proc.returncode == 0 and probe.returncode == 0:
            return target, None
    lines = (proc.stderr + probe.stderr).strip().splitlines()
    return None, lines[-1] if lines else "pip failed"


@pytest.fixture(scope="session")
def fmpy_for(tmp_path_factory):
    """interpreter -> (folder with fmpy for it, or None, and the reason); installed for
    every interpreter of this machine on first use, two at a time."""
    root = tmp_path_factory.mktemp("fmpy_hosts")

    def install(item):
        ident, exe = item
        minor = re.match(r"\d+\.\d+", ident.split("-")[-1]).group(0)
        return exe, _install_fmpy(exe, root / ident, minor)

    with ThreadPoolExecutor(2) as pool:
        return dict(pool.map(install, [(i, exe) for i, exe in INTERPRETERS if exe is not None]))


def run_closed_loop(python: str, folder: Path, tmp_path: Path, pythonpath=None):
    script = tmp_path / "closed_loop.py"
    script.write_text(CLOSED_LOOP)
    # its own TMPDIR, under pytest's: the session's loop runs before the module's
    # autouse TMPDIR is set (fixtures of a wider scope are made first)
    env = dict(HOST_ENV, TMPDIR=str(tmp_path),
               **({"PYTHONPATH": str(pythonpath)} if pythonpath else {}))
    proc = subprocess.run([python, str(script), str(folder), str(LOOP_STEPS), repr(DT)],
                          capture_output=True, text=True, env=env, cwd=str(tmp_path),
                          timeout=GUARD)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def in_process_loop(fmus, tmp_path_factory):
    """The closed loop in this venv's fmpy: every FMU on the host's own interpreter."""
    folder = next(iter(fmus.values())).parent
    result = run_closed_loop(sys.executable, folder, tmp_path_factory.mktemp("in_process"))
    assert not [m for m in result["messages"] if "child process" in m], result["messages"]
    return result


@pytest.mark.slow
@pytest.mark.xdist_group("fmpy_hosts")  # one worker installs fmpy for every interpreter
@pytest.mark.parametrize("ident,python", INTERPRETERS, ids=[i for i, _ in INTERPRETERS])
def test_fmpy_on_every_python_runs_the_closed_loop_bitwise(fmus, fmpy_for, in_process_loop,
                                                           tmp_path, ident, python):
    """ArmReference -> ArmController -> TwoLinkArm, 300 steps of 1 ms with tight R, in
    fmpy on that Python: the trajectory (measurements and torques, every step) equals
    the in-process run bit for bit. A host of another minor version runs each FMU in a
    child process on the FMU's own Python; the same minor version (another build)
    joins the host's interpreter, as before."""
    if python is None:
        pytest.skip(f"no {ident.replace('-absent', '')} interpreter on this machine")
    target, why = fmpy_for[python]
    if target is None:
        pytest.skip(f"no fmpy installs into {python} from the package index: {why}")
    result = run_closed_loop(python, next(iter(fmus.values())).parent, tmp_path, target)
    assert result["trajectory"] == in_process_loop["trajectory"]
    assert len(result["trajectory"]) == LOOP_STEPS
    children = [m for m in result["messages"] if "running in a child process" in m]
    host = ".".join(result["python"].split(".")[:2])
    if host == MINE:
        assert children == [], result["messages"]
    else:
        assert len(children) == 3, result["messages"]
        for line in children:
            assert f"the host process runs Python {result['python']}" in line, line
            assert f"on the FMU's own Python {MINE}." in line, line


# -------------------------------------------------------------- the child's lifetime
FMPY_HOST = r'''
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="k")
fmu.instantiate(loggingOn=True)
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.doStep(0.0, 1e-3)
print("READY", flush=True)
if sys.argv[2] == "idle":
    sys.stdin.read()
elif sys.argv[2] == "in-a-call":
    print("STEPPING", flush=True)
    fmu.doStep(1e-3, 99.0)  # 99000 samples of Ts: seconds of work in the child
else:
    for k in range(1, 5):
        fmu.doStep(k * 1e-3, 1e-3)
    fmu.freeInstance()
    print("STEPPED", flush=True)
'''


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


@pytest.mark.parametrize("when", ["idle", "in-a-call"])
def test_kill_9_of_the_host_leaves_no_child(fmus, tmp_path, when):
    """The host killed with SIGKILL while its FMU's child waits for a request (it sees
    end-of-file on the socket) and while the child computes a long step (its
    parent-death signal): either way the child exits."""
    script = tmp_path / "fmpy_host.py"
    script.write_text(FMPY_HOST)
    host = subprocess.Popen([sys.executable, str(script), str(fmus["ArmController"]), when],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env={**HOST_ENV, CHILD: "child"}, cwd=str(tmp_path))
    try:
        lines = []
        for line in host.stdout:
            lines.append(line)
            if line.startswith("READY"):
                break
        pid = child_pid(lines)
        assert Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[1].endswith(
            b"binaries/linux64/npc_fmu_child")
        assert int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1]) == host.pid
        if when == "in-a-call":
            assert host.stdout.readline().startswith("STEPPING")
            idle = _cpu_ticks(pid)
            deadline = time.monotonic() + GUARD
            while _cpu_ticks(pid) < idle + 3:  # the child is inside the step
                assert time.monotonic() < deadline and host.poll() is None
                time.sleep(0.01)
        host.kill()
        host.wait(timeout=GUARD)
        wait_gone(pid)
        assert process_state(pid) in (None, "Z")
    finally:
        if host.poll() is None:
            host.kill()


def test_fmi2_free_instance_reaps_the_child(fmus, monkeypatch):
    """The child lives exactly as long as its instance: a child of this process while
    the instance lives, gone (reaped) when fmi2FreeInstance returns."""
    monkeypatch.setenv(CHILD, "child")
    inst = Instance(fmus["ArmController"], "reaped")
    pid = child_pid([m for _, _, m in inst.messages])
    assert process_state(pid) in ("S", "R")
    assert Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1] == str(os.getpid())
    assert inst.initialize() == OK and inst.step(0.0, DT) == OK
    inst.free()
    assert process_state(pid) is None


def test_a_dead_child_is_fatal_for_its_instance_only(fmus, monkeypatch):
    """The child killed between two calls: the next call returns fmi2Fatal with one
    message saying how it died, every later one fmi2Fatal; the host and another
    instance go on."""
    monkeypatch.setenv(CHILD, "child")
    victim = Instance(fmus["ArmController"], "victim")
    other = Instance(fmus["ArmController"], "other")
    for inst in (victim, other):
        assert inst.initialize() == OK and inst.step(0.0, DT) == OK
    pid = child_pid([m for _, _, m in victim.messages])
    os.kill(pid, signal.SIGKILL)
    wait_gone(pid)
    assert victim.step(DT, DT) == FATAL
    (message,) = victim.errors()
    assert message.startswith(f"fmi2DoStep at t = 0.001: the FMU's child process (pid {pid}, "
                              f"Python {sys.version.split()[0]}) was killed by signal 9"), message
    assert "free it and instantiate the FMU again" in message
    assert victim.step(DT, DT) == FATAL
    assert other.step(DT, DT) == OK
    victim.free()
    other.free()


# ------------------------------------------------- the same FMU, in and out of process
def _transcript(fmu: Path, name: str, out_of_process: bool, monkeypatch):
    """Every kind of call of ArmController, what it returned and logged."""
    if out_of_process:
        monkeypatch.setenv(CHILD, "child")
    else:
        monkeypatch.delenv(CHILD, raising=False)
    inst = Instance(fmu, name)
    fresh = Instance(fmu, name + "-fresh")
    monkeypatch.delenv(CHILD, raising=False)
    outputs = ["tau1", "tau2", "e1_1", "e1_2", "q_hat1", "q_hat2", "q_dot_hat1", "q_dot_hat2"]
    log = []

    def run(steps, t):
        for k in range(steps):
            inst.set(q1=0.1 + 0.01 * k, q2=0.05, q_ref1=0.2, q_ref2=0.15 + 0.001 * k)
            log.append(inst.get(outputs))
            log.append(inst.step(t, DT))
            t += DT
        return t

    log.append(inst.initialize(R_11=1e-12, R_22=1e-12, integral=True))
    log.append(inst.slave.getBoolean([inst.vr("integral"), inst.vr("observer")]))
    t = run(10, 0.0)
    state = inst.slave.getFMUstate()
    after = run(10, t)
    inst.slave.setFMUstate(state)
    log.append(("restored", after, run(10, t)))
    serialized = inst.slave.serializeFMUstate(state)
    log.append(("bytes", len(serialized)))
    assert fresh.initialize(R_11=1e-12, R_22=1e-12, integral=True) == OK
    fresh.slave.setFMUstate(fresh.slave.deSerializeFMUstate(serialized))
    fresh_t = t
    for k in range(10):
        fresh.set(q1=0.1 + 0.01 * k, q2=0.05, q_ref1=0.2, q_ref2=0.15 + 0.001 * k)
        log.append(("fresh", fresh.get(outputs), fresh.step(fresh_t, DT)))
        fresh_t += DT
    inst.slave.freeFMUstate(state)
    # refusals: each leaves the instance as it was
    log.append(inst.call(inst.slave.setReal, [inst.vr("Ts")], [2e-3]))
    log.append(inst.call(inst.slave.setReal, [inst.vr("R_11")], [-1.0]))
    inst.set(q1=float("nan"))
    log.append(inst.step(after, DT))
    inst.set(q1=0.1)
    log.append(inst.step(after, DT))
    log.append(inst.call(inst.slave.reset))
    log.append(inst.initialize(R_11=1e-12, R_22=1e-12, integral=True))
    run(5, 0.0)
    log.append(inst.call(inst.slave.terminate))
    messages = [m for _, _, m in inst.messages + fresh.messages]
    inst.free()
    fresh.free()
    return log, inst.errors(), messages


def test_out_of_process_is_in_process_call_for_call(fmus, monkeypatch):
    """ArmController in this process and in a child, driven alike through every kind of
    FMI call (parameters, Boolean get, steps, FMU state get/set, serialised into a fresh
    instance, refused sets, a non-finite input, reset, terminate): the same values bit
    for bit, the same statuses and the same logged messages."""
    inside = _transcript(fmus["ArmController"], "arm", False, monkeypatch)
    outside = _transcript(fmus["ArmController"], "arm", True, monkeypatch)
    assert outside[0] == inside[0]
    assert outside[1] == inside[1]
    assert [e.split(":")[0] for e in inside[1]] == ["fmi2SetReal", "fmi2SetReal", "fmi2DoStep"]
    assert "input q1 = nan is not finite" in inside[1][2]
    children = [m for m in outside[2] if "running in a child process" in m]
    assert len(children) == 2 and all(f"{CHILD}=child" in m for m in children), outside[2]
    # where the code came from: the FMU's package either way; numpy the host's in
    # process, the FMU's own in the child
    origin = re.compile(r"taylor_npc from (\S+); numpy \S+ from (\S+)")
    inside_from = [origin.search(m).groups() for m in inside[2] if origin.search(m)]
    outside_from = [origin.search(m).groups() for m in outside[2] if origin.search(m)]
    assert len(inside_from) == len(outside_from) == 3  # inst, fresh, inst after fmi2Reset
    # The same package of the FMU (npc_fmu_<hash>/taylor_npc) in both modes; its folder
    # is the child's own extraction out of process, and in process the extraction this
    # process imported it from first (another test of this worker may have loaded the
    # same FMU from another folder: a package is imported once per process).
    package = [Path(a).relative_to(Path(a).parents[2]) for a, _ in inside_from]
    assert package == [Path(a).relative_to(Path(a).parents[2]) for a, _ in outside_from]
    assert all(p.parts[0] == "resources" and p.parts[1].startswith("npc_fmu_")
               for p in package)
    import numpy
    assert all(b == os.path.dirname(numpy.__file__) for _, b in inside_from)
    assert all(b.endswith("/resources/python/site-packages/numpy") for _, b in outside_from)
    rest = [m for m in outside[2] if m not in children and not origin.search(m)]
    assert rest == [m for m in inside[2] if not origin.search(m)]
    assert not [m for m in inside[2] if "child process" in m]


@pytest.mark.parametrize("damage,expected", [
    ("resources/npc_fmu/boot.py", "cannot read"),
    ("binaries/linux64/npc_fmu_child", "its launcher"),
])
def test_a_damaged_fmu_fails_at_instantiate_in_a_child_too(fmus, matrix_host, tmp_path, damage,
                                                            expected):
    """Out of process, a damaged FMU is one logged message and NULL, as in process."""
    unzipped = extract(fmus["ArmController"], tmp_path / "fmu")
    (unzipped / damage).unlink()
    args = [str(matrix_host), "seq", "1", repr(DT), fmu_arg(fmus["ArmController"], unzipped)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=GUARD,
                          env={**HOST_ENV, CHILD: "child"})
    errors = logged_errors(proc.stdout)
    assert proc.returncode == 0 and "FAILED ArmController instantiate" in proc.stdout
    assert len(errors) == 1 and expected in errors[0] and Path(damage).name in errors[0], errors
    assert "fmi2Instantiate" in errors[0] and "symbol" not in proc.stdout + proc.stderr


def test_an_unknown_process_mode_is_one_message(fmus, arm_extracted, matrix_host):
    args = [str(matrix_host), "seq", "1", repr(DT), fmu_arg(fmus["ArmController"], arm_extracted)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=GUARD,
                          env={**HOST_ENV, CHILD: "sideways"})
    errors = logged_errors(proc.stdout)
    assert proc.returncode == 0 and "FAILED ArmController instantiate" in proc.stdout
    assert len(errors) == 1 and f"{CHILD}=sideways: expected auto" in errors[0], proc.stdout


# ------------------------------------------------ hosts this machine does not have
FAKE_PYTHON = r'''
#include <dlfcn.h>
#include <stdlib.h>
#ifdef LOAD_LOCAL
/* A host that embeds another Python privately: nothing of it is global. */
__attribute__((constructor)) static void load(void)
{
    if (!dlopen(getenv("OTHER_LIBPYTHON"), RTLD_NOW | RTLD_LOCAL))
        abort();
}
#else
/* What an interpreter of another flavour exports, as the export library sees it. */
const char *Py_GetVersion(void) { return getenv("FAKE_PY_VERSION"); }
#endif
#ifdef FAKE_FREE_THREADED
void _Py_DecRefShared(void *op) { (void)op; }
#endif
#ifdef FAKE_DEBUG
void _Py_NegativeRefcount(const char *f, int l, void *op) { (void)f; (void)l; (void)op; }
#endif
'''

FLAVOURS = {
    # id: (defines, Py_GetVersion, what the reason names)
    "free-threaded-3.13": ([], "3.13.0 experimental free-threading build (main, Oct  8 2024)",
                           "Python 3.13.0 experimental free-threading build"),
    "free-threaded-same-minor": (["-DFAKE_FREE_THREADED"], f"{MINE}.7 (main, Jan  1 2026)",
                                 f"Python {MINE}.7, free-threaded"),
    "debug-same-minor": (["-DFAKE_DEBUG"], f"{MINE}.7 (main, Jan  1 2026)",
                         f"Python {MINE}.7, a debug build"),
    "no-interpreter-behind-the-version": ([], f"{MINE}.7 (main, Jan  1 2026)",
                                          "the Python library has no symbol"),
    "another-libpython-loaded-locally": (["-DLOAD_LOCAL"], "", "the host process has loaded "),
}


def _other_libpython():
    """A libpython of another minor version on this machine, or None."""
    for lib in sorted(glob.glob("/root/.pyenv/versions/3.*/lib/libpython3.*.so.1.0")):
        if f"libpython{MINE}." not in lib:
            return lib
    return None


@pytest.fixture(scope="session")
def arm_extracted(fmus, tmp_path_factory):
    return extract(fmus["ArmController"], tmp_path_factory.mktemp("oop_arm"))


@pytest.fixture(scope="session")
def arm_reference(fmus):
    """ArmController's outputs after 50 steps of 1 ms with its defaults, in this venv."""
    from test_fmu_portable import real_outputs
    inst = Instance(fmus["ArmController"], "reference")
    assert inst.initialize() == OK
    t = 0.0
    for _ in range(50):
        assert inst.step(t, DT) == OK
        t += DT
    values = inst.get([v.name for v in real_outputs(fmus["ArmController"])])
    inst.free()
    return values


@pytest.mark.parametrize("flavour", sorted(FLAVOURS))
def test_a_host_of_another_flavour_runs_the_fmu_in_a_child(fmus, arm_extracted, arm_reference,
                                                           tmp_path, flavour):
    """A C host that exports what a free-threaded or a debug interpreter exports (or a
    Py_GetVersion with no interpreter behind it): the FMU never calls into it; it runs
    in a child on its own Python, with the in-process values bit for bit."""
    import fmpy
    defines, version, reason = FLAVOURS[flavour]
    other = _other_libpython()
    if "-DLOAD_LOCAL" in defines:
        if other is None:
            pytest.skip("no libpython of another minor version on this machine")
        reason += other
    (tmp_path / "fake_python.c").write_text(FAKE_PYTHON)
    host = tmp_path / "host"
    subprocess.run(["gcc", "-std=c99", "-rdynamic", *defines,
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(ROOT / "tests" / "c_host" / "fmi2_matrix_host.c"),
                    str(tmp_path / "fake_python.c"), "-o", str(host), "-ldl"],
                   check=True, env=HOST_ENV)
    args = [str(host), "seq", "50", repr(DT), fmu_arg(fmus["ArmController"], arm_extracted)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=GUARD,
                          env={**HOST_ENV, "FAKE_PY_VERSION": version,
                               "OTHER_LIBPYTHON": other or ""})
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("EXIT"), proc.stdout + proc.stderr
    ok, failed = parse_results(proc.stdout)
    assert failed == [] and ok["ArmController"] == arm_reference, proc.stdout
    (line,) = [x for x in proc.stdout.splitlines() if "running in a child process" in x]
    assert reason in line and f"on the FMU's own Python {MINE}." in line, line


# ------------------------------------------------------------------- the glibc floor
GLIBC_SHIM = r'''
#include <stdlib.h>
/* The machine's glibc as the FMU's check sees it. */
const char *gnu_get_libc_version(void) { return getenv("NPC_TEST_GLIBC"); }
'''


@pytest.fixture(scope="session")
def glibc_shim(tmp_path_factory):
    where = tmp_path_factory.mktemp("glibc_shim")
    (where / "shim.c").write_text(GLIBC_SHIM)
    subprocess.run(["gcc", "-shared", "-fPIC", str(where / "shim.c"), "-o",
                    str(where / "shim.so")], check=True, env=HOST_ENV)
    return where / "shim.so"


@pytest.fixture(scope="session")
def matrix_host(tmp_path_factory):
    return compile_host("fmi2_matrix_host.c", tmp_path_factory.mktemp("oop_mhost") / "host")


def _runtime_cfg(unzipped: Path) -> dict:
    lines = (unzipped / "resources" / "npc_fmu" / "runtime.cfg").read_text().splitlines()
    return dict(line.split("=", 1) for line in lines if "=" in line and not line.startswith("#"))


def _glibc_needs(binary: Path):
    """The highest GLIBC_x.y among the version needs of ``binary`` (readelf -V)."""
    out = subprocess.run(["readelf", "-V", str(binary)], capture_output=True, text=True,
                         env=HOST_ENV).stdout
    versions = [tuple(map(int, v)) for v in re.findall(r"Name: GLIBC_(\d+)\.(\d+)", out)]
    return max(versions, default=(2, 0))


def test_the_recorded_glibc_floor_is_what_the_bundled_binaries_need(arm_extracted):
    """runtime.cfg's glibc= is the newest glibc symbol version any binary of the FMU
    needs (read here with readelf, the build reads objdump); the export library itself
    needs no more than 2.17, so that it loads on an older machine and says so."""
    cfg = _runtime_cfg(arm_extracted)
    binaries = [p for p in arm_extracted.rglob("*") if p.is_file()
                and (".so" in p.name or p.name == "npc_fmu_child")]
    needs = {p: _glibc_needs(p) for p in binaries}
    floor = max(needs.values())
    assert cfg["glibc"] == "%d.%d" % floor
    assert needs[arm_extracted / cfg["glibc_from"]] == floor
    assert needs[arm_extracted / "binaries" / "linux64" / "ArmController.so"] <= (2, 17)


def _lower(floor: str):
    major, minor = map(int, floor.split("."))
    return [f"{major}.{minor - 1}", "2.9", "1.99"] if (major, minor) > (2, 9) else ["1.99"]


@pytest.mark.parametrize("mode", ["in-process", "child"])
def test_an_older_glibc_is_one_message_and_null(fmus, arm_extracted, arm_reference,
                                                glibc_shim, matrix_host, mode):
    """gnu_get_libc_version reporting a glibc older than the recorded floor (compared as
    numbers: 2.9 is older than 2.35): fmi2Instantiate logs one message naming both and
    the file that needs the floor, and returns NULL, before any libpython is loaded or
    any child started; the floor itself and newer ones run."""
    cfg = _runtime_cfg(arm_extracted)
    floor = cfg["glibc"]
    env = {**HOST_ENV, "LD_PRELOAD": str(glibc_shim)}
    if mode == "child":
        env[CHILD] = "child"
    args = [str(matrix_host), "seq", "50", repr(DT), fmu_arg(fmus["ArmController"], arm_extracted)]
    for older in _lower(floor):
        proc = subprocess.run(args, capture_output=True, text=True, timeout=GUARD,
                              env={**env, "NPC_TEST_GLIBC": older})
        assert proc.returncode == 0, proc.stdout + proc.stderr
        errors = logged_errors(proc.stdout)
        assert len(errors) == 1 and "FAILED ArmController instantiate" in proc.stdout, proc.stdout
        assert (f"needs glibc {floor} or newer ({cfg['glibc_from']} was built against it) and "
                f"this machine has glibc {older}") in errors[0], errors
        assert "child process" not in proc.stdout and "symbol" not in proc.stdout + proc.stderr
    major, minor = map(int, floor.split("."))
    for newer in (floor, f"{major}.{minor + 10}", "3.0"):
        proc = subprocess.run(args, capture_output=True, text=True, timeout=GUARD,
                              env={**env, "NPC_TEST_GLIBC": newer})
        ok, failed = parse_results(proc.stdout)
        assert failed == [] and ok["ArmController"] == arm_reference, proc.stdout + proc.stderr
        assert ("running in a child process" in proc.stdout) == (mode == "child")


def test_a_python_host_it_joins_needs_no_glibc_check(fmus, glibc_shim, tmp_path):
    """Joining the host's interpreter loads none of the FMU's bundled binaries: an fmpy
    host of the FMU's Python runs it whatever glibc the check would see."""
    script = tmp_path / "fmpy_host.py"
    script.write_text(FMPY_HOST)
    proc = subprocess.run([sys.executable, str(script), str(fmus["ArmController"]), "short"],
                          capture_output=True, text=True, timeout=GUARD,
                          env={**HOST_ENV, "LD_PRELOAD": str(glibc_shim),
                               "NPC_TEST_GLIBC": "2.17"})
    assert proc.returncode == 0 and "STEPPED" in proc.stdout, proc.stdout + proc.stderr
    assert "child process" not in proc.stdout and "glibc" not in proc.stdout


# ------------------------------------- logs, strings, integers and a growing block
CHATTY = r'''
"""A test FMU: logs `lines` messages per step, echoes a String parameter."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status


class Chatty(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.lines = 0.0
        self.word = "w"
        self.echo = ""
        self.steps = 0
        self.register_variable(Real("lines", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(String("word", causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.tunable))
        self.register_variable(String("echo", causality=Fmi2Causality.output,
                                      variability=Fmi2Variability.discrete))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))

    def do_step(self, current_time, step_size):
        for i in range(int(self.lines)):
            self.log("line %d of step %d: %s" % (i, self.steps, self.word[:40]),
                     Fmi2Status.warning if i % 7 == 3 else Fmi2Status.ok, "logAll")
        self.steps += 1
        self.echo = self.word + "|" + self.word[::-1]
        return True
'''


@pytest.fixture(scope="session")
def chatty_fmu(build_module, tmp_path_factory, fmu_cache):
    where = tmp_path_factory.mktemp("chatty")
    (where / "Chatty.py").write_text(CHATTY)
    return build_module.build_fmu(where / "Chatty.py", where / "fmu", light=True,
                                  cache=fmu_cache)


def _chat(fmu: Path, out_of_process: bool, monkeypatch):
    from fmpy.fmi2 import fmi2True
    if out_of_process:
        monkeypatch.setenv(CHILD, "child")
    inst = Instance(fmu, "chatty")
    monkeypatch.delenv(CHILD, raising=False)
    s = inst.slave
    assert inst.initialize() == OK
    s.setDebugLogging(fmi2True, [])
    seen = []
    calls = [(0, "short"), (3000, "x" * 300_000 + "é€"), (5, "again")]
    for k, (lines, word) in enumerate(calls):
        s.setString([inst.vr("word")], [word])
        s.setReal([inst.vr("lines")], [float(lines)])
        before = len(inst.messages)
        assert inst.step(k * 0.1, 0.1) == OK
        seen.append((inst.messages[before:], s.getString([inst.vr("echo")]),
                     s.getInteger([inst.vr("steps")])))
    inst.free()
    return seen


def test_logs_strings_and_integers_cross_the_process_boundary(chatty_fmu, monkeypatch):
    """3000 log records in one step (many times the block's log area, so the child
    flushes them to the host mid-call), a 300 kB String set and read back (the shared
    block grows both ways), an Integer: the child gives the host what the in-process
    instance gives, record for record, in order, with their statuses."""
    inside = _chat(chatty_fmu, False, monkeypatch)
    outside = _chat(chatty_fmu, True, monkeypatch)
    assert outside == inside
    records = inside[1][0]
    assert len(records) == 3000 and records[0][2].startswith("line 0 of step 1: xxx")
    assert records[2999][2].startswith("line 2999 of step 1")
    assert [status for status, _, _ in records[:8]] == [0, 0, 0, 1, 0, 0, 0, 0]
    word = "x" * 300_000 + "é€"
    assert inside[1][1] == [(word + "|" + word[::-1]).encode()] and inside[2][2] == [3]


def test_the_thread_that_instantiated_may_end(fmus, monkeypatch):
    """The child's parent-death signal comes when the thread that started it ends; a
    host whose worker thread instantiated the FMU goes on using it from another thread:
    the child stays (it exits only once the host process is gone)."""
    import threading
    monkeypatch.setenv(CHILD, "child")
    made = {}
    worker = threading.Thread(target=lambda: made.update(inst=Instance(fmus["ArmController"], "t")))
    worker.start()
    worker.join()
    inst = made["inst"]
    pid = child_pid([m for _, _, m in inst.messages])
    assert inst.initialize() == OK
    for k in range(20):
        assert inst.step(k * DT, DT) == OK, inst.errors()
    assert process_state(pid) in ("S", "R")
    inst.free()
    assert process_state(pid) is None


def test_a_serialized_state_moves_between_the_two_modes(fmus, monkeypatch):
    """A state serialised by the in-process instance, deserialised into one in a child
    (and back): each goes on exactly as the instance it came from."""
    monkeypatch.delenv(CHILD, raising=False)
    inside = Instance(fmus["ArmController"], "inside")
    monkeypatch.setenv(CHILD, "child")
    outside = Instance(fmus["ArmController"], "outside")
    monkeypatch.delenv(CHILD)
    for inst in (inside, outside):
        assert inst.initialize(R_11=1e-12, R_22=1e-12) == OK

    def steps(inst, t, n=10):
        out = []
        for k in range(n):
            inst.set(q1=0.1 + 0.02 * k, q_ref1=0.3)
            out.append(inst.get(["tau1", "tau2", "q_hat1"]))
            assert inst.step(t + k * DT, DT) == OK, inst.errors()
        return out

    steps(inside, 0.0)
    moved = inside.slave.serializeFMUstate(inside.slave.getFMUstate())
    expected = steps(inside, 10 * DT)
    outside.slave.setFMUstate(outside.slave.deSerializeFMUstate(moved))
    assert steps(outside, 10 * DT) == expected
    back = outside.slave.serializeFMUstate(outside.slave.getFMUstate())
    inside.slave.setFMUstate(inside.slave.deSerializeFMUstate(back))
    assert steps(inside, 20 * DT) == steps(outside, 20 * DT)
    inside.free()
    outside.free()


def test_a_forked_host_cannot_use_its_parents_instance(fmus, monkeypatch):
    """The child serves the process that started it: a fork of the host gets fmi2Error
    with one message from a call on the inherited instance; the parent goes on."""
    monkeypatch.setenv(CHILD, "child")
    inst = Instance(fmus["ArmController"], "forked")
    assert inst.initialize() == OK
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the fork: one call, its status and message to the parent, then out
        try:
            status = inst.step(0.0, DT)
            os.write(write, json.dumps([status, inst.errors()]).encode())
        finally:
            os._exit(0)
    os.close(write)
    with os.fdopen(read) as f:
        status, errors = json.loads(f.read())
    os.waitpid(pid, 0)
    assert status == ERROR and len(errors) == 1, errors
    assert "this instance belongs to process %d" % os.getpid() in errors[0], errors
    assert inst.step(0.0, DT) == OK
    inst.free()
