"""Errors that the command line reports as a message, without a traceback."""


class FlexcosimError(Exception):
    """Base of every error caused by bad input or a failed build."""


class PostprocessError(FlexcosimError):
    """A finished run's data are written, but some of its metrics or figures failed (the message names them)."""


class WorkerLost(FlexcosimError):
    """A worker process died under a run (killed, or out of memory); the runs finished before it are kept."""
