"""The ``terrain:`` section of learning problems (``env.terrain`` of imitation and steering
problems): one strict parser, :class:`TerrainConfig`, for every problem file.

Either an EXR heightmap written by another program::

    env:
      terrain:
        exr: heights.exr          # relative to the problem file
        pixel_size_m: 0.05        # unless the file has the diffwalk_pixel_size attribute
        origin_m: [-5.0, -5.0]    # centre of the bottom-left pixel (default: the grid centred)

or a generated one, the sum of its parts (``Terrain.generate``; all off by default, which is
the flat plane z = 0 and the simulator's original contact code)::

    env:
      terrain:
        hills_deg: 10             # slopes of up to 10 degrees, changing every hill_length_m
        steps_m: 0.05             # a rise or fall of 5 cm every step_length_m
        rough_m: 0.03             # smooth noise of +-3 cm, features of about feature_m
        variants: 8               # 8 terrains (seeds seed .. seed + 7): a training world draws
                                  # one at every episode start, evaluation world i stands on i % 8

Every key is checked (an unknown one is one line naming the known ones).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

from ..rewards.config import ConfigBase, ConfigError

GENERATED = ("slope_deg", "hills_deg", "steps_m", "rough_m")
"""the generator's parts: a terrain is generated when one of them is not 0"""


