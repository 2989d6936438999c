"""Command schedules: segments of commands in time, from a file or drawn at random.

A schedule file (YAML, ``problems/schedule_tour.yaml``)::

    segments:
      - {seconds: 3, mode: stand}
      - {seconds: 5, mode: forward, speed: 1.2}
      - {seconds: 4, mode: left, speed: 0.4}
      - {seconds: 4, mode: backward, speed: 0.6}
      - {seconds: 5, mode: forward, speed: 1.0, turn_deg: 180}   # turn to a target behind
      - {seconds: 5, mode: look, speed: 1.0, look_deg: 90}       # look left while walking
      - {seconds: 3, mode: stand}

Keys of a segment: ``seconds`` (> 0); ``mode`` (stand, forward, backward, left, right, look);
``speed`` [m/s] (moving modes; default 1.0); ``turn_deg``: the direction of travel turns by this
at the segment's start (default 0; positive to the left); ``look_deg``: look mode's facing
relative to the direction of travel (positive to the left; default 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UsageError
from .commands import MODE_OFFSET_DEG, MODES

SEGMENT_KEYS = ("seconds", "mode", "speed", "turn_deg", "look_deg")


@dataclass(frozen=True)
class Segment:
    seconds: float
    mode: str = "forward"
    speed: float = 1.0
    turn_deg: float = 0.0
    look_deg: float = 0.0

    @property
    def stand(self) -> bool:
        return self.mode == "stand"

    @property
    def offset_rad(self) -> float:
        """facing minus direction of travel [rad] (commands.MODE_OFFSET_DEG; look: minus look_deg's
        sense -- look_deg is the facing to the left of travel)"""
        if self.mode == "look":
            return math.radians(self.look_deg)
        return math.radians(MODE_OFFSET_DEG.get(self.mode, 0.0))

    def to_dict(self) -> dict:
        return {"seconds": self.seconds, "mode": self.mode, "speed": self.speed, "turn_deg": self.turn_deg,
                "look_deg": self.look_deg}


class ScheduleError(UsageError):
    pass


def _num(where: str, v, lo: float | None = None, hi: float | None = None, strict_lo: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScheduleError(f"{where}: expected a number, got {v!r}")
    if lo is not None and (v <= lo if strict_lo else v < lo):
        raise ScheduleError(f"{where}: must be {'>' if strict_lo else '>='} {lo:g}, got {v!r}")
    if hi is not None and v > hi:
        raise ScheduleError(f"{where}: must be <= {hi:g}, got {v!r}")
    return float(v)


def parse_schedule(data, where: str = "schedule") -> list[Segment]:
    if not isinstance(data, dict) or set(data) != {"segments"}:
        keys = list(data) if isinstance(data, dict) else type(data).__name__
        raise ScheduleError(f"{where}: expected a mapping with the one key 'segments', got {keys!r}")
    segs = data["segments"]
    if not isinstance(segs, list) or not segs:
        raise ScheduleError(f"{where}: segments: expected a non-empty list")
    out = []
    for i, s in enumerate(segs):
        w = f"{where}: segments[{i}]"
        if not isinstance(s, dict):
            raise ScheduleError(f"{w}: expected a mapping, got {s!r}")
        unknown = [k for k in s if k not in SEGMENT_KEYS]
        if unknown:
            raise ScheduleError(f"{w}: unknown key(s) {', '.join(map(repr, unknown))}; known keys are: "
                                f"{', '.join(SEGMENT_KEYS)}")
        if "seconds" not in s:
            raise ScheduleError(f"{w}: needs seconds")
        mode = s.get("mode", "forward")
        if mode not in MODES:
            raise ScheduleError(f"{w}.mode: expected one of {', '.join(MODES)}, got {mode!r}")
        out.append(Segment(seconds=_num(f"{w}.seconds", s["seconds"], 0.0, 3600.0, strict_lo=True), mode=mode,
                           speed=_num(f"{w}.speed", s.get("speed", 1.0), 0.0, 10.0),
                           turn_deg=_num(f"{w}.turn_deg", s.get("turn_deg", 0.0), -360.0, 360.0),
                           look_deg=_num(f"{w}.look_deg", s.get("look_deg", 0.0), -180.0, 180.0)))
    return out


def load_schedule(path) -> list[Segment]:
    from ..textfiles import ParseFailure, decode, load_yaml

    p = Path(path)
    try:
        data = load_yaml(decode(p.read_bytes()))
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: no such file") from None
    except OSError as e:
        raise ScheduleError(f"{p}: cannot read: {e.strerror or e}") from None
    except ParseFailure as e:
        where = f"line {e.line}: " if e.line is not None else ""
        raise ScheduleError(f"{p}: {where}not a valid YAML schedule: {e.reason}") from None
    return parse_schedule(data, str(p))


def random_schedule(commands, seconds: float, segment_seconds: tuple[float, float], seed: int,
                    look_max_deg: float | None = None) -> list[Segment]:
    """segments drawn from a problem's command distribution (its modes and speed ranges), each
    with a random turn of the direction of travel in [-180, 180] deg, covering ``seconds``"""
    rng = np.random.default_rng(int(seed))
    names = list(commands.modes)
    p = np.array([commands.modes[n] for n in names], dtype=float)
    p /= p.sum()
    look = commands.look_deg[1] if look_max_deg is None else look_max_deg
    out, t = [], 0.0
    while t < seconds - 1e-9:
        mode = names[int(rng.choice(len(names), p=p))]
        dur = float(rng.uniform(*segment_seconds))
        rng_ = commands.speed.get(mode, commands.speed["forward"])
        speed = 0.0 if mode == "stand" else float(rng.uniform(*rng_))
        turn = float(rng.uniform(-180.0, 180.0)) if out else 0.0
        lk = float(rng.uniform(-look, look)) if mode == "look" else 0.0
        out.append(Segment(seconds=dur, mode=mode, speed=speed, turn_deg=turn, look_deg=lk))
        t += dur
    return out


def segment_starts(schedule: list[Segment]) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum([s.seconds for s in schedule])])
