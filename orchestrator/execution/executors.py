"""Where a sweep's runs execute: local worker processes, a caller's executor, or a Dask cluster.

Every choice is a :class:`Backend`: a :class:`concurrent.futures.Executor`
(what :func:`orchestrator.execution.execute.execute` submits to), how to
send a large value to every worker once (``share``: a foreign FMU's bytes),
how to stop at once (``abort``) and how to let go (``close``).

- local processes (the default, ``jobs`` of them): spawned when the backend
  opens, ignoring SIGINT from their start (the sweep handles Ctrl-C), passing
  a SIGTERM that finds them between runs
  on to the sweep, and dying with their parent (Linux's parent-death signal);
  ``abort`` kills them.
- ``cluster="local"``: a Dask ``LocalCluster`` on this machine, ``jobs``
  worker processes (default: one per core available to this process) of one
  thread each, bound to 127.0.0.1, without a dashboard. Its workers ignore
  SIGINT too (:func:`dask_setup`, a Dask preload) and exit when this process
  dies (Dask's own parent watch); ``abort`` kills them.
- ``scheduler=ADDRESS``: a running Dask cluster. Connecting, and finding at
  least one worker, must succeed within ``timeout`` seconds; then every
  worker's flexcosim must build the planned models with the planned digests
  (:func:`orchestrator.execution.worker.probe`). ``abort`` cancels the
  futures; a run already on a remote worker ends there and its result is dropped.

Nothing assumes a shared filesystem: workers get plain values, and return data.
"""
import concurrent.futures
import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import time

from . import worker
from ..errors import FlexcosimError

#: Seconds to reach a ``--scheduler`` and find a worker there.
CONNECT_TIMEOUT = 5.0
#: The clusters flexcosim can start itself.
CLUSTERS = ("local",)
#: Local worker processes when ``jobs`` is not given.
DEFAULT_JOBS = 2
_CLOSE_TIMEOUT = 2.0


class Backend:
    """An executor with the means to share data with its workers, abort them and close them.

    Parameters
    ----------
    executor : concurrent.futures.Executor
        Where runs are submitted.
    label : str
        What it is, for the log line.
    share : callable, optional
        ``share(data) -> object`` passed to the worker in place of ``data`` (default: ``data`` itself).
    abort : callable, optional
        Stops the workers at once when a sweep ends early.
    close : callable, optional
        Releases the executor (the default does not shut down a caller's executor).
    lost : callable, optional
        ``lost() -> str or None``: a worker that died, said in a few words (the local pool's watch).
    """

    def __init__(self, executor, label, share=None, abort=None, close=None, lost=None):
        self.executor, self.label = executor, label
        self._share, self._abort, self._close, self.lost = share, abort, close, lost

    def share(self, data):
        """What to pass to the workers for ``data`` (e.g. a Dask future of it)."""
        return self._share(data) if self._share else data

    def abort(self):
        """Stop the workers now (nothing for a caller's executor)."""
        if self._abort:
            self._abort()

    def close(self):
        """Release the workers; safe to call twice."""
        close, self._close = self._close, None
        if close:
            close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def machine_size():
    """The cores this process may run on (its CPU affinity where the platform tells it).

    Returns
    -------
    int
        At least 1.
    """
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def open_backend(jobs=None, cluster=None, scheduler=None, executor=None, timeout=CONNECT_TIMEOUT, models=()):
    """The backend a sweep asks for, checked and started (close it, or use it as a context manager).

    Parameters
    ----------
    jobs : int, optional
        Local worker processes (default :data:`DEFAULT_JOBS`), or the workers of ``cluster="local"``
        (default :func:`machine_size`). Not allowed with ``scheduler`` or ``executor``.
    cluster : str, optional
        ``"local"``: start a Dask ``LocalCluster``.
    scheduler : str, optional
        The address of a running Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    executor : concurrent.futures.Executor, optional
        Run on this executor; it is not shut down.
    timeout : float
        Seconds allowed to connect to ``scheduler`` and find a worker there.
    models : iterable of tuple
        ``(model, fmi_version, digest)`` of flexcosim's models the runs use: a ``scheduler``'s
        workers must build them with these digests.

    Returns
    -------
    Backend

    Raises
    ------
    FlexcosimError
        Conflicting choices, a ``jobs`` below 1, an unknown cluster, an unreachable scheduler or
        one without workers, or workers whose flexcosim differs.
    """
    check_choice(jobs, cluster, scheduler, executor)
    if executor is not None:
        return Backend(executor, "the given executor")
    if cluster is not None:
        return _local_cluster(jobs or machine_size())
    if scheduler is not None:
        return _scheduler(str(scheduler), timeout, tuple(models))
    return _process_pool(jobs or DEFAULT_JOBS)


