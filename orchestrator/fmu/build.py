"""Build the registry's FMUs from the stdlib-only sources in :mod:`fmus`.

Bundling scheme. pythonfmu FMUs in one process share one interpreter and its
``sys.modules``. So that an FMU always runs its own code, each FMU carries
the modules of :mod:`fmus` that its glue imports (found by following the
relative imports), as a private package named ``fc_<digest>``; ``<digest>``
hashes the model name, those files and the pythonfmu version. The FMU's
entry script, ``<Model>_<digest>.py``, is a one-line import from it. FMUs of
different models, or built from different sources, never share a module;
instances of one FMU share identical ones.

The digest also makes rebuilding incremental: an FMU whose entry script
already carries the current digest is left as it is. The digest covers the
C loader's sources too (:mod:`orchestrator.fmu.binary`): the build compiles
it with the system C compiler and puts it in front of pythonfmu's Linux
binary, so that hosts that are not Python load the FMU without preloading
libpython. Without a compiler the FMU keeps pythonfmu's binary (and the build
says so); an FMU built that way is rebuilt once a compiler is there.
"""
import ast
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import uuid
import zipfile
from pathlib import Path

from ..version import __version__
from ..errors import FlexcosimError
from ..registry import MODELS
from . import binary

DEFAULT_OUT = Path("build") / "fmus"
#: FMI version -> (runtime package, its builder module, its backend module in ``fmus``)
RUNTIMES = {2: ("pythonfmu", "pythonfmu", "fmi2_backend.py"), 3: ("pythonfmu3", "pythonfmu3", "fmi3_backend.py")}
BACKEND = Path("fmi_backend.py")
# CPython 3.11's AST constructor keeps its recursion depth in interpreter-wide state, so two threads that
# parse at once can fail with "SystemError: AST constructor recursion depth mismatch" (python/cpython#106905);
# sweeps on a thread pool compute digests concurrently.
_PARSE_LOCK = threading.Lock()


def in_checkout(folder=None):
    """True if ``folder`` (default: the working directory) is a flexcosim source checkout.

    Parameters
    ----------
    folder : path-like, optional

    Returns
    -------
    bool
        Whether it holds flexcosim's ``pyproject.toml``.
    """
    project = Path(folder or Path.cwd()) / "pyproject.toml"
    try:
        return 'name = "flexcosim"' in project.read_text()
    except (OSError, UnicodeDecodeError):
        return False


def default_fmu_dir():
    """Where flexcosim's FMUs go by default: ``build/fmus`` in a checkout, else a per-user cache.

    Outside a checkout, building into the working directory would leave a ``build`` folder
    wherever a command happens to run; the cache is ``platformdirs.user_cache_dir("flexcosim")``.

    Returns
    -------
    pathlib.Path
    """
    if in_checkout():
        return DEFAULT_OUT
    import platformdirs

    return Path(platformdirs.user_cache_dir("flexcosim")) / "fmus"


def default_out(fmi=2):
    """:func:`default_fmu_dir` for FMI 2.0, its ``fmi3`` subfolder for FMI 3.0.

    Parameters
    ----------
    fmi : int
        FMI version, 2 or 3.

    Returns
    -------
    pathlib.Path
    """
    return default_fmu_dir() if fmi == 2 else default_fmu_dir() / f"fmi{fmi}"

# pythonfmu 0.7.0 re-executes the entry script on every fmi2Instantiate and then
# releases a reference to the module's globals that it only borrowed
# (NTNU-IHB/PythonFMU#228): a second instance then fails with "module has no
# attribute" or crashes. Each execution of this script pins one reference, which
# balances that release exactly.
_ENTRY_SCRIPT = '''"""Entry point of the {model} FMU; its code is the bundled package fc_{key}."""
{pin}from fc_{key}.{module} import {model}  # noqa: E402,F401
'''
_PIN = 'globals().setdefault("_pins", []).append(globals())  # balances pythonfmu 0.7.0 (PythonFMU#228)\n'
# pythonfmu3 finds the model class by searching the entry script's text for "class X(... Fmi3Slave ...):",
# and its runtime by scanning the module for Fmi3Slave subclasses: so define exactly one, here.
_ENTRY_SCRIPT_3 = '''"""Entry point of the {model} FMU; its code is the bundled package fc_{key}."""
import pythonfmu3
from fc_{key}.{module} import {model} as _Model


class {model}(_Model, pythonfmu3.Fmi3Slave):
    """{model}, FMI 3.0: the model class of fc_{key}.{module}."""


del _Model
'''


