"""Errors that reach the user as one line and exit status 2."""


class UsageError(Exception):
    """Bad input from the user: printed as one line by the CLI, exit status 2."""
