"""The FMUs' Linux binary is a C loader in front of pythonfmu's (orchestrator/fmu/loader).

It exports every FMI function of the runtime's binary and forwards it; it loads libpython where the host
has none (no LD_PRELOAD), saying what it tried when it finds none; it gives each instance its own logger;
and a call during which the model logged an error returns fmi2Error / fmi3Error. The C-host checks run a
small FMI 2.0 host, PROBE, that prints every message it gets (with its componentEnvironment) and every
status; the two-FMU checks in a Python host use fmpy.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

from helpers import c_host
from orchestrator.fmu import binary

ROOT = Path(__file__).resolve().parents[1]
needs_cc = pytest.mark.skipif(binary.find_compiler() is None, reason="needs a C compiler")
needs_nm = pytest.mark.skipif(shutil.which("nm") is None or shutil.which("objdump") is None, reason="needs binutils")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the loader is for Linux")

# An FMI 2.0 host: "fmu=DIR" opens an unzipped FMU (its componentEnvironment is its 1-based index), "real=NAME=VALUE"
# and "string=NAME=VALUE" set a parameter or input of the last one before exitInitializationMode, "quiet" turns
# logging off for the FMUs that follow. Each FMU is initialised and takes one doStep of 1 ms.
PROBE = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocate)(size_t, size_t);
    void (*free)(void *);
    void (*step_finished)(void *, int);
    void *environment;
} Callbacks;

static void logger(void *environment, const char *name, int status, const char *category, const char *message, ...) {
    char text[16384];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args); /* the FMI 2.0 logger takes a printf format */
    va_end(args);
    printf("log %ld %s %d %s\n", (long)(size_t)environment, name, status, text);
    fflush(stdout);
}

static char xml[1 << 17];

static unsigned vr(const char *name) {
    char key[256];
    snprintf(key, sizeof key, "name=\"%s\"", name);
    const char *at = strstr(xml, key);
    if (!at) { printf("no variable %s\n", name); exit(2); }
    while (at > xml && *at != '<') at--;
    return (unsigned)strtoul(strstr(at, "valueReference=\"") + 16, NULL, 10);
}

static void attribute(const char *from, const char *key, char *out, size_t size) {
    const char *v = strstr(from, key) + strlen(key);
    snprintf(out, size, "%.*s", (int)strcspn(v, "\""), v);
}

int main(int argc, char **argv) {
    void *c[8] = {0};
    int (*f_setup)(void *, int, double, double, int, double), (*f_enter)(void *), (*f_exit)(void *);
    int (*f_real)(void *, const unsigned *, size_t, const double *), (*f_string)(void *, const unsigned *, size_t, const char **);
    int (*f_step)(void *, double, double, int), (*f_terminate)(void *);
    void (*f_free)(void *);
    void *libs[8];
    static Callbacks callbacks[8];
    int n = 0, logging = 1;
    for (int a = 1; a < argc; a++) {
        if (strcmp(argv[a], "quiet") == 0) { logging = 0; continue; }
        if (strncmp(argv[a], "fmu=", 4) == 0) {
            char path[4096], id[256], guid[256], uri[4200];
            const char *dir = argv[a] + 4;
            snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
            FILE *md = fopen(path, "r");
            xml[fread(xml, 1, sizeof xml - 1, md)] = 0;
            fclose(md);
            attribute(xml, " guid=\"", guid, sizeof guid);
            attribute(strstr(xml, "<CoSimulation"), "modelIdentifier=\"", id, sizeof id);
            snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
            void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 3; }
            libs[n] = lib;
            void *(*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int) =
                (void *(*)(const char *, int, const char *, const char *, const Callbacks *, int, int))dlsym(lib, "fmi2Instantiate");
            callbacks[n] = (Callbacks){logger, calloc, free, NULL, (void *)(size_t)(n + 1)};
            snprintf(uri, sizeof uri, "file://%s/resources", dir);
            char name[32];
            snprintf(name, sizeof name, "fmu%d", n + 1);
            c[n] = instantiate(name, 1, guid, uri, &callbacks[n], 0, logging);
            printf("instantiate %d %s\n", n + 1, c[n] ? "ok" : "failed");
            fflush(stdout);
            if (!c[n]) return 4;
            *(void **)&f_setup = dlsym(lib, "fmi2SetupExperiment");
            *(void **)&f_enter = dlsym(lib, "fmi2EnterInitializationMode");
            f_setup(c[n], 0, 0.0, 0.0, 0, 0.0);
            f_enter(c[n]);
            n++;
            continue;
        }
        char name[256];
        const char *value = strchr(strchr(argv[a], '=') + 1, '=') + 1;
        snprintf(name, sizeof name, "%.*s", (int)(value - 1 - strchr(argv[a], '=') - 1), strchr(argv[a], '=') + 1);
        unsigned ref = vr(name);
        *(void **)&f_real = dlsym(libs[n - 1], "fmi2SetReal");
        *(void **)&f_string = dlsym(libs[n - 1], "fmi2SetString");
        double number = strtod(value, NULL);
        int status = strncmp(argv[a], "real=", 5) == 0 ? f_real(c[n - 1], &ref, 1, &number)
                                                       : f_string(c[n - 1], &ref, 1, &value);
        printf("call %d set %s %d\n", n, name, status);
    }
    for (int i = 0; i < n; i++) {
        *(void **)&f_exit = dlsym(libs[i], "fmi2ExitInitializationMode");
        printf("call %d exitInitializationMode %d\n", i + 1, f_exit(c[i]));
        fflush(stdout);
    }
    for (int i = 0; i < n; i++) {
        *(void **)&f_step = dlsym(libs[i], "fmi2DoStep");
        printf("call %d doStep %d\n", i + 1, f_step(c[i], 0.0, 0.001, 1));
        fflush(stdout);
    }
    for (int i = 0; i < n; i++) {
        *(void **)&f_terminate = dlsym(libs[i], "fmi2Terminate");
        *(void **)&f_free = dlsym(libs[i], "fmi2FreeInstance");
        f_terminate(c[i]);
        f_free(c[i]);
    }
    printf("done\n");
    return 0;
}
"""


