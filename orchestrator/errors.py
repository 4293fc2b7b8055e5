"""Errors that the command line reports as a message, without a traceback: bad input, failed builds, lost workers."""


class FlexcosimError(Exception):
    """Base of every error caused by bad input or a failed build."""


class PostprocessError(FlexcosimError):
    """A finished run's data are written, but some of its metrics or figures failed (the message names them)."""


class WorkerLost(FlexcosimError):
    """A worker process died under a run (killed, or out of memory); the runs finished before it are kept."""


class EnginesDisagree(FlexcosimError):
    """The batch engine and the FMU co-simulation gave different runs (the message names them)."""


class ScenarioError(FlexcosimError):
    """One or more problems in a scenario; ``problems`` lists them."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("\n  ".join(["invalid scenario:"] + self.problems))

    def __reduce__(self):  # so that it survives the trip back from a sweep worker
        return type(self), (self.problems,)