class BuildError(FlexcosimError):
    """An FMU could not be built; the message says why."""


def default_sources():
    """The ``fmus`` source tree that ships with this installation.

    Returns
    -------
    pathlib.Path
        The folder of the imported :mod:`fmus` package, resolved.
    """
    import fmus

    return Path(fmus.__file__).resolve().parent


def _module_file(source_dir, module):
    path = Path(source_dir, *module.split("."))
    return path.with_suffix(".py") if path.with_suffix(".py").is_file() else path / "__init__.py"


def bundle_files(source_dir, module):
    """Relative paths of ``module`` and every module of the tree it imports, with their ``__init__``s.

    Only relative imports are followed; an imported name that is no module
    file of the tree is skipped.

    Parameters
    ----------
    source_dir : path-like
        The root of an ``fmus`` source tree.
    module : str
        Dotted module name inside the tree, e.g. ``"plant.flexjointplant_fmu"``
        (:attr:`orchestrator.registry.Model.fmu_module`).

    Returns
    -------
    list of pathlib.Path
        Sorted paths relative to ``source_dir``. An import of
        ``fmi_backend`` gives :data:`BACKEND`, which the build writes from
        ``fmi2_backend.py`` or ``fmi3_backend.py``.
    """
    source_dir = Path(source_dir)
    files, todo = set(), [module]
    while todo:
        name = todo.pop()
        if Path(*name.split(".")).with_suffix(".py") == BACKEND:  # written by the build from fmi<N>_backend.py
            files.add(BACKEND)
            continue
        path = _module_file(source_dir, name)
        rel = path.relative_to(source_dir)
        if rel in files or not path.is_file():
            continue
        files.add(rel)
        files.update(p / "__init__.py" for p in rel.parents)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for level, module_name, names in _relative_imports(path):
            base = package.split(".") if package else []
            base = base[: len(base) - (level - 1)]
            stem = base + (module_name.split(".") if module_name else [])
            todo += [".".join(stem)] * bool(module_name) + [".".join(stem + [a]) for a in names]
    return sorted(f for f in files if f == BACKEND or (source_dir / f).is_file())


_IMPORTS = {}  # (path, mtime, size) -> its relative imports: a run asks for its bundles' digests several times


def _relative_imports(path):
    """``(level, module, names)`` of each ``from .x import y`` in a source file, parsed once per version of it."""
    info = path.stat()
    key = (str(path), info.st_mtime_ns, info.st_size)
    with _PARSE_LOCK:
        if key not in _IMPORTS:
            tree = ast.parse(path.read_text(), str(path))
            _IMPORTS[key] = [(node.level, node.module, [a.name for a in node.names]) for node in ast.walk(tree)
                             if isinstance(node, ast.ImportFrom) and node.level > 0]
        return _IMPORTS[key]


def _runtime_version(fmi):
    import importlib

    return importlib.import_module(RUNTIMES[fmi][0]).__version__


