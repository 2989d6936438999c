"""Problem files, read in one place: trajectory optimisation and learning are one family.

``load(path)`` reads a YAML problem file and picks its schema:

- a ``task:`` key makes it a learning problem for ``diffwalk train``: ``task: steer``
  (:class:`diffwalk.tasks.problem.SteerProblem`) or ``task: imitate`` (the keys of ``diffwalk
  imitate``'s configuration, :class:`diffwalk.learn.config.ImitateConfig`, its ``clip``
  relative to the file);
- otherwise ``method:`` picks a trajectory-optimisation schema for ``diffwalk trajopt``
  (collocation, the default, or shooting | multiple_shooting; :mod:`diffwalk.trajopt.problem`).

``expect="learn"`` or ``"trajopt"`` turns a file of the other kind into one line saying which
command runs it. Every error is a :class:`ProblemFileError` (a UsageError: one line, exit 2).
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import UsageError

TASKS = ("steer", "imitate")


class ProblemFileError(UsageError):
    """a problem file that cannot be used (one line: file, key, what was expected)"""


def read_data(path: str | os.PathLike, error=ProblemFileError):
    """the mapping of a YAML problem file (bounded, ``safe_load``); ``error``: the exception
    class of a file that cannot be read or parsed"""
    from .textfiles import ParseFailure, decode, load_yaml

    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: no such problem file") from None
    except IsADirectoryError:
        raise error(f"{path}: a directory, not a problem file") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror}") from None
    try:
        data = load_yaml(decode(raw))
    except ParseFailure as e:
        line = f" line {e.line}" if e.line else ""
        raise error(f"{path}:{line} not valid YAML: {e.reason}") from None
    return {} if data is None else data


def kind_of(data) -> str:
    """'learn' for a mapping with a task: key, else 'trajopt'"""
    return "learn" if isinstance(data, dict) and "task" in data else "trajopt"


def load(path: str | os.PathLike, expect: str | None = None):
    """the problem of a file (see the module docstring)"""
    path = Path(path)
    data = read_data(path)
    kind = kind_of(data)
    if expect == "trajopt" and kind == "learn":
        raise ProblemFileError(f"{path}: a learning problem (task: {data['task']!r}): run it with "
                               f"`diffwalk train {path}`")
    if expect == "learn" and kind == "trajopt":
        raise ProblemFileError(f"{path}: a trajectory-optimisation problem (no task: key): run it with "
                               f"`diffwalk trajopt {path}`, or add task: steer | imitate")
    if kind == "trajopt":
        from .trajopt.problem import load_problem

        return load_problem(path)
    return learning_problem(data, path)


def learning_problem(data: dict, path: Path):
    from .rewards.config import ConfigError

    from .sim.terrain_config import resolve_exr_path

    task = data.get("task")
    if task not in TASKS:
        raise ProblemFileError(f"{path}: task: expected one of {', '.join(TASKS)}, got {task!r}")
    data = resolve_exr_path(data, path.parent)  # env.terrain.exr: relative to the file, as clip is
    try:
        if task == "steer":
            import dataclasses

            from .tasks.problem import SteerProblem

            d = dict(data)
            if "source" in d:
                raise ProblemFileError(f"{path}: source: set by the loader, not a key of a problem file")
            prob = SteerProblem.from_dict(d, where=str(path))
            return dataclasses.replace(prob, source=str(path))
        from .learn.config import ImitateConfig

        d = {k: v for k, v in data.items() if k != "task"}
        if "clip" not in d:
            raise ProblemFileError(f"{path}: an imitation problem needs clip: PATH")
        if not isinstance(d["clip"], str) or not d["clip"]:
            raise ProblemFileError(f"{path}: clip: expected the path of a clip, got {d['clip']!r}")
        clip = Path(d["clip"])
        d["clip"] = str(clip if clip.is_absolute() else path.parent / clip)
        return ImitateConfig.from_dict(d, where=str(path))
    except ConfigError as e:
        msg = str(e)
        for head in (f"{path}.", "SteerProblem.", "ImitateConfig.", f"{path}: "):
            if msg.startswith(head):
                msg = msg[len(head):]
                break
        raise ProblemFileError(f"{path}: {msg}") from None
    except (TypeError, ValueError) as e:  # a value of the wrong kind deep inside a section
        raise ProblemFileError(f"{path}: {e}") from None
