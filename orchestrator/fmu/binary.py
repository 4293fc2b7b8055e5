"""The FMUs' Linux binary: a small C loader in front of the one pythonfmu ships.

pythonfmu's (and pythonfmu3's) Linux binary leaves every Python C-API symbol
undefined and does not load libpython, so only a process that has libpython
loaded already can load it (PythonFMU issues #202 and #206): a C or C++ FMI
host fails with ``undefined symbol: _Py_NoneStruct``. :func:`compile_loader`
builds ``loader/fmi2_loader.c`` or ``loader/fmi3_loader.c`` with the system C
compiler, and :func:`install` puts it into a built FMU as
``binaries/<platform>/<model>.so``, with pythonfmu's binary renamed to
``<model>_pythonfmu.so`` beside it. The loader finds libpython (the one in
the process, else the build interpreter's, recorded here, else the usual
places), tells the interpreter its home (the build interpreter's installation,
recorded here, for that one's libpython), loads pythonfmu's binary and
forwards every FMI function to it; it
also gives each instance its own logger and returns fmi2Error / fmi3Error for a
call during which the model logged an error (see the C sources for the
details).

Without a C compiler the FMU keeps pythonfmu's binary as it is.
"""
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

#: The loader's C sources, packaged with :mod:`orchestrator.fmu`.
LOADER_DIR = Path(__file__).resolve().with_name("loader")
COMMON = "loader_common.h"
SOURCES = {2: "fmi2_loader.c", 3: "fmi3_loader.c"}
#: The binaries folder of each FMI version's Linux binary.
PLATFORMS = {2: "linux64", 3: "x86_64-linux"}
#: What pythonfmu's binary is renamed to: ``<model>`` + this.
RUNTIME_SUFFIX = "_pythonfmu.so"
#: Python versions whose libpython the loader looks for (after the build's own), newest first.
LIBPYTHON_VERSIONS = ("3.14", "3.13", "3.12", "3.11", "3.10")
#: The environment variable that names a libpython for the loader to try first.
LIBPYTHON_ENV = "FLEXCOSIM_LIBPYTHON"
#: The environment variable that gives the home (installation prefix) of the libpython the loader takes.
PYTHONHOME_ENV = "FLEXCOSIM_PYTHONHOME"
CONFIG_HEADER = "flexcosim_loader_config.h"


def loader_sources(fmi):
    """The loader's C files for an FMI version, in the order they enter the FMU's digest.

    Parameters
    ----------
    fmi : int
        2 or 3.

    Returns
    -------
    list of pathlib.Path
        The common header, then the version's source.
    """
    return [LOADER_DIR / COMMON, LOADER_DIR / SOURCES[fmi]]


