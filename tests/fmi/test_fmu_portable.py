"""Portable FMUs (issue 11): every FMU runs in a C host whatever its environment, with no
Python on the machine, next to any other of our FMUs, and lets the host exit cleanly.

Every host here is a real process started with an environment built explicitly
(``env`` is passed whole; nothing is inherited from the test runner): the C hosts are
compiled from ``tests/c_host/`` by gcc in the test, the Python hosts are this venv's
fmpy, another pyenv Python (other minor version: the FMU runs in a child process,
issue 21, tests/fmi/test_fmu_oop.py) and the system's Python 3.11.
"""
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmpy_tools import OK, Instance

ROOT = Path(__file__).resolve().parents[2]
STEPS, DT = 50, 1e-3
NMPC = "NmpcController"  # needs casadi, which it does not bundle (277 MB)
HOST_ENV_MINIMAL = {"PATH": "/usr/bin:/bin"}


def compile_host(source: str, out: Path) -> Path:
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                    str(ROOT / "tests" / "c_host" / source), "-o", str(out), "-ldl"],
                   check=True, env=HOST_ENV_MINIMAL)
    return out


@pytest.fixture(scope="session")
def matrix_host(tmp_path_factory):
    return compile_host("fmi2_matrix_host.c", tmp_path_factory.mktemp("mhost") / "matrix_host")


