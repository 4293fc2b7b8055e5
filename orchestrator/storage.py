"""Files that are whole or absent: atomic writes, leftovers of killed writers, and the content-addressed cache.

Every file flexcosim writes goes through :func:`atomic_write`: a temporary
``.<name>.<pid>-<hex>.part`` beside it, renamed into place when complete, so a
reader never sees half a file. A writer killed before the rename leaves its
``.part``; :func:`remove_leftovers` removes those whose process is gone.

The cache (:func:`cache_dir`) holds bytes under names they determine (their
SHA-256 is part of the name, :func:`store_once`): FMUs a worker builds or
receives, FMUs extracted from SSP archives. What identifies a run names a cached
FMU by its place in the cache, not by the cache's path (:func:`portable`), so
that it is the same for every user and ``$FLEXCOSIM_CACHE``.
"""
import getpass
import hashlib
import os
import secrets
import tempfile
from pathlib import Path

#: The environment variable that chooses the cache folder.
CACHE_ENV = "FLEXCOSIM_CACHE"


def atomic_write(path, write, mode="w"):
    """Write ``path`` through ``write(handle)`` into a temporary file beside it, then rename it into place.

    Parameters
    ----------
    path : path-like
        The file; missing parent folders are created.
    write : callable
        ``write(handle)`` writes the content to the open file.
    mode : {"w", "wb"}
        Text (newlines as written) or bytes.

    Raises
    ------
    OSError
        The file cannot be written; the temporary file is removed, as it is for whatever ``write`` raises.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.part"
    # created 0666 less the umask, as open() creates the figures (mkstemp would make it 0600)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, mode, newline=None if "b" in mode else "") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def pid_alive(pid):
    """True if a process ``pid`` exists (on this machine).

    Parameters
    ----------
    pid : int

    Returns
    -------
    bool
    """
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, as another user's
        return True
    return True


def remove_leftovers(folder):
    """Remove the ``.part`` files that killed flexcosim processes left in ``folder``.

    A temporary file of :func:`atomic_write` carries the id of the process
    that writes it; one whose process is gone can never be completed.

    Parameters
    ----------
    folder : path-like

    Returns
    -------
    list of pathlib.Path
        The files removed.
    """
    removed = []
    for part in Path(folder).glob(".*.part"):
        pid = part.name.rsplit(".", 2)[-2].partition("-")[0]
        if pid.isdigit() and not pid_alive(int(pid)):
            part.unlink(missing_ok=True)
            removed.append(part)
    return removed


def file_digest(path):
    """The SHA-256 of a file's bytes, as hex.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    str
    """
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def cache_dir():
    """This machine's folder for FMUs that flexcosim builds, receives or extracts.

    Returns
    -------
    pathlib.Path
        ``$FLEXCOSIM_CACHE`` if set, else ``<tempdir>/flexcosim-cache-<user>`` (not created here).
    """
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    try:
        user = getpass.getuser()
    except (KeyError, OSError):  # no name for this uid (a container)
        user = str(getattr(os, "getuid", lambda: "user")())
    return Path(tempfile.gettempdir()) / f"flexcosim-cache-{user}"


def store_once(path, data):
    """``path`` in the cache, holding ``data``: written unless there (atomically, so a file of that name is whole).

    Parameters
    ----------
    path : pathlib.Path
        A name that the bytes determine (their SHA-256 is part of it).
    data : bytes

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if not path.is_file():
        atomic_write(path, lambda handle: handle.write(data), mode="wb")
    return path


def portable(raw):
    """``raw`` with each FMU extracted into the cache named by its place in the cache, not by the cache's path.

    The cache folder depends on the user and ``$FLEXCOSIM_CACHE``; its
    ``ssp/<sha256>/<name>.fmu`` names the FMU's bytes. What identifies a run
    or a sweep (:func:`orchestrator.cosim.run.spec_hash`, ``sweep.json``)
    takes this form, so a sweep of an archive resumes wherever it is extracted.

    Parameters
    ----------
    raw : dict
        A raw scenario.

    Returns
    -------
    dict
        ``raw`` itself if no component's ``fmu`` lies in the cache's ``ssp`` folder, else a copy.
    """
    root, out = f"{cache_dir() / 'ssp'}/", None
    for key, value in raw.items():
        if isinstance(value, dict) and isinstance(value.get("fmu"), str) and value["fmu"].startswith(root):
            out = out or dict(raw)
            out[key] = dict(value, fmu=f"$FLEXCOSIM_CACHE/ssp/{value['fmu'][len(root):]}")
    return raw if out is None else out