def c_host_env(**extra):
    """The environment of a C host: no preloaded library, no Python settings of this test run."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "VIRTUAL_ENV", "LD_PRELOAD", binary.LIBPYTHON_ENV))}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    folder = tmp_path_factory.mktemp("probe")
    (folder / "probe.c").write_text(PROBE)
    subprocess.run(["gcc", "-O2", "-Wall", "-o", str(folder / "probe"), str(folder / "probe.c"), "-ldl"], check=True)
    return folder / "probe"


def unzipped(fmu, folder):
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    return folder


def run_probe(probe, args, env=None, cwd=None):
    """PROBE's output as (messages, statuses, lines): messages (environment, status, text), statuses (fmu, call)."""
    done = subprocess.run([str(probe), *args], capture_output=True, text=True, env=env or c_host_env(), timeout=120,
                          cwd=cwd)
    messages, statuses = [], {}
    for line in done.stdout.splitlines():
        if line.startswith("log "):
            _, environment, _, status, text = line.split(" ", 4)
            messages.append((int(environment), int(status), text))
        elif line.startswith("call "):
            _, fmu, *call, status = line.split(" ")
            statuses[(int(fmu), " ".join(call))] = int(status)
    return messages, statuses, done


def defined_symbols(path):
    out = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def glibc_versions(path):
    out = subprocess.run(["objdump", "-T", str(path)], capture_output=True, text=True, check=True).stdout
    return {tuple(int(p) for p in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)\)", out)}


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmi_fmus(request):
    """(FMI version, model -> path) of the session's freshly built FMUs."""
    if request.param == 2:
        return 2, request.getfixturevalue("fmu_paths")
    root = request.getfixturevalue("fmu3_root") / "fmi3"
    return 3, {p.stem: p for p in root.glob("*.fmu")}


# -- 1. What the loader is: every FMI function, nothing newer from glibc, the standard's signatures --------------

