"""Parsing the JSON and YAML that users hand to diffwalk (characters, motions, configurations).

The readers turn every failure into their own one-line error; these helpers make sure that a
failure is a :class:`ParseFailure` with a line number and a one-line reason, never another
exception:

- nesting is bounded: YAML to :data:`MAX_DEPTH` levels, JSON to what Python's decoder reaches;
  ``[[[[...`` many thousand levels deep is an error, not a ``RecursionError`` or a parser that
  runs for seconds;
- YAML is read with ``safe_load``'s constructors (no Python objects); values that YAML's
  resolver would build but cannot (a date ``2024-13-45``) are errors of the file; with
  ``unique_keys`` a duplicate key is an error (PyYAML keeps the last silently), and so is a key
  that is a list or a mapping;
- messages are one line (PyYAML's own span several) and quote file content shortly
  (:func:`brief`).
"""

from __future__ import annotations

import json
import reprlib

import yaml

from .errors import single_line as one_line

MAX_DEPTH = 64
"""deepest nesting of YAML lists and mappings read (diffwalk's own files: 6 at most)"""

_brief = reprlib.Repr()
_brief.maxstring = 60
_brief.maxother = 60
_brief.maxlist = _brief.maxtuple = _brief.maxdict = _brief.maxset = 6
_brief.maxlevel = 2


def brief(value) -> str:
    """``repr(value)`` shortened for a message: long strings and lists cut with ``...``, nested
    structures to 2 levels (a YAML alias chain that expands exponentially stays short)"""
    return _brief.repr(value)


class ParseFailure(Exception):
    """A text that does not parse: ``line`` (1-based, None if unknown) and a one-line ``reason``."""

    def __init__(self, reason: str, line: int | None = None):
        super().__init__(reason)
        self.reason = one_line(reason)
        self.line = line


def load_json(text: str):
    """``json.loads(text)``; :class:`ParseFailure` for invalid JSON or nesting deeper than
    Python's decoder recurses (about a thousand levels)"""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ParseFailure(e.msg, e.lineno) from None
    except RecursionError:
        raise ParseFailure("nested too deeply") from None
    except ValueError as e:  # an integer of thousands of digits: int() refuses it
        raise ParseFailure(f"a value JSON cannot build: {e}") from None


class _Loader(yaml.SafeLoader):
    """SafeLoader with the nesting of nodes bounded"""

    unique_keys = False

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ParseFailure(f"nested more than {MAX_DEPTH} levels deep", mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if self.unique_keys and isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    hash(key)
                except TypeError:
                    raise ParseFailure(f"a key that is a {type(key).__name__}, not a name",
                                       key_node.start_mark.line + 1) from None
                if key in seen:
                    raise ParseFailure(f"duplicate key {brief(key)}", key_node.start_mark.line + 1)
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


class _UniqueLoader(_Loader):
    unique_keys = True


def load_yaml(text: str, *, unique_keys: bool = False):
    """``yaml.safe_load(text)`` (see the module docstring); :class:`ParseFailure` for anything
    that is not a valid YAML document of plain data"""
    try:
        return yaml.load(text, Loader=_UniqueLoader if unique_keys else _Loader)
    except ParseFailure:
        raise
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        raise ParseFailure(e.problem or e.context or "not valid", None if mark is None else mark.line + 1) from None
    except yaml.YAMLError as e:  # ReaderError: "unacceptable character #x000b: ...", then where
        raise ParseFailure((str(e).splitlines() or ["not valid"])[0]) from None
    except RecursionError:
        raise ParseFailure(f"nested more than {MAX_DEPTH} levels deep") from None
    except (ValueError, TypeError, OverflowError) as e:  # a timestamp like 2024-13-45, ...
        raise ParseFailure(f"a value YAML cannot build: {e}") from None


def decode(data: bytes) -> str:
    """UTF-8 (a byte order mark dropped); :class:`ParseFailure` naming the line of a byte that is
    not UTF-8"""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ParseFailure(f"not UTF-8 text (byte {data[e.start]:#04x})", data[:e.start].count(b"\n") + 1) from None
