"""Release the FMI runtime's interpreter guard at interpreter exit, so that the host's exit does not corrupt its heap.

The C++ layer of pythonfmu 0.7.0 (and of pythonfmu3 0.3.4, which shares it)
keeps a namespace-scope ``std::shared_ptr<PyState> pyState`` in each loaded
copy of the FMU's shared library, set by the first ``fmi2Instantiate``
(``fmi3Instantiate...``), and an ELF destructor (``onLibraryUnload``) that
runs ``finalizePythonInterpreter()``, i.e. ``pyState = nullptr``. On
``dlclose`` the destructor runs before the C++ static destructors, as
intended. But the library is never unloaded: its ``STB_GNU_UNIQUE`` symbols
make glibc mark it NODELETE, so it stays until the process exits, and at
``exit()`` the order is the other way round: ``__run_exit_handlers`` first
runs the C++ static destructors (``~shared_ptr`` frees the 128-byte
``PyState`` block but leaves its pointers in place), then ``_dl_fini`` runs
``onLibraryUnload``, whose ``pyState = nullptr`` decrements the use count at
offset 8 of the freed block. In a free chunk that is the ``bk`` link of
glibc's bin list, so a later ``malloc``/``free`` at exit can abort with
"corrupted double-linked list" (or worse, if the block was reused). Every
unpacked copy of an FMU that was instantiated adds one such write, so the
more FMUs a process has loaded, the likelier the abort; valgrind shows it
every time ("Invalid read of size 4 ... finalizePythonInterpreter ... inside
a block of size 128 free'd ... by __run_exit_handlers").

The cure is to run ``finalizePythonInterpreter()`` of every library copy
that instantiated an FMU *before* the C exit handlers: then the static
``shared_ptr`` is empty when it is destroyed, and the later
``pyState = nullptr`` does nothing. :func:`release_at_exit` remembers the
copy that serves an instance and registers an :mod:`atexit` hook that does
that during interpreter finalization (after the non-daemon threads have
ended). In a Python host the ``PyState`` is an idle object (its worker
thread saw an initialized interpreter and ended at once), so releasing it
early changes nothing else.

Only where it is safe and needed: on Linux (on Windows ``DllMain`` runs
before the CRT's static destructors) and only when the interpreter was not
started by the runtime itself: a C host that loads the FMU with libpython
preloaded has its interpreter created by ``PyState``'s worker thread, with
a plain ``Py_Initialize()`` and hence an empty ``sys.orig_argv``; there
releasing it would finalize the interpreter under the running FMU.
"""
import atexit
import ctypes
import glob
import os
import sys
import urllib.parse

#: The exported function that releases a library copy's ``PyState``.
RELEASE = "finalizePythonInterpreter"
#: Path of each FMU library copy that served an instance -> its ``finalizePythonInterpreter``.
_LIBRARIES = {}


def runtime_started_interpreter():
    """True if the interpreter was started by a bare ``Py_Initialize()``, as the FMU runtime does in a C host."""
    return not getattr(sys, "orig_argv", None)


def _candidates(resources):
    """The shared libraries of the unpacked FMU whose ``resources`` folder is given (a path or a file URI)."""
    roots = []
    for each in (resources, urllib.parse.unquote(resources)):
        root = os.path.dirname(os.path.normpath(each.removeprefix("file://")))
        if root not in roots:
            roots.append(root)
    return [p for root in roots for p in sorted(glob.glob(os.path.join(glob.escape(root), "binaries", "*", "*.so")))]


def release_at_exit(resources):
    """Have the runtime library copy serving the instance in ``resources`` release its ``PyState`` at exit.

    Called by every instance while it is created (its library is loaded and
    its files exist). Never raises: if the library cannot be found the
    process is left as it was.

    Parameters
    ----------
    resources : str or None
        The instance's resources folder, as the runtime passes it to the
        slave (``None`` while the builder writes the model description).

    Returns
    -------
    str or None
        The path of the library copy that will be released, or None.
    """
    if not resources or not sys.platform.startswith("linux") or runtime_started_interpreter():
        return None
    try:
        for path in _candidates(str(resources)):
            if path in _LIBRARIES:
                return path
            try:  # only a library this process has loaded: RTLD_NOLOAD opens nothing new
                release = getattr(ctypes.CDLL(path, mode=os.RTLD_NOLOAD), RELEASE)
            except (OSError, AttributeError):
                continue
            release.restype, release.argtypes = None, []
            if not _LIBRARIES:
                atexit.register(release_all)
            _LIBRARIES[path] = release  # the CDLL keeps the copy loaded until release_all has run
            return path
    except Exception:  # noqa: BLE001 - no exception may leave an FMI call (see fmus.glue.calls)
        pass
    return None


def release_all():
    """Release the ``PyState`` of every remembered library copy (the :mod:`atexit` hook); never raises."""
    while _LIBRARIES:
        _, release = _LIBRARIES.popitem()
        try:
            release()
        except Exception:  # noqa: BLE001 - at exit, nothing to report to
            pass
