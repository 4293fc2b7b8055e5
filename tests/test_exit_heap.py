"""A Python host that ran our FMUs exits without corrupting its heap (pythonfmu's exit-order bug).

pythonfmu 0.7.0's library writes into its freed ``PyState`` block when the
process exits (see :mod:`fmus.runtime_state`); in a big process such as the
whole test suite that ended in glibc's "corrupted double-linked list" abort.
Whether glibc notices depends on the heap layout, but valgrind reports the
write every time, so the first test runs a minimal ctypes host (no fmpy)
under valgrind: before the fix it reports "Invalid read of size 4 ...
finalizePythonInterpreter". The other tests need no valgrind.
"""
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from helpers import c_host

# Unpack the FMU anew N times, instantiate and free each copy, exit: what fmpy.simulate_fmu does N times.
HOST = textwrap.dedent('''
    import ctypes, pathlib, sys, tempfile, zipfile, xml.etree.ElementTree as ET

    fmu, n = sys.argv[1], int(sys.argv[2])
    LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)


    class Callbacks(ctypes.Structure):
        _fields_ = [("logger", LOGGER), ("allocateMemory", ctypes.c_void_p), ("freeMemory", ctypes.c_void_p),
                    ("stepFinished", ctypes.c_void_p), ("componentEnvironment", ctypes.c_void_p)]


    callbacks = Callbacks(LOGGER(lambda *args: None))
    for i in range(n):
        folder = pathlib.Path(tempfile.mkdtemp(dir=sys.argv[3]))
        zipfile.ZipFile(fmu).extractall(folder)
        md = ET.parse(folder / "modelDescription.xml").getroot()
        lib = ctypes.CDLL(str(folder / "binaries" / "linux64" / (md.find("CoSimulation").get("modelIdentifier") + ".so")))
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
        c = lib.fmi2Instantiate(b"i%d" % i, 1, md.get("guid").encode(), (folder / "resources").as_uri().encode(),
                                ctypes.byref(callbacks), 0, 0)
        assert c, "fmi2Instantiate failed"
        lib.fmi2FreeInstance(c)
    released = [m for name, m in sys.modules.items() if name.startswith("fc_") and name.endswith(".runtime_state")]
    print("released at exit:", sum(len(m._LIBRARIES) for m in released))
''')

VALGRIND = ["valgrind", "--undef-value-errors=no", "--error-exitcode=9"]
needs_valgrind = pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the bug and the fix are Linux-only")


def run_host(tmp_path, fmu, copies, prefix=()):
    script = tmp_path / "host.py"
    script.write_text(HOST)
    env = {**os.environ, "PYTHONMALLOC": "malloc"}
    return subprocess.run([*prefix, sys.executable, str(script), str(fmu), str(copies), str(tmp_path)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300, check=False)


def assert_clean(done, log):
    report = log.read_text()
    assert "finalizePythonInterpreter" not in report, report
    assert done.returncode == 0 and "ERROR SUMMARY: 0 errors" in report, done.stderr + report


@needs_valgrind
def test_the_fmu_library_touches_no_freed_memory_at_exit(tmp_path, fmu_paths):
    log = tmp_path / "valgrind.log"
    assert_clean(run_host(tmp_path, fmu_paths["SatPbc"], 2, [*VALGRIND, f"--log-file={log}"]), log)


@needs_valgrind
@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_the_c_host_example_exits_cleanly_too(tmp_path, fmu_paths):
    """The C host, which calls nothing of pythonfmu's: the FMUs' loader loads libpython (no LD_PRELOAD) and
    releases each pythonfmu binary from an atexit handler, the copy that started Python last."""
    binary, dirs, env = c_host(tmp_path, fmu_paths)
    log = tmp_path / "valgrind.log"
    done = subprocess.run([*VALGRIND, f"--log-file={log}", str(binary), *dirs, "5", "0.001"], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=300, check=False)
    assert_clean(done, log)


def test_every_library_copy_is_released_before_the_exit_handlers(tmp_path, fmu_paths):
    """Each unpacked copy that served an instance is remembered, and the process exits cleanly."""
    done = run_host(tmp_path, fmu_paths["FlexJointPlant"], 5)
    assert done.returncode == 0 and "corrupted" not in done.stderr, done.stderr
    assert "released at exit: 5" in done.stdout


def test_nothing_is_released_when_the_runtime_started_the_interpreter(monkeypatch, tmp_path):
    """A C host's interpreter is owned by the runtime's PyState: releasing it would finalize Python."""
    from fmus import runtime_state

    monkeypatch.setattr(sys, "orig_argv", [])
    assert runtime_state.runtime_started_interpreter()
    assert runtime_state.release_at_exit(str(tmp_path / "resources")) is None
    assert runtime_state.release_at_exit(None) is None