@needs_nm
def test_the_loader_exports_every_fmi_function_of_the_runtime_binary(tmp_path, fmi_fmus):
    fmi, paths = fmi_fmus
    platform = binary.PLATFORMS[fmi]
    folder = unzipped(paths["SatPbc"], tmp_path / "fmu")
    loader, runtime = folder / "binaries" / platform / "SatPbc.so", folder / "binaries" / platform / "SatPbc_pythonfmu.so"
    assert binary.has_loader(paths["SatPbc"], fmi)
    prefix = f"fmi{fmi}"
    theirs, ours = defined_symbols(runtime), defined_symbols(loader)
    expected = {s for s in theirs if s.startswith(prefix)} | {"finalizePythonInterpreter"}
    assert len(expected) == {2: 34, 3: 75}[fmi] + 1  # FMI 2.0: the whole co-simulation API; FMI 3.0: all of it
    assert {s for s in ours if s.startswith((prefix, "finalize"))} == expected
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(loader)], capture_output=True, text=True).stdout
    assert "Py" not in undefined  # the loader itself needs no libpython
    assert max(glibc_versions(loader)) <= max(glibc_versions(runtime))  # loads wherever pythonfmu's binary does


@needs_cc
@pytest.mark.parametrize("fmi", [2, 3])
def test_the_loader_matches_the_fmi_standard_headers(tmp_path, fmi):
    """Compiled against the standard's own headers (which fmpy ships), every signature must agree."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    if not (headers / f"fmi{fmi}Functions.h").is_file():
        pytest.skip("fmpy ships no FMI headers")
    (tmp_path / binary.CONFIG_HEADER).write_text(binary.config_header("test"))
    command = [*binary.find_compiler(), "-fsyntax-only", "-Wall", "-Wextra", "-Werror", "-DFC_STANDARD_HEADERS",
               "-I", str(tmp_path), "-I", str(headers), str(binary.LOADER_DIR / binary.SOURCES[fmi])]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    plain = subprocess.run([*binary.find_compiler(), "-fsyntax-only", "-Wall", "-Wextra", "-Werror", "-I", str(tmp_path),
                            str(binary.LOADER_DIR / binary.SOURCES[fmi])], capture_output=True, text=True)
    assert plain.returncode == 0, plain.stderr


# -- 2. libpython: found without LD_PRELOAD, other versions, a clear message when there is none ------------------

def test_a_c_host_runs_two_fmus_without_preloading_and_each_message_reaches_its_instance(tmp_path, fmu_paths, probe):
    """Plant (environment 1) with a bad a1, controller (2) with a '%' in a string: the plant's error reaches
    the plant's logger only, with its componentEnvironment; statuses are fmi2Error where an error was logged."""
    plant = unzipped(fmu_paths["FlexJointPlant"], tmp_path / "plant")
    ctrl = unzipped(fmu_paths["SatIntPbc"], tmp_path / "ctrl")
    messages, statuses, done = run_probe(probe, [f"fmu={plant}", "real=a1=0.01", f"fmu={ctrl}",
                                                 "string=observer_method=100% %s%n"])
    assert done.returncode == 0 and "done" in done.stdout, done.stdout + done.stderr
    assert [m for m in messages if "loaded from" in m[2]] == [
        (1, 0, f"Python for this process loaded from {binary.libpython_record()[0][0]}, home {binary.python_home()}")]
    plant_errors = [m for m in messages if m[1] == 3 and "a1*a2" in m[2]]
    assert plant_errors and all(m[0] == 1 for m in plant_errors)  # the plant's logger, and only it
    ctrl_errors = [m for m in messages if m[1] == 3 and "observer_method" in m[2]]
    assert ctrl_errors and all(m[0] == 2 for m in ctrl_errors)
    assert any("'100% %s%n'" in m[2] for m in ctrl_errors), ctrl_errors  # '%' passed on literally, no crash
    assert statuses == {(1, "set a1"): 0, (2, "set observer_method"): 0,
                        (1, "exitInitializationMode"): 3, (2, "exitInitializationMode"): 3,
                        (1, "doStep"): 3, (2, "doStep"): 3}  # before: 0, 0 and fmi2Discard (2)


