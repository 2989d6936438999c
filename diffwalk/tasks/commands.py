"""Commands of a steering task: what each world is asked to do, sampled or scheduled.

A world's command is a walk target (a point on the ground), a speed, a *look offset* (the
angle of the facing relative to the direction of travel: 0 walks forward, 180 deg backwards,
-90 deg sidesteps left -- the target on the facing's left -- and +90 deg right; any other angle
looks at a separate target while walking) and a stand flag. Every decision the facing and the
velocity are recomputed from where the reference's path is (``update``), and a target that is
reached moves to a new random spot (the thesis' target respawn). A command changes at random
intervals (``switch_seconds``) during training, so that one controller learns the switches.

``CommandSampler.sample(mask)`` draws new commands for the masked worlds from the problem's
distribution (:class:`diffwalk.tasks.problem.TaskConfig`); ``set(mask, ...)`` gives explicit
ones (a command schedule, ``diffwalk play``).
"""

from __future__ import annotations

import math

import torch

MODES = ("stand", "forward", "backward", "left", "right", "look")
"""stand still; walk to the target facing it, facing away from it (backwards), with it on the
left (sidestep left) or on the right; walk to it facing a separate look direction"""

MODE_OFFSET_DEG = {"forward": 0.0, "backward": 180.0, "left": -90.0, "right": 90.0}