def check_choice(jobs=None, cluster=None, scheduler=None, executor=None):
    """Check the choice of where to run, without starting anything (as :func:`open_backend` takes it).

    Parameters
    ----------
    jobs, cluster, scheduler, executor
        As :func:`open_backend`.

    Raises
    ------
    FlexcosimError
        Two places to run, a ``jobs`` below 1 or with ``scheduler`` or ``executor``, or an unknown cluster.
    """
    chosen = [name for name, value in (("--cluster", cluster), ("--scheduler", scheduler), ("executor", executor))
              if value is not None]
    if len(chosen) > 1:
        raise FlexcosimError(f"{' and '.join(chosen)} exclude each other: choose one place to run")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise FlexcosimError(f"--jobs must be a whole number >= 1, got {jobs!r}")
    if jobs is not None and (scheduler is not None or executor is not None):
        where = "--scheduler" if scheduler is not None else "a given executor"
        raise FlexcosimError(f"--jobs does not apply with {where}: its workers are what runs "
                             f"(size a Dask cluster with `dask worker ADDRESS --nworkers N --nthreads 1`)")
    if cluster is not None and cluster not in CLUSTERS:
        raise FlexcosimError(f"--cluster {cluster!r}: unknown; the cluster flexcosim can start is "
                             f"{', '.join(CLUSTERS)} (use --scheduler ADDRESS for a running one)")


def _worker_init():
    """Worker processes leave Ctrl-C to the sweep, pass a SIGTERM on to it, and die with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group
    worker.forward_sigterm()
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _process_pool(jobs):
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                                  initializer=_worker_init)
    _start_workers(pool, jobs)
    return Backend(pool, f"{jobs} local processes", abort=lambda: _kill(pool), close=pool.shutdown,
                   lost=lambda: _dead_worker(pool))


def _start_workers(pool, jobs):
    """Start every worker now, with SIGINT blocked in this thread while they are spawned; the pool ends them with SIGKILL.

    A worker ignores Ctrl-C only once its initializer has run, after a second
    or so of imports; a Ctrl-C before that would end it with a traceback. A
    blocked signal stays blocked in a child across its exec, so it never
    reaches them; here, one that came meanwhile is delivered when unblocked.
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        for _ in range(jobs):  # each submit starts one more worker while none is idle yet
            pool.submit(os.getpid)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    for process in (pool._processes or {}).values():  # the executor has no public handle on them
        # a worker passes a SIGTERM on to the sweep (worker.forward_sigterm), so the only SIGTERM it may get
        # is one from outside: the pool's own end of a broken pool (terminate_broken) kills the others instead
        process.terminate = process.kill


def _kill(pool):
    """Kill a process pool's workers at once; a killed run returns nothing, so it is never taken as finished.

    The pool then fails its pending futures itself; waiting for that before they
    are cancelled avoids Python 3.11's InvalidStateError on cancelled futures.
    A worker killed in the middle of sending its result leaves the pool's
    thread waiting for the rest of that message, which no one will write: the
    rest is then written here as zeros, a message that fails to unpickle, and
    the thread ends as for any broken pool.
    """
    for process in list((pool._processes or {}).values()):  # the executor has no public handle on them
        process.kill()
    thread = pool._executor_manager_thread
    if thread is not None:
        thread.join(_CLOSE_TIMEOUT / 4)  # it sees the dead workers and fails the pending futures
        if thread.is_alive():
            _complete_message(pool._result_queue._writer, thread)
    pool.shutdown(wait=True)


def _complete_message(writer, reader_thread, timeout=5.0):
    """Write zeros into the pool's result pipe, without blocking, until its reading thread has ended."""
    fd = writer.fileno()
    os.set_blocking(fd, False)
    zeros, deadline = bytes(1 << 16), time.monotonic() + timeout
    while reader_thread.is_alive() and time.monotonic() < deadline:
        try:
            os.write(fd, zeros)
        except BlockingIOError:  # the pipe is full: the thread reads it, or has finished its message
            reader_thread.join(0.01)


def _dead_worker(pool):
    """A worker of the pool that has died, e.g. ``"process 123 killed by SIGKILL"``; None while all live.

    The pool notices a dead worker itself, except when it dies in the middle
    of sending a result: the pool's reader then waits for the rest of that
    message for ever (the other workers keep the pipe open), so the sweep
    watches its workers too.
    """
    try:
        processes = list((pool._processes or {}).values())  # the executor has no public handle on them
    except RuntimeError:  # changed size as the pool's thread updated it: look again at the next poll
        return None
    for process in processes:
        code = process.exitcode
        if code is not None:
            how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exited with status {code}"
            return f"process {process.pid} {how}"
    return None