def test_a_c_host_gets_warnings_and_errors_with_logging_off(tmp_path, fmu_paths, probe):
    """Logging off: pythonfmu itself would drop every message; the loader passes on warnings and errors."""
    plant = unzipped(fmu_paths["FlexJointPlant"], tmp_path / "plant")
    messages, statuses, done = run_probe(probe, ["quiet", f"fmu={plant}", "real=i_m1=nan"])
    assert done.returncode == 0, done.stderr
    assert statuses[(1, "exitInitializationMode")] == 0
    assert statuses[(1, "doStep")] == 1  # fmi2Warning: a non-finite command (before: fmi2OK)
    assert messages and all(status >= 1 for _, status, _ in messages), messages
    assert any("i_m1 = nan" in text for _, _, text in messages)


def other_libpythons():
    """Shared libraries of other Python versions installed beside this interpreter (pyenv), newest first."""
    found = []
    for prefix in sorted(Path(sys.base_prefix).parent.glob("3.1[0-9]*"), reverse=True):
        for library in sorted(prefix.glob("lib/libpython3.1[0-9].so.1.0")):
            if f"{sys.version_info[0]}.{sys.version_info[1]}" not in library.name:
                found.append(library)
    return found


@pytest.mark.skipif(not other_libpythons(), reason="no other Python version installed beside this one")
@pytest.mark.parametrize("library", other_libpythons(), ids=lambda p: p.name)
def test_flexcosim_libpython_chooses_another_python(tmp_path, fmu_paths, probe, library):
    plant = unzipped(fmu_paths["FlexJointPlant"], tmp_path / "plant")
    messages, statuses, done = run_probe(probe, [f"fmu={plant}", "real=q_l1_0=0.2"],
                                         env=c_host_env(**{binary.LIBPYTHON_ENV: str(library)}))
    assert done.returncode == 0, done.stdout + done.stderr
    assert (1, 0, f"Python for this process loaded from {library}, home {library.parent.parent}") in messages
    assert statuses == {(1, "set q_l1_0"): 0, (1, "exitInitializationMode"): 0, (1, "doStep"): 0}


@needs_cc
def test_without_libpython_the_loader_says_what_it_tried(tmp_path, fmu_paths, probe, monkeypatch):
    """A loader whose build recorded no library and a Python version that does not exist."""
    monkeypatch.setattr(binary, "libpython_record", lambda: (["/nonexistent/lib/libpython3.99.so.1.0"], "3.99"))
    monkeypatch.setattr(binary, "LIBPYTHON_VERSIONS", ("3.98",))
    loader, reason = binary.compile_loader(2, "pythonfmu 0.7.0", tmp_path)
    assert reason is None
    plant = unzipped(fmu_paths["FlexJointPlant"], tmp_path / "plant")
    shutil.copy(loader, plant / "binaries" / "linux64" / "FlexJointPlant.so")
    messages, _, done = run_probe(probe, [f"fmu={plant}"])
    assert done.returncode == 4 and "instantiate 1 failed" in done.stdout, done.stdout + done.stderr
    ((environment, status, text),) = messages
    assert (environment, status) == (1, 3)
    for part in ["cannot load a Python shared library", "$FLEXCOSIM_LIBPYTHON (not set)",
                 "the build's /nonexistent/lib/libpython3.99.so.1.0 (no such file here)",
                 "libpython3.99.so.1.0 libpython3.99.so libpython3.98.so.1.0 libpython3.98.so",
                 "/usr/local/lib", "apt install libpython3.99", "set FLEXCOSIM_LIBPYTHON", "FLEXCOSIM_PYTHONHOME"]:
        assert part in text, text
    wrong = tmp_path / "libpython3.99.so"
    wrong.write_text("not a library\n" * 100)
    messages, _, done = run_probe(probe, [f"fmu={plant}"], env=c_host_env(**{binary.LIBPYTHON_ENV: str(wrong)}))
    assert done.returncode == 4 and f"{wrong} (" in messages[0][2] and "invalid ELF header" in messages[0][2]
    library = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    messages, statuses, done = run_probe(probe, [f"fmu={plant}"], env=c_host_env(**{binary.LIBPYTHON_ENV: str(library)}))
    assert done.returncode == 0 and statuses[(1, "doStep")] == 0, done.stdout + done.stderr
    conda = tmp_path / "conda"  # one of the searched names, in $CONDA_PREFIX/lib
    (conda / "lib").mkdir(parents=True)
    (conda / "lib" / "libpython3.98.so.1.0").symlink_to(library)
    messages, statuses, done = run_probe(probe, [f"fmu={plant}"], env=c_host_env(CONDA_PREFIX=str(conda)))
    assert done.returncode == 0 and statuses[(1, "doStep")] == 0, done.stdout + done.stderr
    assert (1, 0, f"Python for this process loaded from {conda}/lib/libpython3.98.so.1.0, "
                  f"home {sys.base_prefix}") in messages  # the installation the link leads to


