"""The one error type of :mod:`diffwalk.motion`."""


class MotionError(ValueError):
    """A motion file or clip is invalid.

    The message names the file and, where there is one, the line, and says what was expected.
    ``diffwalk`` prints it as one line and exits with status 2.
    """


class MotionWarning(UserWarning):
    """Something about a motion file that may be wrong but need not be (a guessed unit that
    makes the skeleton implausibly tall or short). ``diffwalk`` prints it as one line
    ``diffwalk: warning: ...`` on stderr."""
