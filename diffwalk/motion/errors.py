"""The one error type of :mod:`diffwalk.motion`."""


class MotionError(ValueError):
    """A motion file or clip is invalid.

    The message names the file and, where there is one, the line, and says what was expected.
    ``diffwalk`` prints it as one line and exits with status 2.
    """