@needs_cc
def test_a_libpython_without_its_standard_library_is_passed_over_and_a_home_can_be_given(tmp_path, fmu_paths, probe,
                                                                                         monkeypatch):
    """A copy of this Python's libpython in a folder of its own has no standard library above it: the loader
    says so and does not start it (that would end in a Fatal Python error); FLEXCOSIM_PYTHONHOME gives it one."""
    monkeypatch.setattr(binary, "libpython_record", lambda: (["/nonexistent/lib/libpython3.99.so.1.0"], "3.99"))
    monkeypatch.setattr(binary, "LIBPYTHON_VERSIONS", ("3.98",))
    loader, reason = binary.compile_loader(2, "pythonfmu 0.7.0", tmp_path)
    assert reason is None
    plant = unzipped(fmu_paths["FlexJointPlant"], tmp_path / "plant")
    shutil.copy(loader, plant / "binaries" / "linux64" / "FlexJointPlant.so")
    name = sysconfig.get_config_var("INSTSONAME")
    alone = tmp_path / "a" / "b" / "c" / name
    alone.parent.mkdir(parents=True)
    shutil.copy(Path(sysconfig.get_config_var("LIBDIR")) / name, alone)
    version = sysconfig.get_config_var("VERSION")
    messages, _, done = run_probe(probe, [f"fmu={plant}"], env=c_host_env(**{binary.LIBPYTHON_ENV: str(alone)}))
    assert done.returncode == 4 and "instantiate 1 failed" in done.stdout, done.stdout + done.stderr
    assert (f"{alone} (no standard library found: no lib/python{version}/os.py in {alone.parent} "
            f"{alone.parent.parent} {alone.parent.parent.parent})") in messages[0][2], messages
    home = {binary.LIBPYTHON_ENV: str(alone), binary.PYTHONHOME_ENV: sys.base_prefix}
    messages, statuses, done = run_probe(probe, [f"fmu={plant}"], env=c_host_env(**home))
    assert done.returncode == 0 and statuses[(1, "doStep")] == 0, done.stdout + done.stderr
    assert (1, 0, f"Python for this process loaded from {alone}, home {sys.base_prefix}") in messages
    wrong = {binary.LIBPYTHON_ENV: str(alone), binary.PYTHONHOME_ENV: str(tmp_path)}
    messages, _, done = run_probe(probe, [f"fmu={plant}"], env=c_host_env(**wrong))
    assert done.returncode == 4
    assert f"{alone} ($FLEXCOSIM_PYTHONHOME={tmp_path} has no lib/python{version}/os.py)" in messages[0][2]


def _first_python3(path):
    """The base prefix of the first ``python3`` on ``path``, or None if there is none."""
    found = shutil.which("python3", path=path)
    if found is None:
        return None
    done = subprocess.run([found, "-c", "import sys; print(sys.base_prefix)"], capture_output=True, text=True,
                          env={"PATH": path})
    return done.stdout.strip() if done.returncode == 0 else None


