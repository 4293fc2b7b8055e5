"""Build the registry's FMUs from the stdlib-only sources in :mod:`fmus`, where their sources changed.

What an FMU bundles and the digest that names it are :mod:`orchestrator.fmu.bundle`'s.
The digest makes rebuilding incremental: an FMU whose entry script already
carries the current digest is left as it is. The build compiles the C loader
(:mod:`orchestrator.fmu.binary`) with the system C compiler and puts it in
front of pythonfmu's Linux binary, so that hosts that are not Python load the
FMU without preloading libpython. Without a compiler the FMU keeps
pythonfmu's binary (and the build says so); an FMU built that way is rebuilt
once a compiler is there.
"""
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

from ..registry import MODELS
from ..version import __version__
from . import binary
from .bundle import BACKEND, RUNTIMES, BuildError, built_digest, bundle, check_sources, default_sources, runtime_version

DEFAULT_OUT = Path("build") / "fmus"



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


class _Loader:
    """The FMI version's compiled loader for one :func:`build_all`, compiled on first use into ``folder``."""

    def __init__(self, fmi, folder):
        self.fmi, self.folder = fmi, folder
        self._done, self.path, self.reason = False, None, None

    def get(self):
        """The compiled loader's path, or None (then :attr:`reason` says why)."""
        if not self._done:
            self._done = True
            runtime = f"{RUNTIMES[self.fmi][0]} {runtime_version(self.fmi)}"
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
               "PYTHONDONTWRITEBYTECODE": "1"}  # read by fmus.glue.description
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
    check_sources(source_dir, fmi)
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
            files, key = bundle(source_dir, model, fmi)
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