def digest(source_dir, model, files, fmi=2):
    """Short hash of the model, the FMI version, its bundled files and the runtime's version.

    Each file counts with its relative path and its bytes; for
    :data:`BACKEND` the bytes are those of the FMI version's backend file.
    The FMI version's C loader sources (:func:`orchestrator.fmu.binary.loader_sources`)
    count too, whether or not a build can compile them.

    Parameters
    ----------
    source_dir : path-like
        The root of the ``fmus`` source tree the files are read from.
    model : str
        The model name.
    files : iterable of pathlib.Path
        Paths relative to ``source_dir``, as :func:`bundle_files` returns them.
    fmi : int
        FMI version, a key of :data:`RUNTIMES` (2 or 3).

    Returns
    -------
    str
        The first 16 hexadecimal digits of the SHA-256.

    Raises
    ------
    ImportError
        The FMI version's runtime (pythonfmu or pythonfmu3) is not installed.
    """
    h = hashlib.sha256(f"{model}\nFMI {fmi}\n{RUNTIMES[fmi][0]} {_runtime_version(fmi)}\n"
                       f"flexcosim {__version__}\n".encode())  # the model description's version
    for source in binary.loader_sources(fmi):  # the C loader in front of the runtime's binary
        h.update(b"loader/" + source.name.encode() + b"\0" + source.read_bytes() + b"\0")
    for rel in files:
        source = Path(source_dir) / (RUNTIMES[fmi][2] if rel == BACKEND else rel)
        h.update(rel.as_posix().encode() + b"\0" + source.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def guid(key):
    """The GUID (FMI 3.0: instantiationToken) of the FMU whose digest is ``key``: a UUID 5 of it.

    Unchanged sources give the same digest, so the same GUID. Neither runtime compares the GUID a
    host passes at instantiation with its own.

    Parameters
    ----------
    key : str
        The FMU's digest (:func:`digest`).

    Returns
    -------
    str
        ``{xxxxxxxx-xxxx-5xxx-xxxx-xxxxxxxxxxxx}``.
    """
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"https://flexcosim/fmu/{key}")) + "}"


#: The time stamp of every entry of a built FMU, so that a rebuild of unchanged sources is byte-identical.
ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def _normalize(fmu):
    """Rewrite the archive ``fmu`` with its entries sorted by name and time-stamped :data:`ZIP_TIME`."""
    fmu = Path(fmu)
    part = fmu.with_name(fmu.name + ".zip.part")
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as target:
        for info in sorted(source.infolist(), key=lambda i: i.filename):
            entry = zipfile.ZipInfo(info.filename, ZIP_TIME)
            entry.external_attr, entry.compress_type = info.external_attr, zipfile.ZIP_DEFLATED
            target.writestr(entry, source.read(info.filename))
    part.replace(fmu)


def _bundle(source_dir, model, fmi):
    """The files bundled into ``model``'s FMU and the digest they give it."""
    files = bundle_files(source_dir, MODELS[model].fmu_module)
    return files, digest(source_dir, model, files, fmi)


def source_digest(model, fmi=2):
    """The digest that :func:`build_all` gives ``model``'s FMU when built from the installed sources now.

    It is the digest :func:`built_digest` reads back from an up-to-date FMU,
    known without building anything.

    Parameters
    ----------
    model : str
        A model name of :data:`orchestrator.registry.MODELS`.
    fmi : int
        FMI version, 2 or 3.

    Returns
    -------
    str

    Raises
    ------
    BuildError
        The sources are incomplete or the FMI runtime is not installed.
    KeyError
        ``model`` is not a registered model.
    """
    source_dir = default_sources()
    _check_sources(source_dir, fmi)
    return _bundle(source_dir, model, fmi)[1]


def built_digest(fmu_path):
    """The digest an existing FMU was built from, or None.

    Parameters
    ----------
    fmu_path : path-like
        An ``.fmu`` file, which need not exist.

    Returns
    -------
    str or None
        What follows the last ``_`` of the entry module named in the FMU's
        ``resources/slavemodule.txt`` (``<Model>_<digest>``); None when the
        file is missing or unreadable, no zip archive, or has no such entry.
    """
    return _entry_stem(fmu_path).rpartition("_")[2] or None