MINIMAL_PATH = "/usr/bin:/bin"


@pytest.mark.skipif(_first_python3(MINIMAL_PATH) in (None, sys.base_prefix),
                    reason=f"the first python3 on {MINIMAL_PATH} is the one that builds the FMUs")
@pytest.mark.parametrize("case", ["env -i", "PYTHONHOME of the other", "libpython preloaded"])
def test_a_c_host_in_a_minimal_environment_runs_the_builds_python(tmp_path, fmu_paths, cosim, case):
    """The FMUs are built by this Python, and the first python3 on a minimal PATH is another installation (here,
    pyenv's 3.11.7 and Debian's 3.11): a C host started under env -i took that one's standard library
    (before: Fatal ... ModuleNotFoundError: No module named 'math'). Whatever PATH, PYTHONHOME and the current
    folder say, the loader gives the interpreter the build's home."""
    from conftest import scenario

    host, dirs, _ = c_host(tmp_path, fmu_paths)
    env = {"PATH": MINIMAL_PATH}
    if case == "PYTHONHOME of the other":
        env["PYTHONHOME"] = _first_python3(MINIMAL_PATH)
    if case == "libpython preloaded":  # loaded by the host, not started: the loader gives it its home too
        env["LD_PRELOAD"] = binary.libpython_record()[0][0]
    here = tmp_path / "cwd"  # a folder that looks like an installation of this version
    (here / "lib" / f"python{sysconfig.get_config_var('VERSION')}").mkdir(parents=True)
    (here / "lib" / f"python{sysconfig.get_config_var('VERSION')}" / "os.py").write_text("raise ImportError\n")
    done = subprocess.run([str(host), *dirs, "1000", "0.001"], capture_output=True, text=True, env=env, cwd=here,
                          timeout=120)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    rows = [[float(v) for v in line.split()] for line in done.stdout.splitlines()]
    ours = cosim(scenario(stop=1.0)).table
    expected = ours[ours.index % 100 == 0][["plant.q_l1", "plant.q_l2", "plant.q_m1", "plant.q_m2"]].to_numpy()
    assert len(rows) == len(expected) == 11
    assert max(abs(a - b) for row, want in zip(rows, expected) for a, b in zip(row[1:], want)) <= 1e-12


# -- 3. Python hosts: the host's own Python; each message to its instance; honest statuses ----------------------

_TWO_LOGGERS = """
    import json, sys
    from fmpy import read_model_description, extract, calloc, free
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE,
                           fmi2CallbackFreeMemoryTYPE)
    from fmpy.fmi3 import FMU3Slave
    from fmpy.fmi1 import FMICallException

    fmi, got, slaves, keep = int(sys.argv[1]), {"plant": [], "ctrl": []}, {}, []
    for name, path in (("plant", sys.argv[2]), ("ctrl", sys.argv[3])):
        md = read_model_description(path)
        args = dict(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
        record = lambda *a, name=name: got[name].append([a[-3], a[-1].decode()])
        if fmi == 2:  # fmpy's FMU2Slave with callbacks of its own: each instance its own logger
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(record)
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            keep.append(callbacks)
            slave = FMU2Slave(**args)
            slave.instantiate(callbacks=callbacks, loggingOn=True)
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
        else:
            slave = FMU3Slave(**args)
            slave.instantiate(loggingOn=True, logMessage=record)
            slave.enterInitializationMode(startTime=0.0)
        slaves[name] = (slave, {v.name: v.valueReference for v in md.modelVariables})
    plant, refs = slaves["plant"]
    (plant.setReal if fmi == 2 else plant.setFloat64)([refs["a1"]], [0.01])
    statuses = {}
    for name, (slave, _) in slaves.items():
        try:
            slave.exitInitializationMode()
            statuses[name] = 0
        except FMICallException as error:
            statuses[name] = error.status
    print(json.dumps(dict(got=got, statuses=statuses)))
"""


def run_python(code, *args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], capture_output=True,
                          text=True, timeout=120, env=env, cwd=ROOT)