def find_compiler():
    """The C compiler command: ``$CC`` if it names a program on PATH, else ``cc``, else ``gcc``; None if none.

    Returns
    -------
    list of str or None
    """
    given = shlex.split(os.environ.get("CC", ""))
    if given and shutil.which(given[0]):
        return given
    for name in ("cc", "gcc"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def libpython_record():
    """What the interpreter running the build says of its shared libpython.

    Returns
    -------
    paths : list of str
        ``LIBDIR/INSTSONAME`` and ``LIBDIR/LDLIBRARY`` where they are shared
        libraries that exist (none for a statically linked interpreter).
    version : str
        ``"3.11"`` and the like.
    """
    version = sysconfig.get_config_var("VERSION") or "%d.%d" % sys.version_info[:2]
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    paths = []
    for key in ("INSTSONAME", "LDLIBRARY"):
        name = sysconfig.get_config_var(key) or ""
        path = os.path.join(libdir, name)
        if libdir and ".so" in name and os.path.isfile(path) and path not in paths:
            paths.append(path)
    return paths, version


def python_home():
    """The installation that the interpreter running the build belongs to, as ``PYTHONHOME`` gives one.

    A virtual environment's is the installation it was made from.

    Returns
    -------
    str
        ``sys.base_prefix``, and ``":" + sys.base_exec_prefix`` where that differs.
    """
    prefix, exec_prefix = sys.base_prefix, sys.base_exec_prefix
    return prefix if exec_prefix == prefix else f"{prefix}:{exec_prefix}"


def libpython_names(version):
    """The libpython file names the loader asks the dynamic linker for.

    Parameters
    ----------
    version : str
        The build's Python version, e.g. ``"3.11"``: its names come first, then those of
        :data:`LIBPYTHON_VERSIONS`, newest first.

    Returns
    -------
    list of str
        ``libpython3.X.so.1.0`` and ``libpython3.X.so`` for each version.
    """
    versions = [version] + [v for v in LIBPYTHON_VERSIONS if v != version]
    return [f"libpython{v}{suffix}" for v in versions for suffix in (".so.1.0", ".so")]


def _c_string(text):
    """A C string literal for ``text`` (UTF-8; anything but printable ASCII as octal escapes)."""
    out = []
    for byte in text.encode():
        char = chr(byte)
        out.append(f"\\{byte:03o}" if byte < 0x20 or byte > 0x7E or char in '"\\?' else char)
    return '"' + "".join(out) + '"'


def config_header(runtime):
    """The loader's configuration header: the runtime's name and what the build records of its Python.

    Parameters
    ----------
    runtime : str
        E.g. ``"pythonfmu 0.7.0"``, for the loader's messages.

    Returns
    -------
    str
        The C header ``flexcosim_loader_config.h``.
    """
    paths, version = libpython_record()
    listed = lambda items: "".join(f"{_c_string(i)}, " for i in items)  # noqa: E731
    return (f"/* Written by flexcosim's build (orchestrator/fmu/binary.py). */\n"
            f"#define FC_RUNTIME {_c_string(runtime)}\n"
            f"#define FC_PYTHON_VERSION {_c_string(version)}\n"
            f"#define FC_RECORDED_LIBPYTHON {listed(paths)}\n"
            f"#define FC_RECORDED_HOME {_c_string(python_home())}\n"
            f"#define FC_LIBPYTHON_NAMES {listed(libpython_names(version))}\n")


def compile_loader(fmi, runtime, folder):
    """Compile the FMI version's loader into ``folder``.

    Parameters
    ----------
    fmi : int
        2 or 3.
    runtime : str
        The runtime's name and version, for the loader's messages.
    folder : path-like
        An existing, writable folder.

    Returns
    -------
    path : pathlib.Path or None
        The compiled loader, or None if there is no compiler or it failed.
    reason : str or None
        Why there is no loader, else None.
    """
    compiler = find_compiler()
    if compiler is None:
        return None, "no C compiler (cc or gcc) on PATH"
    folder = Path(folder)
    (folder / CONFIG_HEADER).write_text(config_header(runtime))
    out = folder / f"fmi{fmi}_loader.so"
    command = [*compiler, "-O2", "-Wall", "-fPIC", "-shared", "-fvisibility=hidden", "-I", str(folder), "-o", str(out),
               str(LOADER_DIR / SOURCES[fmi]), "-Wl,-z,nodelete", "-Wl,--no-as-needed"]
    errors = ""
    # libdl.so.2 by name keeps the dl* functions' library among the loader's dependencies on a glibc older
    # than 2.34 too (from 2.34 on, they are in libc and -ldl adds nothing); -ldl where that name is unknown.
    for libraries in (["-l:libdl.so.2"], ["-ldl"]):
        try:
            done = subprocess.run(command + libraries, capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired) as error:
            return None, f"the C compiler {compiler[0]} could not run ({error})"
        if done.returncode == 0 and out.is_file():
            return out, None
        errors = (done.stderr or done.stdout).strip()
    first = "; ".join(errors.splitlines()[:3])
    return None, f"the C compiler {compiler[0]} failed on {SOURCES[fmi]}: {first}"


def _identifier(archive):
    root = ET.fromstring(archive.read("modelDescription.xml"))
    return root.find("CoSimulation").get("modelIdentifier")


def has_loader(fmu, fmi):
    """Whether an FMU file's Linux binary is the loader (pythonfmu's beside it, renamed).

    Parameters
    ----------
    fmu : path-like
        An ``.fmu`` file, which need not exist.
    fmi : int
        Its FMI version, 2 or 3.

    Returns
    -------
    bool
        False also for a missing or unreadable file.
    """
    try:
        with zipfile.ZipFile(fmu) as archive:
            return f"binaries/{PLATFORMS[fmi]}/{_identifier(archive)}{RUNTIME_SUFFIX}" in archive.namelist()
    except (OSError, KeyError, AttributeError, ET.ParseError, zipfile.BadZipFile):
        return False


def install(fmu, loader, fmi):
    """Put the compiled ``loader`` into the FMU file ``fmu`` (rewritten in place), in front of pythonfmu's binary.

    ``binaries/<platform>/<model>.so`` becomes ``<model>_pythonfmu.so`` and the
    loader takes its name; every other entry is copied as it is.

    Parameters
    ----------
    fmu : path-like
        The ``.fmu`` file, as the runtime's builder wrote it.
    loader : path-like
        The compiled loader (:func:`compile_loader`).
    fmi : int
        The FMU's FMI version, 2 or 3.

    Raises
    ------
    ValueError
        The FMU has no Linux binary of that name.
    """
    fmu, data = Path(fmu), Path(loader).read_bytes()
    part = fmu.with_name(fmu.name + ".loader.part")
    with zipfile.ZipFile(fmu) as source:
        identifier = _identifier(source)
        binary = f"binaries/{PLATFORMS[fmi]}/{identifier}.so"
        if binary not in source.namelist():
            raise ValueError(f"{fmu.name} has no {binary}")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as target:
            for info in source.infolist():
                content = source.read(info.filename)
                if info.filename != binary:
                    target.writestr(info, content)
                    continue
                runtime = zipfile.ZipInfo(f"{binary[:-3]}{RUNTIME_SUFFIX}", info.date_time)
                runtime.external_attr, runtime.compress_type = info.external_attr, zipfile.ZIP_DEFLATED
                target.writestr(runtime, content)
                front = zipfile.ZipInfo(binary, info.date_time)
                front.external_attr, front.compress_type = (0o100755 << 16), zipfile.ZIP_DEFLATED
                target.writestr(front, data)
    part.replace(fmu)
