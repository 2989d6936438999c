"""Errors that reach the user as one line and exit status 2."""

import re

_LINE_BREAKS = re.compile(r"\s*[\r\n\x0b\x0c\x1c-\x1e\x85\u2028\u2029]+\s*")


def single_line(text: str) -> str:
    """``text`` with every line break (and the blanks around it) as one space"""
    return _LINE_BREAKS.sub(" ", str(text)).strip()


class OneLineError(Exception):
    """An error whose message is one line, whatever it quotes (a name with a line break in a
    file): the CLI prints it as ``diffwalk CMD: error: MESSAGE``."""

    def __init__(self, *args):
        if len(args) == 1 and isinstance(args[0], str):
            args = (single_line(args[0]),)
        super().__init__(*args)


class UsageError(OneLineError):
    """Bad input from the user: printed as one line by the CLI, exit status 2."""