def _number(where: str, name: str, v, *, lo: float | None = None, hi: float | None = None, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}.{name}: expected a finite number, got {v!r}")
    if positive and v <= 0:
        raise ConfigError(f"{where}.{name}: must be > 0, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ConfigError(f"{where}.{name}: must be in [{lo:g}, {hi:g}], got {v!r}")


def _pair(where: str, name: str, v, positive=False):
    if v is None:
        return
    if not isinstance(v, tuple) or len(v) != 2:
        raise ConfigError(f"{where}.{name}: expected [x, y] in metres, got {v!r}")
    for x in v:
        _number(where, name, x, positive=positive)


@dataclass(frozen=True)
class TerrainConfig(ConfigBase):
    """The ground of a problem (see the module docstring); the default is the plane z = 0."""

    exr: str | None = None
    """an OpenEXR heightmap [m] (one float channel), relative to the problem file"""
    channel: str | None = None
    """the EXR channel of the heights (default: the first of Y, Z, R, height, or the only one)"""
    pixel_size_m: float | None = None
    """the EXR's pixel size [m] (default: its diffwalk_pixel_size attribute)"""
    origin_m: tuple[float, float] | None = None
    """[m] the grid's first sample (x0, y0) (EXR default: its diffwalk_origin attribute, else the
    grid centred on the origin; generated default: (-5, -size_m[1] / 2))"""
    slope_deg: float = 0.0
    """a constant incline rising along direction_deg [degrees]"""
    direction_deg: float = 0.0
    """the direction of slope, hills and steps (0: +x, the walks' direction) [degrees]"""
    hills_deg: float = 0.0
    """hills: the slope moves between random values in [-hills_deg, hills_deg] [degrees]"""
    hill_length_m: float = 4.0
    steps_m: float = 0.0
    """a rise or fall of this height every step_length_m [m]"""
    step_length_m: float = 1.0
    step_edge_m: float = 0.1
    """each step's edge is a smooth ramp this long [m]"""
    rough_m: float = 0.0
    """smooth noise, its largest |height| [m]"""
    feature_m: float = 0.5
    """the noise's feature length [m]"""
    seed: int = 0
    variants: int = 1
    """generated terrains (seeds seed, seed + 1, ...), one per world"""
    size_m: tuple[float, float] = (50.0, 10.0)
    """the generated grid's extent along x and y [m]"""
    pixel_m: float = 0.05
    """the generated grid's sample spacing [m]"""
    flat_start_m: float = 2.0
    """level ground up to this far along direction_deg (hills, steps and noise begin there) [m]"""

    def __post_init__(self):
        n = type(self).__name__
        for k in ("exr", "channel"):
            v = getattr(self, k)
            if v is not None and (not isinstance(v, str) or not v):
                raise ConfigError(f"{n}.{k}: expected a non-empty string or null, got {v!r}")
        if self.pixel_size_m is not None:
            _number(n, "pixel_size_m", self.pixel_size_m, positive=True)
        _pair(n, "origin_m", self.origin_m)
        _pair(n, "size_m", self.size_m, positive=True)
        _number(n, "slope_deg", self.slope_deg, lo=-60.0, hi=60.0)
        _number(n, "direction_deg", self.direction_deg)
        _number(n, "hills_deg", self.hills_deg, lo=0.0, hi=60.0)
        for k in ("steps_m", "rough_m"):
            _number(n, k, getattr(self, k), lo=0.0, hi=10.0)
        for k in ("hill_length_m", "step_length_m", "step_edge_m", "feature_m", "pixel_m"):
            _number(n, k, getattr(self, k), positive=True)
        _number(n, "flat_start_m", self.flat_start_m)
        for k in ("seed", "variants"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or (k == "variants" and v < 1):
                raise ConfigError(f"{n}.{k}: expected an integer{' >= 1' if k == 'variants' else ''}, got {v!r}")
        generated = [k for k in GENERATED if getattr(self, k)]
        if self.exr is not None and generated:
            raise ConfigError(f"{n}: exr and {', '.join(generated)}: a terrain is read or generated, not both")
        if self.exr is not None and self.variants != 1:
            raise ConfigError(f"{n}.variants: an EXR terrain is one terrain, got {self.variants!r}")
        if self.exr is None and (self.pixel_size_m is not None or self.channel is not None):
            raise ConfigError(f"{n}: pixel_size_m and channel are for an exr: terrain")

    @property
    def enabled(self) -> bool:
        """a terrain other than the plane z = 0"""
        return self.exr is not None or any(getattr(self, k) for k in GENERATED)

    def resolve(self, base_dir: str | Path) -> "TerrainConfig":
        """the same with a relative ``exr`` path made absolute from ``base_dir`` (the problem
        file's directory)"""
        if self.exr is None or Path(self.exr).is_absolute():
            return self
        return self.replace(exr=str((Path(base_dir) / self.exr).absolute()))

    def build(self):
        """the terrains (a list of ``Terrain``, one per variant) or None for the plane; a bad EXR
        file raises ``TerrainError`` (one line). Cached: the same section builds once."""
        return _build(self) if self.enabled else None


@functools.lru_cache(maxsize=8)
def _build(cfg: TerrainConfig):
    from .terrain import Terrain

    if cfg.exr is not None:
        return [Terrain.from_exr(cfg.exr, pixel_size=cfg.pixel_size_m, origin=cfg.origin_m, channel=cfg.channel)]
    origin = cfg.origin_m if cfg.origin_m is not None else (-5.0, -0.5 * cfg.size_m[1])
    return [Terrain.generate(slope_deg=cfg.slope_deg, direction_deg=cfg.direction_deg, hills_deg=cfg.hills_deg,
                             hill_length_m=cfg.hill_length_m, steps_m=cfg.steps_m, step_length_m=cfg.step_length_m,
                             step_edge_m=cfg.step_edge_m, rough_m=cfg.rough_m, feature_m=cfg.feature_m,
                             seed=cfg.seed + v, size_m=cfg.size_m, origin_m=origin, pixel_m=cfg.pixel_m,
                             flat_start_m=cfg.flat_start_m)
            for v in range(cfg.variants)]


def resolve_exr_path(data, base_dir: str | Path):
    """a problem file's mapping with ``env.terrain.exr``, when it is a relative path, made
    absolute from ``base_dir`` (the file's directory); anything else is left for the schema's
    checks"""
    env = data.get("env") if isinstance(data, dict) else None
    terrain = env.get("terrain") if isinstance(env, dict) else None
    exr = terrain.get("exr") if isinstance(terrain, dict) else None
    if not isinstance(exr, str) or not exr or Path(exr).is_absolute():
        return data
    return {**data, "env": {**env, "terrain": {**terrain, "exr": str((Path(base_dir) / exr).absolute())}}}
