"""Errors meant for the user: the command line prints their message (one
sentence naming the problem and the fix) without a traceback."""


class LfidError(Exception):
    """A problem the user can fix; the message says how."""


class SimulatorError(LfidError):
    """The simulator service could not do what was asked."""
