"""What goes into an FMU, and the digest that names it: the bundled sources, and what an FMU file was built from.

Bundling scheme. pythonfmu FMUs in one process share one interpreter and its
``sys.modules``. So that an FMU always runs its own code, each FMU carries
the modules of :mod:`fmus` that its glue imports (found by following the
relative imports), as a private package named ``fc_<digest>``; ``<digest>``
hashes the model name, those files and the pythonfmu version. The FMU's
entry script, ``<Model>_<digest>.py``, is a one-line import from it. FMUs of
different models, or built from different sources, never share a module;
instances of one FMU share identical ones. The digest covers the C loader's
sources too (:mod:`orchestrator.fmu.binary`).
"""
import ast
import hashlib
import threading
import zipfile
from pathlib import Path

from ..errors import FlexcosimError
from ..registry import MODELS
from ..version import __version__
from . import binary

#: FMI version -> (runtime package, its builder module, its backend module in ``fmus``)
RUNTIMES = {2: ("pythonfmu", "pythonfmu", "fmi2_backend.py"), 3: ("pythonfmu3", "pythonfmu3", "fmi3_backend.py")}
BACKEND = Path("fmi_backend.py")
# CPython 3.11's AST constructor keeps its recursion depth in interpreter-wide state, so two threads that
# parse at once can fail with "SystemError: AST constructor recursion depth mismatch" (python/cpython#106905);
# sweeps on a thread pool compute digests concurrently.
_PARSE_LOCK = threading.Lock()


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


def runtime_version(fmi):
    """The installed version of the FMI version's runtime (pythonfmu, pythonfmu3); ImportError if there is none.

    Parameters
    ----------
    fmi : int

    Returns
    -------
    str

    Raises
    ------
    ImportError
        The runtime is not installed.
    """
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
    h = hashlib.sha256(f"{model}\nFMI {fmi}\n{RUNTIMES[fmi][0]} {runtime_version(fmi)}\n"
                       f"flexcosim {__version__}\n".encode())  # the model description's version
    for source in binary.loader_sources(fmi):  # the C loader in front of the runtime's binary
        h.update(b"loader/" + source.name.encode() + b"\0" + source.read_bytes() + b"\0")
    for rel in files:
        source = Path(source_dir) / (RUNTIMES[fmi][2] if rel == BACKEND else rel)
        h.update(rel.as_posix().encode() + b"\0" + source.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def bundle(source_dir, model, fmi):
    """The files bundled into ``model``'s FMU and the digest they give it.

    Parameters
    ----------
    source_dir : pathlib.Path
        The root of an ``fmus`` source tree.
    model : str
        A model name of :data:`orchestrator.registry.MODELS`.
    fmi : int
        FMI version, 2 or 3.

    Returns
    -------
    files : list of pathlib.Path
        As :func:`bundle_files`.
    digest : str
        As :func:`digest`.

    Raises
    ------
    ImportError
        The FMI version's runtime is not installed.
    """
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
    check_sources(source_dir, fmi)
    return bundle(source_dir, model, fmi)[1]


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


def built_model(fmu_path):
    """The registered model an FMU file is flexcosim's build of, from any version of its sources; else None.

    Parameters
    ----------
    fmu_path : path-like
        An ``.fmu`` file, which need not exist.

    Returns
    -------
    str or None
        The model's name, if the FMU's ``<Model>_<digest>`` entry names a registered model.
    """
    model, _, key = _entry_stem(fmu_path).rpartition("_")
    return model if model in MODELS and key else None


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
            check_sources(source_dir, fmi)
            files, expected = bundle(source_dir, model, fmi)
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


def check_sources(source_dir, fmi):
    """Raise BuildError unless ``source_dir`` holds every model's FMU module and the FMI version's runtime is installed.

    Parameters
    ----------
    source_dir : pathlib.Path
        The root of an ``fmus`` source tree.
    fmi : int
        FMI version, 2 or 3.

    Raises
    ------
    BuildError
        An unsupported FMI version, missing sources, or a runtime that is not installed.
    """
    if fmi not in RUNTIMES:
        raise BuildError(f"FMI version {fmi!r} is not supported: use 2 or 3")
    if not (source_dir / "__init__.py").is_file():
        raise BuildError(f"FMU sources not found: {source_dir} has no __init__.py")
    needed = [m.fmu_module.replace(".", "/") + ".py" for m in MODELS.values()] + [RUNTIMES[fmi][2]]
    missing = [m for m in needed if not (source_dir / m).is_file()]
    if missing:
        raise BuildError(f"FMU sources incomplete in {source_dir}: missing {', '.join(missing)}")
    try:
        runtime_version(fmi)
    except ImportError:
        raise BuildError(f"{RUNTIMES[fmi][0]} is not installed: pip install {RUNTIMES[fmi][0]}") from None