def own_model(fmu_path):
    """The registered model an FMU file is flexcosim's build of, from the sources installed now; else None.

    Such an FMU runs exactly the equations of that model's code, so what reads
    the equations themselves (the analysis) may take it as the model.

    Parameters
    ----------
    fmu_path : path-like
        An ``.fmu`` file, which need not exist.

    Returns
    -------
    str or None
        The model's name, if the FMU's ``<Model>_<digest>`` entry names a registered model, the
        digest is the one the installed sources give it (:func:`source_digest`, FMI 2 or 3), and
        every source file bundled in the FMU is byte for byte the installed one.
    """
    model, _, key = _entry_stem(fmu_path).rpartition("_")
    if model not in MODELS or not key:
        return None
    source_dir = default_sources()
    for fmi, (_, _, backend) in RUNTIMES.items():
        try:
            _check_sources(source_dir, fmi)
            files, expected = _bundle(source_dir, model, fmi)
        except BuildError:  # that FMI version's runtime is not installed here
            continue
        if key == expected and _holds(fmu_path, key, files, source_dir, backend):
            return model
    return None


def _holds(fmu_path, key, files, source_dir, backend):
    """True if the FMU's bundle ``resources/fc_<key>/`` has each of ``files`` as the source tree has it."""
    try:
        with zipfile.ZipFile(fmu_path) as z:
            return all(z.read(f"resources/fc_{key}/{rel.as_posix()}") ==
                       (source_dir / (backend if rel == BACKEND else rel)).read_bytes() for rel in files)
    except (OSError, KeyError, zipfile.BadZipFile):
        return False


def _entry_stem(fmu_path):
    """``<Model>_<digest>`` from an FMU's ``resources/slavemodule.txt``, or "" if it has none."""
    try:
        with zipfile.ZipFile(fmu_path) as z:
            return z.read("resources/slavemodule.txt").decode().strip()
    except (OSError, KeyError, UnicodeDecodeError, zipfile.BadZipFile):
        return ""


def _check_sources(source_dir, fmi):
    if fmi not in RUNTIMES:
        raise BuildError(f"FMI version {fmi!r} is not supported: use 2 or 3")
    if not (source_dir / "__init__.py").is_file():
        raise BuildError(f"FMU sources not found: {source_dir} has no __init__.py")
    needed = [m.fmu_module.replace(".", "/") + ".py" for m in MODELS.values()] + [RUNTIMES[fmi][2]]
    missing = [m for m in needed if not (source_dir / m).is_file()]
    if missing:
        raise BuildError(f"FMU sources incomplete in {source_dir}: missing {', '.join(missing)}")
    try:
        _runtime_version(fmi)
    except ImportError:
        raise BuildError(f"{RUNTIMES[fmi][0]} is not installed: pip install {RUNTIMES[fmi][0]}") from None


class _Loader:
    """The FMI version's compiled loader for one :func:`build_all`, compiled on first use into ``folder``."""

    def __init__(self, fmi, folder):
        self.fmi, self.folder = fmi, folder
        self._done, self.path, self.reason = False, None, None

    def get(self):
        """The compiled loader's path, or None (then :attr:`reason` says why)."""
        if not self._done:
            self._done = True
            runtime = f"{RUNTIMES[self.fmi][0]} {_runtime_version(self.fmi)}"
            self.path, self.reason = binary.compile_loader(self.fmi, runtime, self.folder)
        return self.path


