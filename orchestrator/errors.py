"""Errors that the command line reports as a message, without a traceback."""


class FlexcosimError(Exception):
    """Base of every error caused by bad input or a failed build."""
