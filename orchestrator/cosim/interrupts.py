"""Ctrl-C and SIGTERM as requests that flexcosim honours between FMI calls.

A ``KeyboardInterrupt`` raised inside an FMU's Python code (pythonfmu runs it
in the host's interpreter) or inside an fmpy ctypes call can leave an FMU
half-stepped, and pythonfmu 0.7.0 then double-frees the slave (a crash). So
while :func:`deferred` is active, SIGINT and SIGTERM only set a flag; the
master and the sweep loop look at it between calls and stop cleanly, raising
:class:`Interrupted` (a ``KeyboardInterrupt``) from their own code.
"""
import contextlib
import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A run or sweep stopped on a signal; ``signum`` is the signal, for the exit code 128 + signum."""

    def __init__(self, signum=signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    def __reduce__(self):  # a sweep worker's interrupt comes back to the parent as itself
        return type(self), (self.signum,)


class StopRequest:
    """The flag the handlers set; ``raise_if_set()`` is cheap enough to call every sample."""

    def __init__(self):
        self.signum = None

    def __bool__(self):
        return self.signum is not None

    def _handle(self, signum, frame):
        self.signum = signum

    def raise_if_set(self):
        """Raise :class:`Interrupted` if a stop signal arrived.

        Raises
        ------
        Interrupted
            A stop signal arrived since :func:`deferred` began.
        """
        if self.signum is not None:
            raise Interrupted(self.signum)


_NO_STOP = StopRequest()  # outside the main thread: signals cannot be caught there, nothing to defer


@contextlib.contextmanager
def deferred():
    """Within the block, SIGINT and SIGTERM set the yielded :class:`StopRequest` instead of raising.

    Nested uses share the outermost request. On leaving the block the previous
    handlers come back, and a signal that arrived and was not acted upon is
    raised as :class:`Interrupted`, so it is not lost (unless the block ends
    with another exception, which then propagates instead).

    Yields
    ------
    StopRequest
    """
    if threading.current_thread() is not threading.main_thread():
        yield _NO_STOP
        return
    current = signal.getsignal(signal.SIGINT)
    if isinstance(getattr(current, "__self__", None), StopRequest):  # nested: the outer block handles it
        yield current.__self__
        return
    request = StopRequest()
    # a signal the process was started with ignored (e.g. SIGINT in a background job of a script) stays ignored
    previous = {s: signal.signal(s, request._handle) for s in STOP_SIGNALS if signal.getsignal(s) != signal.SIG_IGN}
    try:
        yield request
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    request.raise_if_set()