def dask_setup(worker):
    """Dask preload of a ``LocalCluster``'s workers: Ctrl-C is for the sweep, not for them.

    Parameters
    ----------
    worker : distributed.Worker
        The worker starting in this process (unused).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dask_executor(client):
    return client.get_executor(pure=False)


def _local_cluster(workers):
    from distributed import Client, LocalCluster

    try:
        # no dashboard, and the scheduler's own HTTP routes on a free port (its default 8787 may be taken)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, scheduler_kwargs=dict(dashboard=False, dashboard_address=":0"),
                               silence_logs=logging.ERROR, preload=[__name__])
    except (OSError, RuntimeError, TimeoutError) as error:
        raise FlexcosimError(f"cannot start a Dask LocalCluster of {workers} workers: {error}") from None
    client = Client(cluster, set_as_default=False)
    shared = []

    def kill():
        for nanny in cluster.workers.values():  # a nanny restarts a worker that dies, unless told it closes
            nanny.close_gracefully(reason="flexcosim: the sweep ended early")
        processes = [getattr(getattr(nanny, "process", None), "process", None) for nanny in cluster.workers.values()]
        processes = [p for p in processes if p is not None and p.pid]
        for process in processes:  # our own worker processes, by their id
            try:
                os.kill(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + _CLOSE_TIMEOUT
        while any(p.is_alive() for p in processes) and time.monotonic() < deadline:
            time.sleep(0.02)  # until Dask has reaped them: no zombie outlives this process

    def close():
        shared.clear()
        for part in (client, cluster):
            try:
                part.close(timeout=_CLOSE_TIMEOUT)
            except Exception:  # noqa: BLE001 - closing after an abort: the processes are gone either way
                pass

    return Backend(_dask_executor(client), f"a Dask LocalCluster of {workers} workers",
                   share=lambda data: _scatter(client, shared, data), abort=kill, close=close)


def _scatter(client, shared, data):
    future = client.scatter(data, broadcast=True, hash=True)
    shared.append(future)  # held until the backend closes, so that the workers keep it
    return future


def _scheduler(address, timeout, models):
    from distributed import Client

    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as error:
        raise FlexcosimError(f"--scheduler {address}: cannot connect to a Dask scheduler there within "
                             f"{timeout:g} s ({type(error).__name__}: {error})") from None
    try:
        client.wait_for_workers(1, timeout=timeout)
        if models:
            _check_workers(client, address, models)
    except BaseException as error:
        client.close(timeout=_CLOSE_TIMEOUT)
        if isinstance(error, (TimeoutError, OSError)):
            raise FlexcosimError(f"--scheduler {address}: the scheduler has no worker (waited {timeout:g} s); "
                                 f"start some with `dask worker {address} --nthreads 1`") from None
        raise
    executor, shared = _dask_executor(client), []

    def close():
        shared.clear()
        try:
            client.close(timeout=_CLOSE_TIMEOUT)
        except Exception:  # noqa: BLE001 - as for a LocalCluster
            pass

    return Backend(executor, f"the Dask cluster at {address}", share=lambda data: _scatter(client, shared, data),
                   abort=lambda: executor.shutdown(wait=False), close=close)


def _check_workers(client, address, models):
    """Every worker of the cluster must build the planned models with the planned digests."""
    from .worker import probe

    pairs = sorted({(model, fmi) for model, fmi, _ in models})
    try:
        found = client.run(probe, pairs)
    except Exception as error:  # noqa: BLE001 - whatever a worker without flexcosim raises
        raise FlexcosimError(f"--scheduler {address}: a worker cannot run flexcosim "
                             f"({type(error).__name__}: {error}); install flexcosim on every worker") from None
    expected = {(model, fmi): digest for model, fmi, digest in models}
    for worker, digests in sorted(found.items()):
        wrong = [f"{model} (FMI {fmi}) {digests[(model, fmi)]} != {digest}"
                 for (model, fmi), digest in expected.items() if digests[(model, fmi)] != digest]
        if wrong:
            raise FlexcosimError(f"--scheduler {address}: worker {worker} has another flexcosim: its model digests "
                                 f"differ from the client's ({'; '.join(wrong)}); install the same flexcosim "
                                 f"on the client and the workers")