def _build_one(model, module, source_dir, files, key, out_dir, fmi, loader=None):
    runtime, builder, backend = RUNTIMES[fmi]
    with tempfile.TemporaryDirectory(prefix="flexcosim_build_") as tmp:
        tmp = Path(tmp)
        package = tmp / f"fc_{key}"
        for rel in files:
            (package / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source_dir / (backend if rel == BACKEND else rel), package / rel)
        script = tmp / f"{model}_{key}.py"
        _fields = dict(model=model, key=key, module=module)
        template = _ENTRY_SCRIPT.format(pin=_PIN, **_fields) if fmi == 2 else _ENTRY_SCRIPT_3.format(**_fields)
        script.write_text(template)
        dest = tmp / "out"
        command = [sys.executable, "-m", builder, "build", "-f", str(script), "-d", str(dest),
                   "--handle-state", "--serialize-state", str(package)]
        env = {**os.environ, "FLEXCOSIM_MODEL_VERSION": __version__, "FLEXCOSIM_INSTANTIATION_TOKEN": guid(key),
               "PYTHONDONTWRITEBYTECODE": "1"}  # read by fmus.fmi_glue.complete_description
        done = subprocess.run(command, cwd=tmp, capture_output=True, text=True, env=env)
        built = dest / f"{model}.fmu"
        if done.returncode != 0 or not built.is_file():
            raise BuildError(f"{runtime} failed to build {model}:\n{done.stderr.strip() or done.stdout.strip()}")
        if loader is not None:
            try:
                binary.install(built, loader, fmi)
            except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
                raise BuildError(f"cannot put the loader into {model}.fmu: {error}") from None
        _normalize(built)
        target = out_dir / f"{model}.fmu"
        shutil.move(str(built), str(target.with_suffix(".fmu.part")))
        target.with_suffix(".fmu.part").replace(target)
    return target


def build_all(out_dir=None, source_dir=None, force=False, log=None, fmi=2, models=None):
    """Build every FMU of the registry (:data:`orchestrator.registry.MODELS`) into ``out_dir`` where its sources changed.

    Parameters
    ----------
    out_dir : path-like, optional
        Folder for ``<Model>.fmu``; created if missing. Default:
        :func:`default_out` of ``fmi``.
    source_dir : path-like, optional
        An ``fmus`` source tree; default: the installed one.
    force : bool
        Rebuild even when the FMU is up to date.
    log : callable, optional
        Called with one line of progress per FMU, then with a note if an FMU is without the loader.
    fmi : int
        FMI version: 2 (pythonfmu) or 3 (pythonfmu3); default folder ``build/fmus`` or ``build/fmus/fmi3``.
    models : iterable of str, optional
        Build only these models of the registry (default: all).

    Returns
    -------
    dict
        Model name -> path (:class:`pathlib.Path`) of its FMU, in registry order.

    Notes
    -----
    The Linux binary of each FMU is the C loader of :mod:`orchestrator.fmu.binary`
    where a C compiler (``$CC``, ``cc`` or ``gcc``) is on PATH; otherwise the FMU
    keeps the runtime's own binary and ``log`` gets a line that says so. An FMU
    without the loader counts as out of date while a compiler is there.

    Raises
    ------
    BuildError
        An unsupported FMI version, incomplete sources, a missing runtime, an
        output folder that cannot be created, or a failed build (with the
        builder's output).
    """
    source_dir = Path(source_dir).resolve() if source_dir else default_sources()
    out_dir = Path(out_dir) if out_dir else default_out(fmi)
    _check_sources(source_dir, fmi)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BuildError(f"cannot create the output folder {out_dir}: {error.strerror}") from None
    paths, without_loader = {}, []
    wanted = None if models is None else set(models)
    with tempfile.TemporaryDirectory(prefix="flexcosim_loader_") as folder:
        loader = _Loader(fmi, folder)
        for model, entry in MODELS.items():
            if wanted is not None and model not in wanted:
                continue
            files, key = _bundle(source_dir, model, fmi)
            target = out_dir / f"{model}.fmu"
            # up to date: the digest matches, and the loader is in, or cannot be compiled here
            if not force and built_digest(target) == key and (binary.has_loader(target, fmi) or loader.get() is None):
                status = "up to date"
            else:
                _build_one(model, entry.fmu_module, source_dir, files, key, out_dir, fmi, loader.get())
                status = "built"
            if not binary.has_loader(target, fmi):
                without_loader.append(model)
            paths[model] = target
            if log:
                log(f"{model:15s} {status:10s} {target}")
    if log and without_loader:
        log(f"note: {loader.reason}: {', '.join(without_loader)} keep "
            f"{RUNTIMES[fmi][0]}'s own Linux binary, which loads only into a process that has libpython loaded "
            f"already (a Python host, or a C host with LD_PRELOAD=libpython3.x.so)")
    return paths
