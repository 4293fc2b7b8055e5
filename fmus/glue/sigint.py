"""The SIGINT guard: no KeyboardInterrupt at the first instruction of a method that the runtime calls.

Every FMI call catches BaseException (:mod:`fmus.glue.calls`), but one window remains that no
``try`` can close: a SIGINT that arrives while the host is calling into the FMU is raised at the
very first instruction of the method the runtime calls, before its ``try``, and the exception
would reach the runtime, which crashes the host. :class:`SigintGuard`, put in front of the host's
SIGINT handler when the first instance is created in the main thread (:func:`guard_sigint`),
defers exactly those: in the frame of an :func:`entry_point` it records the interrupt for the
next doStep instead of raising; anywhere else it calls the host's handler.
"""
import signal
import threading

#: Interrupts that no instance records (in the static state (de)serializers): the next doStep reports them.
STATIC_INTERRUPTS = []
#: The code of every method the runtimes call (:func:`entry_point`): no KeyboardInterrupt in their frames.
ENTRY_CODES = set()


def entry_point(method):
    """Mark ``method`` as one that the runtime calls: a SIGINT in its frame is deferred, not raised.

    Parameters
    ----------
    method : function
        A method of the glue (a function, not yet made a staticmethod).

    Returns
    -------
    function
        ``method`` itself.
    """
    ENTRY_CODES.add(method.__code__)
    return method


class SigintGuard:
    """A SIGINT handler in front of the host's: no KeyboardInterrupt in the frame of an FMI call's method.

    Python raises KeyboardInterrupt in whatever frame runs when it handles the signal. In the
    frame of a method the runtime calls (:data:`ENTRY_CODES`), that can be its first
    instruction, before its ``try``: the exception would reach the runtime, which crashes the
    host. There the guard records the interrupt on the instance (the next doStep reports it,
    see :meth:`fmus.glue.calls.FmiCalls._step`); in every other frame it calls the host's handler.
    """

    def __init__(self, previous):
        self.previous_sigint_handler = previous

    def __call__(self, signum, frame):
        if frame is not None and frame.f_code in ENTRY_CODES:
            slave = frame.f_locals.get("self")
            call = f"an FMI call ({frame.f_code.co_name})"
            if slave is not None:  # a method of a slave
                slave.interrupted = True
                slave._pending = slave._pending or call
            else:  # a static method of the state serialisation
                STATIC_INTERRUPTS.append(call)
            return None
        return self.previous_sigint_handler(signum, frame)


def guard_sigint():
    """Put a :class:`SigintGuard` in front of the SIGINT handler, unless one of this FMU is already in its chain."""
    try:
        if threading.current_thread() is not threading.main_thread():
            return  # Python runs signal handlers in the main thread only: no KeyboardInterrupt elsewhere
        current = handler = signal.getsignal(signal.SIGINT)
        while handler is not None:
            if isinstance(handler, SigintGuard):
                return
            handler = getattr(handler, "previous_sigint_handler", None)
        if callable(current):  # not SIG_IGN, SIG_DFL or a handler outside Python: those raise nothing
            signal.signal(signal.SIGINT, SigintGuard(current))
    except Exception:  # noqa: BLE001 - a host that forbids it keeps its handler as it is
        pass