class CommandSampler:
    """Per-world commands (see the module docstring); writes them into a CommandedReference."""

    def __init__(self, task, cref, worlds: int, decision_seconds: float, seed: int = 0, dtype=torch.float32):
        self.task = task
        self.cref = cref
        self.W = int(worlds)
        self.dt = float(decision_seconds)
        self.dtype = dtype
        self.gen = torch.Generator().manual_seed(int(seed) + 7919)
        W = self.W
        self.target = torch.zeros(W, 2, dtype=dtype)
        self.speed = torch.zeros(W, dtype=dtype)
        self.offset = torch.zeros(W, dtype=dtype)
        """look offset [rad]: facing minus the direction of travel"""
        self.stand = torch.zeros(W, dtype=torch.bool)
        self.mode = torch.zeros(W, dtype=torch.long)
        self.timer = torch.zeros(W, dtype=dtype)
        """seconds until the next command switch"""
        self.look_max_deg = float(task.look_deg[1]) if task.curriculum_steps == 0 else float(task.look_deg[0])
        self.switches = 0
        self.respawns = 0
        names = list(task.modes)
        self.mode_names = names
        self.probs = torch.tensor([float(task.modes[n]) for n in names], dtype=torch.float64)

    def state_dict(self) -> dict:
        return {"target": self.target.clone(), "speed": self.speed.clone(), "offset": self.offset.clone(),
                "stand": self.stand.clone(), "mode": self.mode.clone(), "timer": self.timer.clone(),
                "gen": self.gen.get_state(), "look_max_deg": self.look_max_deg, "switches": self.switches,
                "respawns": self.respawns}

    def load_state_dict(self, d: dict) -> None:
        for k in ("target", "speed", "offset", "stand", "mode", "timer"):
            setattr(self, k, d[k].clone())
        self.gen.set_state(d["gen"])
        self.look_max_deg, self.switches, self.respawns = float(d["look_max_deg"]), int(d["switches"]), int(
            d["respawns"])

    # ------------------------------------------------------------------------------------
    def _u(self, n: int, lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(n, generator=self.gen, dtype=torch.float64).to(self.dtype)

    def set_curriculum(self, env_steps: int) -> None:
        """the look curriculum: the largest look offset grows linearly from look_deg[0] to
        look_deg[1] over ``curriculum_steps`` environment steps"""
        t = self.task
        if t.curriculum_steps > 0:
            f = min(1.0, env_steps / t.curriculum_steps)
            self.look_max_deg = t.look_deg[0] + f * (t.look_deg[1] - t.look_deg[0])

    def _new_targets(self, mask: torch.Tensor, origin: torch.Tensor) -> None:
        n = int(mask.sum())
        if n == 0:
            return
        t = self.task
        ang = self._u(n, -math.pi, math.pi)
        dist = self._u(n, *t.target_distance_m)
        pts = origin[mask] + torch.stack([dist * torch.cos(ang), dist * torch.sin(ang)], -1)
        self.target[mask] = pts

    def sample(self, mask: torch.Tensor, origin: torch.Tensor) -> None:
        """new commands for the masked worlds; ``origin`` (W, 2): where their paths are"""
        n = int(mask.sum())
        if n == 0:
            return
        t = self.task
        idx = torch.multinomial(self.probs, n, replacement=True, generator=self.gen)
        self.mode[mask] = idx
        names = self.mode_names
        speed = torch.zeros(n, dtype=self.dtype)
        offset = torch.zeros(n, dtype=self.dtype)
        stand = torch.zeros(n, dtype=torch.bool)
        for i, name in enumerate(names):
            sel = idx == i
            m = int(sel.sum())
            if m == 0:
                continue
            if name == "stand":
                stand[sel] = True
                continue
            rng = t.speed[name] if name in t.speed else t.speed["forward"]
            speed[sel] = self._u(m, *rng)
            if name == "look":
                lim = math.radians(self.look_max_deg)
                offset[sel] = self._u(m, -lim, lim)
            else:
                offset[sel] = math.radians(MODE_OFFSET_DEG[name])
        self.speed[mask] = speed
        self.offset[mask] = offset
        self.stand[mask] = stand
        self._new_targets(mask, origin)
        lo, hi = t.switch_seconds
        self.timer[mask] = self._u(n, lo, hi)
        self.switches += n

    def set(self, mask: torch.Tensor, *, target=None, speed=None, offset_rad=None, stand=None) -> None:
        """explicit commands for the masked worlds (a schedule)"""
        if target is not None:
            self.target = torch.where(mask[:, None], torch.as_tensor(target, dtype=self.dtype).expand(self.W, 2),
                                      self.target)
        if speed is not None:
            self.speed = torch.where(mask, torch.as_tensor(speed, dtype=self.dtype).expand(self.W), self.speed)
        if offset_rad is not None:
            self.offset = torch.where(mask, torch.as_tensor(offset_rad, dtype=self.dtype).expand(self.W), self.offset)
        if stand is not None:
            self.stand = torch.where(mask, torch.as_tensor(stand, dtype=torch.bool).expand(self.W), self.stand)
        self.timer = torch.where(mask, torch.full_like(self.timer, float("inf")), self.timer)

    def update(self, origin: torch.Tensor, *, switch: bool = True, respawn: bool = True) -> torch.Tensor:
        """one decision: switch the commands whose time is up (``switch``), move reached targets
        (``respawn``), then write facing, velocity and stand into the reference. ``origin`` (W, 2):
        the reference paths' positions. Returns the worlds whose command switched (bool (W,))."""
        switched = torch.zeros(self.W, dtype=torch.bool)
        if switch:
            self.timer = self.timer - self.dt
            switched = self.timer <= 0
            if bool(switched.any()):
                self.sample(switched, origin)
        if respawn:
            d = torch.linalg.vector_norm(self.target - origin, dim=-1)
            reached = d < self.task.reach_m
            if bool(reached.any()):
                self._new_targets(reached, origin)
                self.respawns += int(reached.sum())
        self.write(origin)
        return switched

    def travel_direction(self, origin: torch.Tensor) -> torch.Tensor:
        dv = self.target - origin
        return torch.atan2(dv[:, 1], dv[:, 0])

    def write(self, origin: torch.Tensor) -> None:
        travel = self.travel_direction(origin)
        facing = travel + self.offset
        vel = torch.stack([self.speed * torch.cos(-self.offset), self.speed * torch.sin(-self.offset)], -1)
        all_ = torch.ones(self.W, dtype=torch.bool)
        keep = self.stand  # a standing world keeps facing where it faces
        facing = torch.where(keep, self.cref.cmd_facing, facing)
        self.cref.command(all_, velocity=vel, facing=facing, stand=self.stand)