def real_outputs(fmu: Path):
    md = read_model_description(str(fmu))
    return [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"][:8]


def extract(fmu: Path, where: Path) -> Path:
    where.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(where)
    for so in (where / "binaries" / "linux64").glob("*.so*"):
        so.chmod(0o755)
    return where


def fmu_arg(fmu: Path, unzipped: Path, name: str = None) -> str:
    md = read_model_description(str(fmu))
    vrs = ",".join(str(v.valueReference) for v in real_outputs(fmu))
    lib = unzipped / "binaries" / "linux64" / f"{fmu.stem}.so"
    return f"{name or fmu.stem}|{lib}|{(unzipped / 'resources').as_uri()}|{md.guid}|{vrs}"


def parse_results(out: str):
    """``{name: [values]}`` from the host's OK lines, and the FAILED lines."""
    ok, failed = {}, []
    for line in out.splitlines():
        if line.startswith("OK "):
            fields = line.split()
            ok[fields[1]] = [float(x) for x in fields[3:]]
        elif line.startswith("FAILED "):
            failed.append(line)
    return ok, failed


@pytest.fixture(scope="session")
def extracted(fmus, tmp_path_factory):
    """Every FMU extracted once (read-only use), by name."""
    root = tmp_path_factory.mktemp("extracted")
    return {name: extract(path, root / name) for name, path in fmus.items()}


@pytest.fixture(scope="session")
def fmpy_reference(fmus):
    """Outputs after 50 steps of 1 ms with the default values, run through fmpy."""
    out = {}
    for name, fmu in fmus.items():
        inst = Instance(fmu, name)
        assert inst.initialize() == OK, inst.messages
        t = 0.0
        for _ in range(STEPS):  # t += dt, as the C hosts do
            assert inst.step(t, DT) == OK, inst.errors()
            t += DT
        out[name] = inst.get([v.name for v in real_outputs(fmu)])
        inst.free()
    return out


# --------------------------------------------------------- the environment matrix
def _python_dirs():
    """Every Python installation on this machine: folders to hide and files to mask."""
    import glob
    import sysconfig
    dirs = {sys.base_prefix, sys.prefix, sys.exec_prefix}
    dirs = {d for d in dirs if d not in ("/", "/usr", "/usr/local")}
    for pattern in ("/usr/lib/python3*", "/usr/local/lib/python3*", "/usr/lib64/python3*",
                    "/root/.pyenv", "/opt/python*", "/opt/conda"):
        dirs.update(p for p in glob.glob(pattern) if os.path.isdir(p) and not os.path.islink(p))
    files = set()
    for pattern in ("/usr/bin/python*", "/usr/local/bin/python*", "/bin/python*",
                    "/usr/lib/x86_64-linux-gnu/libpython*", "/usr/lib/libpython*",
                    "/usr/local/lib/libpython*", sysconfig.get_config_var("LIBDIR") + "/libpython*"):
        files.update(p for p in glob.glob(pattern) if os.path.isfile(p) and not os.path.islink(p))
    # a folder inside another hidden one is hidden with it
    dirs = {d for d in dirs if not any(d != o and d.startswith(o + "/") for o in dirs)}
    files = {f for f in files if not any(f.startswith(d + "/") for d in dirs)}
    return sorted(dirs), sorted(files)


def _bundled_library_copies(fmus):
    """The machine's copies of the libraries the FMUs bundle beside libpython (libffi...)."""
    import glob
    names = set()
    for fmu in fmus.values():
        for n in zipfile.ZipFile(fmu).namelist():
            base = n.rsplit("/", 1)[-1]
            if n.startswith("binaries/linux64/") and not base.startswith("libpython") \
                    and base not in (f"{fmu.stem}.so", "npc_fmu_child"):
                names.add(base.split(".so")[0] + ".so")
    found = set()
    for name in names:
        for folder in ("/usr/lib/x86_64-linux-gnu", "/lib/x86_64-linux-gnu", "/usr/lib64"):
            found.update(os.path.realpath(p) for p in glob.glob(f"{folder}/{name}*")
                         if os.path.isfile(p))
    return sorted(found)


def no_python_command(command, tmp_path, fmus=None):
    """``command`` in a mount namespace where no Python is installed (root only), nor
    the machine's copies of the libraries ``fmus`` bundle for their extension modules."""
    dirs, files = _python_dirs()
    script = ["set -e"]
    script += [f"mount -t tmpfs none '{d}'" for d in dirs]
    script += [f"mount --bind /dev/null '{f}'" for f in files]
    script += [f"mount --bind /dev/null '{f}'" for f in _bundled_library_copies(fmus or {})]
    # Prove the cell: no interpreter can start, no libpython can be loaded.
    script += ["for p in python3 python3.11 python; do ! command -v $p >/dev/null 2>&1 "
               "|| ! $p -c 1 >/dev/null 2>&1 || { echo PYTHON_STILL_THERE; exit 9; }; done",
               'exec env -i "$@"']
    (tmp_path / "nopython.sh").write_text("\n".join(script) + "\n")
    return ["unshare", "-m", "--propagation", "private", "/bin/sh",
            str(tmp_path / "nopython.sh")] + command


def make_cell(cell: str, tmp_path: Path):
    """(env, cwd, wrapper) of one cell of the matrix."""
    env, cwd = dict(HOST_ENV_MINIMAL), str(tmp_path)
    if cell == "empty":
        env = {}
    elif cell == "other-python-first":
        bindir = tmp_path / "otherbin"
        bindir.mkdir()
        (bindir / "python3").symlink_to("/usr/bin/python3")
        env["PATH"] = f"{bindir}:/usr/bin:/bin"
    elif cell == "pythonhome":
        env["PYTHONHOME"] = "/usr"
    elif cell == "pythonpath-fakes":
        fake = tmp_path / "fakes"
        for package in ("numpy", "taylor_npc", "pythonfmu", "encodings"):
            (fake / package).mkdir(parents=True)
            (fake / package / "__init__.py").write_text(
                f"raise ImportError('fake {package} from PYTHONPATH imported')\n")
        env["PYTHONPATH"] = str(fake)
    elif cell == "ld-library-path":
        unrelated = tmp_path / "unrelated"
        unrelated.mkdir()
        for lib in Path("/usr/lib/x86_64-linux-gnu").glob("libpython3*.so*"):
            (unrelated / lib.name).symlink_to(lib)  # another libpython, first in the path
        env["LD_LIBRARY_PATH"] = str(unrelated)
    elif cell == "cwd-root":
        cwd = "/"
    elif cell == "child-process":
        env["TAYLOR_NPC_FMU_PROCESS"] = "child"  # issue 21: each FMU in a child of its own
    return env, cwd


CELLS = ["path-usr-bin", "empty", "other-python-first", "pythonhome", "pythonpath-fakes",
         "ld-library-path", "cwd-root", "no-python", "child-process"]


@pytest.mark.parametrize("cell", CELLS)
def test_every_fmu_runs_in_every_environment(fmus, extracted, fmpy_reference, matrix_host,
                                             tmp_path, cell):
    """One C host process per cell runs all FMUs in turn (instantiate, initialise,
    50 steps of 1 ms, free); each gives fmpy's values bitwise, and its code, standard
    library and numpy come from the FMU's own folder."""
    args = [str(matrix_host), "seq", str(STEPS), repr(DT)]
    args += [fmu_arg(fmus[n], extracted[n]) for n in sorted(fmus)]
    env, cwd = make_cell(cell, tmp_path)
    if cell == "no-python":
        if os.geteuid() != 0 or shutil.which("unshare") is None:
            pytest.skip("the no-Python cell needs root and unshare (CI runs as root)")
        args = no_python_command(args, tmp_path, fmus)
    proc = subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert proc.stdout.rstrip().endswith("EXIT"), out
    ok, failed = parse_results(proc.stdout)
    expected_ok = set(fmus) - ({NMPC} if cell == "no-python" else set())
    assert set(ok) == expected_ok, out
    for name in expected_ok:
        assert ok[name] == fmpy_reference[name], name
        resources = extracted[name] / "resources"
        assert f"taylor_npc from {resources}/npc_fmu_" in out, out
    if cell == "child-process":
        # Each FMU's own interpreter in its own child, numpy from its own folder.
        for name in expected_ok:
            assert f"from {extracted[name] / 'resources'}/python/site-packages/numpy" in out
        children = [x for x in out.splitlines() if "running in a child process" in x]
        assert len(children) == len(fmus), out
    else:
        # The one interpreter of the process was started by the first FMU, from its folder.
        first = extracted[sorted(fmus)[0]] / "resources"
        assert f"from {first}/python/site-packages/numpy" in out, out
    if cell == "no-python":
        assert failed == [f"FAILED {NMPC} instantiate"], out
        message = next(line for line in out.splitlines() if "needs casadi" in line)
        assert "fmi2Instantiate" in message and "pip install" in message, message
    else:
        assert failed == [], out
    assert "symbol" not in out and "Traceback" not in out, out


# -------------------------------------------------------------------- isolation
def test_all_nine_interleaved_freed_and_deleted_in_one_c_process(fmus, fmpy_reference,
                                                                 matrix_host, tmp_path):
    """All FMUs stepped interleaved in one process, freed in reverse order, each
    extracted folder deleted right after its free; then the first FMU instantiated
    again from another copy still runs (its code was imported eagerly at
    instantiate, nothing is read from the deleted folders)."""
    names = sorted(fmus)
    args = [str(matrix_host), "mix-rm", str(STEPS), repr(DT)]
    for name in names:
        unzipped = extract(fmus[name], tmp_path / name)
        args.append(fmu_arg(fmus[name], unzipped))
    extract(fmus[names[0]], tmp_path / f"{names[0]}.copy")
    proc = subprocess.run(args, capture_output=True, text=True, env=HOST_ENV_MINIMAL,
                          cwd=str(tmp_path), timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("EXIT"), out
    ok, failed = parse_results(proc.stdout)
    assert failed == [], out
    assert set(ok) == set(names) | {"again"}, out
    for name in names:
        assert ok[name] == fmpy_reference[name], name
        assert not (tmp_path / name).exists()
    assert ok["again"] == fmpy_reference[names[0]]


def test_all_nine_in_fmpy_interleaved_freed_in_random_order_and_deleted(fmus, fmpy_reference):
    """The same in a Python host: fmpy, one process, folders deleted after free, then
    ``fmpy.simulate_fmu`` over every FMU (it extracts, frees and deletes each)."""
    import random
    import fmpy

    names = sorted(fmus)
    instances = {n: Instance(fmus[n], n) for n in names}
    for inst in instances.values():
        assert inst.initialize() == OK
    t = 0.0
    for _ in range(STEPS):
        for n in names:
            assert instances[n].step(t, DT) == OK, instances[n].errors()
        t += DT
    order = names[:]
    random.Random(11).shuffle(order)
    for n in order:
        inst = instances[n]
        assert inst.get([v.name for v in real_outputs(fmus[n])]) == fmpy_reference[n]
        inst.free()
        shutil.rmtree(inst.unzip_dir)
    for n in names:
        result = fmpy.simulate_fmu(str(fmus[n]), stop_time=STEPS * DT, step_size=DT,
                                   output_interval=DT)
        assert len(result) >= STEPS
        assert all(result[v.name][-1] == pytest.approx(fmpy_reference[n][i], rel=1e-9,
                                                       abs=1e-12)
                   for i, v in enumerate(real_outputs(fmus[n]))), n


@pytest.fixture(scope="session")
def changed_core_fmu(build_module, tmp_path_factory, fmu_cache):
    """ArmController built from a copy of the core with one constant changed: the
    alpha_1..alpha_3 of (11) doubled (a different, still stable law)."""
    tmp = tmp_path_factory.mktemp("changed_core")
    core = tmp / "taylor_npc"
    shutil.copytree(build_module.CORE, core, ignore=shutil.ignore_patterns("__pycache__"))
    law = core / "control" / "law_arm.py"
    text = law.read_text()
    old = 'out[name] = a[k]["Q1"](h) * Q1 + a[k]["Q2"](h) * Q2  # Eq. (11)'
    assert old in text
    law.write_text(text.replace(old, 'out[name] = 2.0 * (a[k]["Q1"](h) * Q1 + '
                                     'a[k]["Q2"](h) * Q2)  # changed for the test'))
    return build_module.build_fmu(build_module.ADAPTERS["ArmController"], tmp / "fmus",
                                  [*build_module.COMMON_FILES], core=core, cache=fmu_cache)


ARM_INPUTS = {"q1": 0.1, "q2": 0.1, "q_ref1": 0.2, "q_ref2": 0.15, "q_dot_ref1": 0.3}


def test_two_versions_of_the_core_keep_their_own_code_in_fmpy(fmus, changed_core_fmu):
    """The changed FMU's torque follows its own (doubled) alphas; the original's stays
    the original law's, although both are loaded in one process, interleaved."""
    from taylor_npc.control.scenarios import ArmScenario

    a, b = Instance(fmus["ArmController"], "a"), Instance(changed_core_fmu, "b")
    for inst in (a, b):
        assert inst.initialize(**ARM_INPUTS) == OK
    tau_a, tau_b = a.get(["tau1", "tau2"]), b.get(["tau1", "tau2"])
    core = ArmScenario().controller()
    y = [ARM_INPUTS["q1"], ARM_INPUTS["q2"], 0.0, 0.0]
    expected = core.evaluate(y, [0.2, 0.15], [0.3, 0.0], [0.0, 0.0])[0]
    assert tau_a == list(expected)
    assert tau_b != tau_a and all(abs(x) > 0 for x in tau_b)
    pa = next(m for _, _, m in a.messages if "taylor_npc from" in m)
    pb = next(m for _, _, m in b.messages if "taylor_npc from" in m)
    assert pa.split("npc_fmu_")[1][:16] != pb.split("npc_fmu_")[1][:16]
    assert a.step(0.0, DT) == OK and b.step(0.0, DT) == OK
    assert a.get(["tau1"]) != b.get(["tau1"])
    a.free()
    b.free()


def test_two_versions_of_the_core_in_one_c_process(fmus, changed_core_fmu, matrix_host,
                                                   tmp_path, fmpy_reference):
    args = [str(matrix_host), "mix", str(STEPS), repr(DT),
            fmu_arg(fmus["ArmController"], extract(fmus["ArmController"], tmp_path / "a"), "a"),
            fmu_arg(changed_core_fmu, extract(changed_core_fmu, tmp_path / "b"), "b")]
    proc = subprocess.run(args, capture_output=True, text=True, env=HOST_ENV_MINIMAL, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    ok, failed = parse_results(proc.stdout)
    assert failed == [] and set(ok) == {"a", "b"}, proc.stdout
    assert ok["a"] == fmpy_reference["ArmController"]
    assert ok["b"] != ok["a"]


# ------------------------------------------------------------------------ exits
@pytest.mark.parametrize("mode", ["seq", "nofree"])
def test_every_fmu_lets_a_c_host_exit_with_status_0(fmus, extracted, matrix_host, tmp_path,
                                                    mode):
    """After fmi2FreeInstance ("seq") and without freeing anything ("nofree"), NMPC
    (casadi) included; three runs each, since an exit-time fault may be intermittent."""
    args = [str(matrix_host), mode, "5", repr(DT)]
    args += [fmu_arg(fmus[n], extracted[n]) for n in sorted(fmus)]
    for run in range(3):
        proc = subprocess.run(args, capture_output=True, text=True, env=HOST_ENV_MINIMAL,
                              cwd=str(tmp_path), timeout=300)
        assert proc.returncode == 0, f"run {run}: {proc.stdout}{proc.stderr}"
        assert proc.stdout.rstrip().endswith("EXIT")
        ok, failed = parse_results(proc.stdout)
        assert set(ok) == set(fmus) and failed == [], proc.stdout


# ------------------------------------------------------------------ Python hosts
CTYPES_HOST = r'''
import ctypes, sys
lib = ctypes.CDLL(sys.argv[1])
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p)
messages = []
def log(env, name, status, category, message, *rest):
    messages.append((status, message.decode()))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", ctypes.c_void_p),
                ("freeMemory", ctypes.c_void_p), ("stepFinished", ctypes.c_void_p),
                ("componentEnvironment", ctypes.c_void_p)]
cb = Callbacks(LOGGER(log), None, None, None, None)
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                ctypes.POINTER(Callbacks), ctypes.c_int, ctypes.c_int]
c = lib.fmi2Instantiate(b"py", 1, sys.argv[3].encode(), sys.argv[2].encode(), ctypes.byref(cb), 0, 1)
status = []
if c:
    lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double,
                                        ctypes.c_double, ctypes.c_int, ctypes.c_double]
    lib.fmi2EnterInitializationMode.argtypes = [ctypes.c_void_p]
    lib.fmi2ExitInitializationMode.argtypes = [ctypes.c_void_p]
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    status.append(lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
    status.append(lib.fmi2EnterInitializationMode(c))
    status.append(lib.fmi2ExitInitializationMode(c))
    for k in range(50):
        status.append(lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1))
    lib.fmi2FreeInstance(c)
print("RESULT", "instance" if c else "NULL", max(status) if status else -1)
for s, m in messages:
    print("LOG", s, m)
print("ALIVE", sys.version.split()[0])
'''


def run_python_host(python: str, fmu: Path, unzipped: Path, tmp_path: Path):
    md = read_model_description(str(fmu))
    script = tmp_path / "ctypes_host.py"
    script.write_text(CTYPES_HOST)
    lib = unzipped / "binaries" / "linux64" / f"{fmu.stem}.so"
    proc = subprocess.run([python, "-I", str(script), str(lib), (unzipped / "resources").as_uri(),
                           md.guid], capture_output=True, text=True, env=HOST_ENV_MINIMAL,
                          timeout=120)
    return proc


def _other_python(minor_differs: bool):
    import glob
    mine = "%d.%d" % sys.version_info[:2]
    for exe in sorted(glob.glob("/root/.pyenv/versions/3.*/bin/python3")) + \
            ["/usr/bin/python3.12", "/usr/bin/python3.11", "/usr/bin/python3.10"]:
        if not os.path.isfile(exe) or os.path.realpath(exe).startswith(
                os.path.realpath(sys.base_prefix)):
            continue
        version = subprocess.run([exe, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                                 capture_output=True, text=True, env=HOST_ENV_MINIMAL).stdout.strip()
        if (version != mine) == minor_differs:
            return exe, version
    return None, None


def test_python_host_of_another_minor_version_runs_the_fmu_in_a_child_process(fmus, extracted,
                                                                           tmp_path):
    """Issue 21: no longer refused. The FMU runs its own Python in a child process,
    says so once (with loggingOn), and the host goes on."""
    exe, version = _other_python(minor_differs=True)
    if exe is None:
        pytest.skip("no Python of another minor version on this machine")
    proc = run_python_host(exe, fmus["ArmController"], extracted["ArmController"], tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "RESULT instance 0" in proc.stdout, proc.stdout
    assert not [line for line in proc.stdout.splitlines() if line.startswith("LOG 3")]
    mine = "%d.%d" % sys.version_info[:2]
    (line,) = [x for x in proc.stdout.splitlines() if "running in a child process" in x]
    assert f"runs Python {version}" in line and f"own Python {mine}." in line, line
    assert f"ALIVE {version}" in proc.stdout


def test_python_host_of_the_same_minor_version_but_another_build_runs_the_fmu(fmus, extracted,
                                                                             tmp_path):
    """The system's Python 3.11 (Debian's build, no numpy installed) is ABI-compatible:
    the FMU runs in it, on the host's interpreter, with the FMU's bundled numpy."""
    exe, version = _other_python(minor_differs=False)
    if exe is None:
        pytest.skip("no other build of this Python minor version on this machine")
    proc = run_python_host(exe, fmus["ArmController"], extracted["ArmController"], tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "RESULT instance 0" in proc.stdout, proc.stdout
    resources = extracted["ArmController"] / "resources"
    assert f"taylor_npc from {resources}/npc_fmu_" in proc.stdout, proc.stdout


def test_fmpy_host_uses_its_own_interpreter_and_keeps_its_sys_path(fmus):
    before = list(sys.path)
    inst = Instance(fmus["ArmController"], "fmpy")
    assert inst.initialize() == OK
    line = next(m for _, _, m in inst.messages if "taylor_npc from" in m)
    import numpy
    assert f"from {os.path.dirname(numpy.__file__)}" in line  # the host's numpy
    cfg = (Path(inst.unzip_dir) / "resources" / "npc_fmu" / "runtime.cfg").read_text()
    package = next(x.split("=")[1] for x in cfg.splitlines() if x.startswith("package="))
    # the FMU's own package (imported from the first extraction of this same content in
    # this process, if an earlier test had one), never an installed taylor_npc
    assert f"/resources/{package}/taylor_npc" in line, line
    inst.free()
    assert sys.path == before


# ------------------------------------------------------------- failures (item 6)
def _instantiate_only(matrix_host, fmu, unzipped, env=None, wrapper=None):
    args = [str(matrix_host), "seq", "1", repr(DT), fmu_arg(fmu, unzipped)]
    if wrapper:
        args = wrapper(args)
    proc = subprocess.run(args, capture_output=True, text=True,
                          env=HOST_ENV_MINIMAL if env is None else env, timeout=120)
    errors = [line for line in proc.stdout.splitlines() if line.startswith("LOG")
              and "status=3" in line]
    return proc, errors


@pytest.mark.parametrize("damage,expected", [
    ("resources/npc_fmu/runtime.cfg", "cannot read"),
    ("resources/npc_fmu/boot.py", "cannot read"),
    ("binaries/linux64/libpython3.11.so.1.0", "The FMU's binaries folder is incomplete"),
    ("resources/python/lib/python311.zip", "Python module folder"),
])
def test_damaged_fmu_fails_at_instantiate_with_one_message(fmus, matrix_host, tmp_path, damage,
                                                           expected):
    if "3.11" in damage and sys.version_info[:2] != (3, 11):
        damage = damage.replace("3.11", "%d.%d" % sys.version_info[:2]).replace(
            "311", "%d%d" % sys.version_info[:2])
    unzipped = extract(fmus["ArmController"], tmp_path / "fmu")
    (unzipped / damage).unlink()
    proc, errors = _instantiate_only(matrix_host, fmus["ArmController"], unzipped)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "FAILED ArmController instantiate" in proc.stdout
    assert len(errors) == 1, proc.stdout
    assert "fmi2Instantiate" in errors[0] and expected in errors[0], errors
    assert str(Path(damage).name) in errors[0] or "libpython" in errors[0], errors
    assert "symbol" not in proc.stdout + proc.stderr


def test_error_goes_to_stderr_without_a_logger(fmus, tmp_path):
    """A host that passes no logger still gets the one line, on stderr."""
    unzipped = extract(fmus["ArmController"], tmp_path / "fmu")
    (unzipped / "resources/npc_fmu/runtime.cfg").unlink()
    guid = read_model_description(str(fmus["ArmController"])).guid
    code = ("import ctypes,sys; lib=ctypes.CDLL(sys.argv[1]); lib.fmi2Instantiate.restype="
            "ctypes.c_void_p; print('NULL' if not lib.fmi2Instantiate(b'x',1,sys.argv[3]."
            "encode(),sys.argv[2].encode(),None,0,0) else 'INST')")
    lib = unzipped / "binaries" / "linux64" / "ArmController.so"
    proc = subprocess.run([sys.executable, "-I", "-c", code, str(lib),
                           (unzipped / "resources").as_uri(), guid], capture_output=True,
                          text=True, env=HOST_ENV_MINIMAL)
    assert proc.stdout.strip() == "NULL", proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot read" in lines[0] and "runtime.cfg" in lines[0], lines


@pytest.fixture(scope="session")
def light_fmu(build_module, tmp_path_factory, fmu_cache):
    return build_module.build_fmu(build_module.ADAPTERS["ArmController"],
                                  tmp_path_factory.mktemp("light"),
                                  [*build_module.COMMON_FILES], light=True, cache=fmu_cache)


def test_light_fmu_is_small_and_runs_where_its_python_is(light_fmu, fmus, fmpy_reference,
                                                         matrix_host, tmp_path):
    assert light_fmu.stat().st_size < fmus["ArmController"].stat().st_size / 20
    names = zipfile.ZipFile(light_fmu).namelist()
    assert not any(n.startswith("resources/python/") for n in names)
    unzipped = extract(light_fmu, tmp_path / "light")
    args = [str(matrix_host), "seq", str(STEPS), repr(DT), fmu_arg(light_fmu, unzipped)]
    proc = subprocess.run(args, capture_output=True, text=True, env={}, cwd="/", timeout=120)
    ok, failed = parse_results(proc.stdout)
    assert proc.returncode == 0 and failed == [], proc.stdout + proc.stderr
    assert ok["ArmController"] == fmpy_reference["ArmController"]


def test_light_fmu_without_its_python_says_what_is_missing(light_fmu, matrix_host, tmp_path):
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare to hide the machine's Python (CI runs as root)")
    unzipped = extract(light_fmu, tmp_path / "light")
    proc, errors = _instantiate_only(matrix_host, light_fmu, unzipped, env={},
                                     wrapper=lambda a: no_python_command(a, tmp_path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "FAILED ArmController instantiate" in proc.stdout
    assert len(errors) == 1, proc.stdout
    message = errors[0]
    assert "light FMU" in message and sys.base_prefix in message, message
    assert "without --light" in message, message
    assert "symbol" not in proc.stdout + proc.stderr


# ---------------------------------------------------------------- bundle checks
def test_fmus_carry_no_scipy_and_their_sizes_are_reported(fmus):
    from conftest import report
    for name, fmu in sorted(fmus.items()):
        names = zipfile.ZipFile(fmu).namelist()
        assert not any("/scipy/" in n for n in names), name
        assert any(n.startswith("resources/python/site-packages/numpy/") for n in names)
        assert not any("taylor_npc/report" in n or "taylor_npc/study" in n for n in names), name
        size = fmu.stat().st_size
        report(f"{name}.fmu size", f"{size / 1e6:.1f} MB")
        assert size <= 40e6, (name, size)


def test_export_library_needs_no_libpython(fmus, extracted):
    """The binary references no Python symbol (linked with --no-undefined) and has no
    libpython among its needed libraries: nothing for the dynamic loader to miss."""
    so = extracted["ArmController"] / "binaries" / "linux64" / "ArmController.so"
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True,
                         env=HOST_ENV_MINIMAL).stdout
    assert "NEEDED" in dyn and "libpython" not in dyn, dyn
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                               text=True, env=HOST_ENV_MINIMAL).stdout
    assert not [s for s in undefined.split() if s.startswith(("Py", "_Py"))], undefined