def test_in_fmpy_each_instance_gets_its_own_messages_and_a_bad_parameter_is_an_error(fmi_fmus):
    """Plant and controller in one fmpy process, each with a logger that records: the plant's error reaches
    the plant's logger only, and its exitInitializationMode returns fmi2Error / fmi3Error (before: OK)."""
    fmi, paths = fmi_fmus
    done = run_python(_TWO_LOGGERS, fmi, paths["FlexJointPlant"], paths["SatPbc"])
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["statuses"] == {"plant": 3, "ctrl": 0}
    plant, ctrl = result["got"]["plant"], result["got"]["ctrl"]
    assert any(status == 3 and "a1*a2" in text for status, text in plant), plant
    assert not any("a1*a2" in text for _, text in ctrl), ctrl
    assert not any("loaded from" in text for _, text in plant + ctrl)  # fmpy's own Python serves


def test_the_master_gets_each_message_at_its_own_instance(fmu_paths):
    """flexcosim's FmuInstance routes through fmpy's single logging proxy by componentEnvironment."""
    from orchestrator.cosim.instance import FmuError, FmuInstance

    with FmuInstance(fmu_paths["FlexJointPlant"], "plant") as plant, \
            FmuInstance(fmu_paths["SatPbc"], "ctrl") as ctrl:  # the controller, created last, used to get them all
        with pytest.raises(FmuError, match="plant: initialisation failed: fmi2ExitInitializationMode returned "
                                             "status 3 \\(error\\): \\[error\\] .*a1 = -1.0 must be finite"):
            plant.initialize({"a1": -1.0})
        ctrl.initialize()
        assert not any("a1" in m for m in ctrl.messages), ctrl.messages
        with pytest.raises(FmuError, match="plant: doStep at t = 0 failed: .*status 3 .*doStep refused: .*a1"):
            plant.step(0.0, 0.01)
        ctrl.step(0.0, 0.01)


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_simulate_fails_on_a_bad_parameter(request, fmi):
    path = request.getfixturevalue("fmu_paths")["FlexJointPlant"] if fmi == 2 else \
        request.getfixturevalue("fmu3_root") / "fmi3" / "FlexJointPlant.fmu"
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException, match="ExitInitializationMode failed with status 3"):
        simulate_fmu(str(path), start_values={"a1": -1.0}, stop_time=0.01, logger=lambda *a: None)
    done = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(path), "--start-values", "a1", "-1",
                           "--stop-time", "0.01"], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "a1 = -1.0 must be finite and > 0" in done.stdout + done.stderr  # the default logger prints it
    good = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(path), "--stop-time", "0.01"],
                          capture_output=True, text=True, timeout=120)
    assert good.returncode == 0, good.stderr


def test_fmi3_functions_pythonfmu3_would_abort_on_return_an_error(fmu3_root):
    """pythonfmu3 0.3.4 throws a C++ exception through the C interface there (std::terminate: the host dies)."""
    done = run_python("""
        import sys
        from fmpy import read_model_description, extract
        from fmpy.fmi3 import FMU3Slave
        from fmpy.fmi1 import FMICallException
        md = read_model_description(sys.argv[1])
        slave = FMU3Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
        messages = []
        slave.instantiate(loggingOn=True, logMessage=lambda *a: messages.append(a[-1].decode()))
        for call in (lambda: slave.getFloat32([0]), lambda: slave.setInt8([0], [1]), lambda: slave.getClock([0])):
            try:
                call()
            except FMICallException as error:
                print(error.status)
        print(messages)
    """, fmu3_root / "fmi3" / "SatPbc.fmu")
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert lines[:3] == ["3", "3", "3"]
    assert "this FMU does not support fmi3GetFloat32" in lines[3]


# A Python host of any version, standard library only: plant and SatPbc in a gauss-seidel loop through ctypes.
_CTYPES_LOOP = """
    import ctypes, json, pathlib, sys, tempfile, zipfile, xml.etree.ElementTree as ET

    LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
    messages = []

    class Callbacks(ctypes.Structure):
        _fields_ = [("logger", LOGGER), ("allocateMemory", ctypes.c_void_p), ("freeMemory", ctypes.c_void_p),
                    ("stepFinished", ctypes.c_void_p), ("componentEnvironment", ctypes.c_void_p)]

    callbacks = Callbacks(LOGGER(lambda env, name, status, category, message: messages.append(message.decode())))
    fmus = {}
    for role, path in (("plant", sys.argv[1]), ("ctrl", sys.argv[2])):
        folder = pathlib.Path(tempfile.mkdtemp())
        zipfile.ZipFile(path).extractall(folder)
        md = ET.parse(folder / "modelDescription.xml").getroot()
        lib = ctypes.CDLL(str(folder / "binaries" / "linux64" / (md.find("CoSimulation").get("modelIdentifier") + ".so")))
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        c = ctypes.c_void_p(lib.fmi2Instantiate(role.encode(), 1, md.get("guid").encode(),
                                                (folder / "resources").as_uri().encode(), ctypes.byref(callbacks), 0, 1))
        refs = {v.get("name"): int(v.get("valueReference")) for v in md.find("ModelVariables")}
        lib.fmi2SetupExperiment(c, 0, ctypes.c_double(0), ctypes.c_double(0), 0, ctypes.c_double(0))
        lib.fmi2EnterInitializationMode(c)
        assert lib.fmi2ExitInitializationMode(c) == 0
        fmus[role] = lib, c, refs

    def io(role, names, values=None):
        lib, c, refs = fmus[role]
        vr = (ctypes.c_uint * len(names))(*[refs[n] for n in names])
        buffer = (ctypes.c_double * len(names))(*(values or []))
        assert (lib.fmi2SetReal if values else lib.fmi2GetReal)(c, vr, len(names), buffer) == 0
        return list(buffer)

    Q, U, h = ["q_l1", "q_l2", "q_m1", "q_m2"], ["i_m1", "i_m2"], 0.01
    for k in range(100):
        io("ctrl", Q, io("plant", Q))
        io("plant", U, io("ctrl", U))
        for role in ("plant", "ctrl"):
            lib, c, _ = fmus[role]
            assert lib.fmi2DoStep(c, ctypes.c_double(k * h), ctypes.c_double(h), 1) == 0
    print(json.dumps(dict(q=io("plant", Q), version=list(sys.version_info[:2]), messages=messages)))
    for lib, c, _ in fmus.values():
        lib.fmi2Terminate(c)
        lib.fmi2FreeInstance(c)
"""


def other_pythons():
    """Interpreters of other Python versions installed beside this one (pyenv), each with its version."""
    found = []
    for prefix in sorted(Path(sys.base_prefix).parent.glob("3.1[0-9]*")):
        executable = prefix / "bin" / "python3"
        if executable.is_file() and not prefix.samefile(sys.base_prefix):
            found.append(executable)
    return found


@pytest.mark.parametrize("python", [Path(sys.executable)] + other_pythons(), ids=lambda p: p.parent.parent.name)
def test_python_hosts_of_any_version_run_the_fmus_with_their_own_python(tmp_path, fmu_paths, cosim, python):
    """Run in a Python host, the loader loads no libpython of its own; 3.10 to 3.13 compute the same loop."""
    from conftest import scenario

    done = subprocess.run([str(python), "-c", textwrap.dedent(_CTYPES_LOOP), str(fmu_paths["FlexJointPlant"]),
                           str(fmu_paths["SatPbc"])], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env={k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))})
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.splitlines()[-1])
    assert not any("loaded from" in m for m in result["messages"]), result["messages"]
    ours = cosim(scenario(h_c=0.01, h_p=0.01, stop=1.0)).table
    expected = ours[["plant.q_l1", "plant.q_l2", "plant.q_m1", "plant.q_m2"]].to_numpy()[-1]
    assert max(abs(a - b) for a, b in zip(result["q"], expected)) <= 1e-12, (result["q"], expected)
