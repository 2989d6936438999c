"""The batched imitation environment: W worlds of one character tracking a looped reference.

One *environment step* is one policy decision of one world: the action is held for
``frame_skip`` physics steps (SPEC: 5 physics steps at 75 Hz, 1/15 s). ``ImitationEnv.step`` is
differentiable through the simulator (:class:`~diffwalk.learn.simstep.DecisionSim`) when the
action or the state requires grad, which is the gradient method's path; otherwise it runs the
fast non-differentiable path (``Simulator.simulate``), which the Gymnasium wrapper
(:mod:`diffwalk.envs.vec_env`) and the evaluation use. Both compute observations, losses,
rewards and terminations with the same functions, so they agree for the same states.

Per step and world it reports:

- ``loss``: the differentiable imitation loss (:class:`~diffwalk.learn.config.LossConfig`);
- ``reward``: DeepMimic's imitation reward in [0, 1] (``diffwalk.rewards.deepmimic_reward``
  with its default configuration), -1 where the step terminates the episode (SPEC);
- ``pose_error``: DiffMimic's pose error [m] (``diffwalk.rewards.pose_error_m``);
- ``terminated``: SPEC's early termination (a part other than feet and shins on the ground),
  or the pose error, the root height or the root's horizontal offset beyond the thresholds
  that trigger DiffMimic's demonstration replay, or a non-finite state;
- ``truncated``: the episode reached ``episode_seconds`` (a whole clip, ``Playback.once``: or
  ``hold_seconds`` past the clip's last frame).

Parts that the clip itself puts on the ground (``EnvConfig.contacts_from_clip``: a cartwheel's
hands) are allowed contacts besides the character's feet (``clip_contacts`` lists them).

Resetting is the caller's business: ``replay(mask)`` puts worlds on the reference at their
current time (demonstration replay), ``reset(mask)`` starts new episodes (reference state
initialisation at a random phase when ``random_start``).

Terrain (``EnvConfig.terrain``): the worlds stand on its terrains (several variants: a training
world, ``randomize`` given, draws one at every episode start; otherwise world ``i`` stands on
variant ``i % variants``). The reference, recorded on flat ground, is moved up by the mean
ground height within 25 cm of its root (``Observer.ground_under``): its root height, the loss's
root height and the root-height termination count from the ground. A world put on the
reference (reset, replay) is lifted where a contact point would be below the ground (on flat
ground too: clips that put a foot into the floor).
Observed root heights and part contacts count from the ground under them (``Observer``); the
evaluation's falls too (``fell``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..character import Articulation
from ..learn.config import EnvConfig, LossConfig, RandomizeConfig
from ..learn.policy import RunningNorm
from ..learn.observations import Observer
from ..learn.playback import Playback
from ..learn.simstep import DecisionSim
from ..rewards import DeepMimicConfig, PoseState, Skeleton, deepmimic_reward, pose_error_m
from ..sim.model import Model
from ..sim.terrain import TerrainSet
from .perturb import Randomizer


@dataclass
class StepResult:
    loss: torch.Tensor
    """(W,) differentiable imitation loss"""
    terms: dict
    """(W,) loss terms (detached)"""
    reward: torch.Tensor
    """(W,) DeepMimic reward, -1 where terminated (detached)"""
    pose_error: torch.Tensor
    """(W,) [m] (detached)"""
    terminated: torch.Tensor
    """(W,) bool"""
    truncated: torch.Tensor
    """(W,) bool"""
    causes: dict | None = None
    """(W,) bool per early-termination cause: contact, pose_error, root_height, root_offset, nonfinite"""
    substates: list | None = None
    """with ``substates=True``: the q after every physics step of the decision, each (W, nq)"""


class ImitationEnv:
    """W worlds tracking ``playback`` (see the module docstring)."""

    def __init__(self, art: Articulation, playback: Playback, cfg: EnvConfig = EnvConfig(),
                 loss_cfg: LossConfig = LossConfig(), *, worlds: int = 1, seed: int = 0,
                 deepmimic: DeepMimicConfig = DeepMimicConfig(), sim_threads: int | None = None,
                 randomize: RandomizeConfig | None = None):
        """``randomize``: pushes, observation noise and per-world model factors of training
        worlds (``diffwalk.envs.perturb``); None: the model as it is."""
        cfg = cfg.for_character(art)
        self.art = art
        self.cfg = cfg
        self.loss_cfg = loss_cfg
        self.playback = playback
        self.worlds = int(worlds)
        self.dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
        terrains = cfg.terrain.build()
        self.terrain = None if terrains is None else TerrainSet(terrains)
        """the ground's terrains (None: the plane z = 0)"""
        self.model = Model(art, dtype=cfg.dtype, terrain=self.terrain)
        self.sim = DecisionSim(self.model, substeps=cfg.substeps, frame_skip=cfg.frame_skip,
                               physics_hz=cfg.physics_hz,
                               threads=cfg.sim_threads if sim_threads is None else sim_threads)
        self.observer = Observer(art, self.dtype, cfg.contact_height_m,
                                 None if cfg.contact_allowed is None else tuple(cfg.contact_allowed),
                                 cfg.root_offset_clip_m if cfg.track_root_xy else 0.0, terrain=self.terrain,
                                 scan=cfg.terrain_scan)
        self.clip_contacts: list[str] = []
        """parts allowed on the ground because the clip puts them there (``contacts_from_clip``)"""
        if cfg.contacts_from_clip and cfg.terminate_on_contact:
            parts = self.observer.clip_contact_parts(playback.reference_states(), cfg.contacts_from_clip_m)
            self.clip_contacts = self.observer.allow(parts)
        self.hold_steps = int(round(cfg.hold_seconds * cfg.physics_hz))
        """whole-clip episodes end this many physics steps after the clip's last frame"""
        n_terrain = 1 if self.terrain is None else len(self.terrain)
        self.terrain_index = torch.arange(int(worlds), dtype=torch.long) % n_terrain
        """(W,) each world's terrain (drawn at episode starts for randomised training worlds)"""
        self.observer.terrain_index = self.terrain_index
        self._random_terrain = randomize is not None and n_terrain > 1
        self.skeleton = Skeleton.from_articulation(art)
        self.deepmimic_cfg = deepmimic
        self.generator = torch.Generator().manual_seed(int(seed))
        driven = np.nonzero(np.asarray(art.dof_joint) >= 0)[0]
        self.driven = torch.as_tensor(driven, dtype=torch.long)
        self.n_axes = len(driven)
        self.action_size = art.action_size
        self._kp = torch.tensor(np.array(art.dof_stiffness)[driven], dtype=self.dtype)
        self._kd = torch.tensor(np.array(art.dof_drive_damping)[driven], dtype=self.dtype)
        self._dof_joint = torch.tensor(np.array(art.dof_joint)[driven], dtype=torch.long)
        self._lim2 = torch.tensor(np.maximum(np.array(art.joint_max_force, dtype=float), 1e-9) ** 2, dtype=self.dtype)
        self._q_lo = torch.tensor(np.asarray(art.dof_lower)[6:], dtype=self.dtype)
        self._q_hi = torch.tensor(np.asarray(art.dof_upper)[6:], dtype=self.dtype)
        self.lo = torch.tensor(np.asarray(art.dof_lower)[driven], dtype=self.dtype)
        self.hi = torch.tensor(np.asarray(art.dof_upper)[driven], dtype=self.dtype)
        self.mass = torch.tensor(np.asarray(art.body_mass), dtype=self.dtype)
        self.max_decisions = int(round(cfg.episode_seconds / cfg.decision_seconds))
        W = self.worlds
        self.q = torch.zeros(W, art.coord_count, dtype=self.dtype)
        self.qd = torch.zeros(W, art.dof_count, dtype=self.dtype)
        self.k = torch.zeros(W, dtype=torch.long)
        """physics step of the looped reference each world is at"""
        self.t = torch.zeros(W, dtype=torch.long)
        """decisions since the episode started"""
        self.strength = torch.ones(W, art.joint_count, dtype=self.dtype)
        self.scale: torch.Tensor | None = None
        """per-world factors of masses, ground stiffness, ground damping, friction (W, 4)
        (``diffwalk.sim.SCALES``); None: the model as it is"""
        self.randomizer = None
        if randomize is not None and (randomize.pushes or randomize.scales or randomize.observation_noise > 0
                                      or randomize.starts):
            self.randomizer = Randomizer(randomize, art, W, cfg.decision_seconds, self.generator, self.dtype)
            if randomize.scales:
                self.scale = self.randomizer.scale
        self._obs_stats = RunningNorm(self.observer.size) if (
            self.randomizer is not None and randomize.observation_noise > 0) else None
        self._kin = None
        self.reset(torch.ones(W, dtype=torch.bool))

    # ------------------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self.observer.size

    def close(self):
        self.sim.close()

    def ref(self, k: torch.Tensor) -> dict:
        """the reference at physics steps k (W,), on a terrain moved up by the ground under its root"""
        r = self.playback.at(k)
        if self.terrain is None:
            return r
        with torch.no_grad():
            dz = self.observer.ground_under(r["q"][:, :2]).to(r["q"].dtype)
        r = dict(r)
        q = r["q"].clone()
        q[:, 2] = q[:, 2] + dz
        r["q"] = q
        for key in ("body_pos", "raw_body_pos"):
            if key in r:
                p = r[key].clone()
                p[..., 2] = p[..., 2] + dz[:, None]
                r[key] = p
        return r

    def set_terrain_index(self, index: torch.Tensor) -> None:
        """each world's terrain (W,) (an index into ``terrain``; clamped to it)"""
        self.terrain_index = index.to(torch.long).clone()
        self.observer.terrain_index = self.terrain_index

    def _lift_onto_ground(self, mask: torch.Tensor) -> None:
        """move the masked worlds up where a contact point of theirs is below the ground (a
        terrain's, or the plane's: DeepMimic's skill clips put a foot up to 7.5 cm into the floor,
        where a world started there is thrown up by the contact's spring)"""
        if not bool(mask.any()):
            return
        with torch.no_grad():
            gap = self.observer.lowest_point(self.observer.kinematics(self.q.detach(), None)).min(1).values
            lift = torch.where(mask, (-gap).clamp(min=0.0), torch.zeros_like(gap)).to(self.q.dtype)
        q = self.q.clone()
        q[:, 2] = q[:, 2] + lift
        self.q = q
        self._kin = None

    def state_dict(self) -> dict:
        d = {"q": self.q.detach().clone(), "qd": self.qd.detach().clone(), "k": self.k.clone(),
             "t": self.t.clone(), "strength": self.strength.detach().clone(),
             "generator": self.generator.get_state()}
        if self.terrain is not None:
            d["terrain_index"] = self.terrain_index.clone()
        if self.randomizer is not None:
            d["randomizer"] = self.randomizer.state_dict()
        if self._obs_stats is not None:
            d["obs_stats"] = self._obs_stats.state_dict()
        return d

    def load_state_dict(self, d: dict) -> None:
        self.q, self.qd, self.k, self.t = d["q"].clone(), d["qd"].clone(), d["k"].clone(), d["t"].clone()
        self.strength = d["strength"].clone()
        self.generator.set_state(d["generator"])
        if self.terrain is not None and "terrain_index" in d:
            self.set_terrain_index(d["terrain_index"])
        if self.randomizer is not None and "randomizer" in d:
            self.randomizer.load_state_dict(d["randomizer"])
            if self.scale is not None:
                self.scale = self.randomizer.scale
        if self._obs_stats is not None and "obs_stats" in d:
            self._obs_stats.load_state_dict(d["obs_stats"])
        self._kin = None

    def set_state(self, q: torch.Tensor, qd: torch.Tensor, k: torch.Tensor, strength: torch.Tensor | None = None):
        """put every world into a given state (tests, evaluation)"""
        self.q = q.to(self.dtype).clone()
        self.qd = qd.to(self.dtype).clone()
        self.k = torch.as_tensor(k, dtype=torch.long).clone()
        self.t = torch.zeros_like(self.k)
        if strength is not None:
            self.strength = strength.to(self.dtype).clone()
        self._kin = None

    def detach(self) -> None:
        """cut the gradient history of the state (between gradient windows)"""
        self.q = self.q.detach()
        self.qd = self.qd.detach()
        self.strength = self.strength.detach()
        self._kin = None

    def _put_reference(self, mask: torch.Tensor, k: torch.Tensor) -> None:
        r = self.ref(k)
        m = mask[:, None]
        # a clip beyond a joint's limit starts inside it (DeepMimic's backflip has a shoulder 1.8 rad
        # beyond; started there, the limit's spring throws the body apart)
        q_ref = r["q"].clone()
        q_ref[:, 7:] = torch.minimum(torch.maximum(q_ref[:, 7:], self._q_lo), self._q_hi)
        self.q = torch.where(m, q_ref, self.q)
        self.qd = torch.where(m, r["qd"], self.qd)
        self.strength = torch.where(m, torch.ones_like(self.strength), self.strength)
        self._kin = None
        self._lift_onto_ground(mask)

    def replay(self, mask: torch.Tensor) -> None:
        """demonstration replay: the masked worlds take the reference state at their time"""
        if bool(mask.any()):
            self._put_reference(mask, self.k)

    def reset(self, mask: torch.Tensor, phase_steps: torch.Tensor | None = None) -> None:
        """new episodes in the masked worlds: the reference state at a random phase (reference
        state initialisation; phase 0 when ``random_start`` is off) or at ``phase_steps``"""
        if not bool(mask.any()):
            return
        W = self.worlds
        if phase_steps is not None:
            k0 = torch.as_tensor(phase_steps, dtype=torch.long).expand(W)
        elif self.cfg.random_start:
            k0 = self.playback.random_start(W, self.generator)
        else:
            k0 = torch.zeros(W, dtype=torch.long)
        self.k = torch.where(mask, k0, self.k)
        self.t = torch.where(mask, torch.zeros_like(self.t), self.t)
        if self._random_terrain:
            drawn = torch.randint(0, len(self.terrain), (W,), generator=self.generator)
            self.set_terrain_index(torch.where(mask, drawn, self.terrain_index))
        self._put_reference(mask, self.k)
        if self.randomizer is not None:
            self.randomizer.reset(mask)
            if self.randomizer.cfg.starts:
                self.q, self.qd = self.randomizer.perturb_start(mask, self.q, self.qd)
                self._kin = None
                self._lift_onto_ground(mask)  # moved off the reference's path: onto the ground again

    # ------------------------------------------------------------------------------------
    def kinematics(self) -> dict:
        if self._kin is None:
            self._kin = self.observer.kinematics(self.q, self.qd)
        return self._kin

    def observe(self) -> torch.Tensor:
        """(W, observation_size), differentiable in the state (training worlds with
        ``randomize.observation_noise``: plus noise in units of each observation's running
        standard deviation)"""
        k_next = self.k + self.cfg.frame_skip
        obs = self.observer(self.q, self.qd, self.strength, self.kinematics(), self.ref(k_next),
                            self.playback.phase_angle(self.k))
        if self._obs_stats is not None:
            self._obs_stats.update(obs.detach())
            std = torch.sqrt(self._obs_stats.var.to(obs.dtype) + self._obs_stats.eps)
            noise = torch.randn(obs.shape, generator=self.generator, dtype=obs.dtype)
            obs = obs + self.randomizer.cfg.observation_noise * std[None] * noise
        return obs

    def actions_to_control(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """action (W, action_size) in [-1, 1] (clipped) -> drive targets (W, nv), strengths (W, nj)"""
        a = action.to(self.dtype).clamp(-1.0, 1.0)
        ax, st = a[:, :self.n_axes], a[:, self.n_axes:]
        if self.cfg.residual:
            base = self.ref(self.k + self.cfg.target_lookahead)["q"][:, 7:][:, self.driven - 6]
            tg = torch.minimum(torch.maximum(base + self.cfg.residual_scale * ax, self.lo), self.hi)
            strength = (self.cfg.strength_base + st).clamp(0.0, 1.0)
        else:
            tg = self.lo + (ax + 1.0) * 0.5 * (self.hi - self.lo)
            strength = (st + 1.0) * 0.5
        target = torch.zeros(a.shape[0], self.art.dof_count, dtype=self.dtype)
        target = target.index_copy(1, self.driven, tg)
        return target, strength

    def set_scale(self, scale: torch.Tensor | None) -> None:
        """per-world factors (W, 4) of masses, ground stiffness, ground damping and friction"""
        if scale is not None:
            scale = torch.as_tensor(scale, dtype=self.dtype)
            if scale.shape != (self.worlds, 4) or not bool(torch.all(scale > 0)):
                raise ValueError(f"scale must be positive with shape ({self.worlds}, 4), got {tuple(scale.shape)}")
        self.scale = scale

    def _sim_terrain(self) -> torch.Tensor | None:
        return None if self.terrain is None else self.terrain_index

    def fell(self, q: torch.Tensor, fall_height_m: float, index: torch.Tensor | None = None,
             kin: dict | None = None) -> torch.Tensor:
        """(N,) bool: states q (N, nq) that have fallen: the root below ``fall_height_m`` above the
        ground under it, or a part that may not touch the ground on it; ``index`` (N,): their
        worlds' terrains (default: this environment's, N = W); ``kin``: q's kinematics if the
        caller has them"""
        kin = self.observer.kinematics(q, None) if kin is None else kin
        with torch.no_grad():
            h = q[:, 2] - (self.observer.ground(q[:, 0], q[:, 1], index) if self.terrain is not None else 0.0)
            return (h < fall_height_m) | self.observer.bad_contact(kin, index)

    def step(self, action: torch.Tensor, *, substates: bool = False, tau: torch.Tensor | None = None,
             effort: bool = False, metrics: bool = True) -> StepResult:
        """one decision of every world (differentiable when the action or the state needs grad).

        ``tau``: external generalized forces (a push), (W, nv) held over the decision, or with
        ``substates`` (frame_skip, W, nv) per physics step; ``effort``: with ``substates``,
        accumulate the drives' effort in ``sim`` (``sim.effort(W)``); ``metrics`` False: only
        advance the worlds (no loss, reward or termination; an evaluation measures afterwards)."""
        target, strength = self.actions_to_control(action)
        subs = None
        if substates:
            q, qd = self.q.detach(), self.qd.detach()
            subs = []
            with torch.no_grad():
                for i in range(self.cfg.frame_skip):
                    ti = None if tau is None else (tau[i] if tau.dim() == 3 else tau)
                    q, qd = self.sim.step_nograd(q, qd, target.detach(), strength.detach(), physics_steps=1,
                                                 tau=ti, scale=self.scale, effort=effort, terrain=self._sim_terrain())
                    subs.append(q)
        else:
            if tau is None and self.randomizer is not None:
                tau = self.randomizer.tau(self.q)
            q, qd = self.sim.step(self.q, self.qd, target, strength, tau=tau, scale=self.scale,
                                  terrain=self._sim_terrain())
        self.q, self.qd, self.strength = q, qd, strength
        self.k = self.k + self.cfg.frame_skip
        self.t = self.t + 1
        self._kin = None
        if not metrics:
            return StepResult(loss=None, terms={}, reward=None, pose_error=None, terminated=None, truncated=None,
                              substates=subs)
        kin = self.kinematics()
        ref = self.ref(self.k)
        loss, terms = self.imitation_loss(kin, ref, action, target, strength)
        with torch.no_grad():
            pe = pose_error_m(kin["body_pos"].detach(), ref["body_pos"])
            finite = torch.isfinite(q.detach()).all(1) & torch.isfinite(qd.detach()).all(1)
            dh = (q.detach()[:, 2] - ref["q"][:, 2]).abs()
            dxy = torch.linalg.vector_norm(q.detach()[:, :2] - ref["q"][:, :2], dim=-1)
            # non-finite: the state, or a loss that overflowed (an exploding but still finite state)
            finite = finite & torch.isfinite(loss.detach())
            causes = {"nonfinite": ~finite | ~torch.isfinite(pe), "pose_error": pe > self.cfg.reset_pose_error_m,
                      "root_height": dh > self.cfg.reset_root_height_m,
                      "root_offset": (dxy > self.cfg.reset_root_offset_m) & self.cfg.track_root_xy}
            if self.cfg.terminate_on_contact:
                causes["contact"] = self.observer.bad_contact({k: v.detach() for k, v in kin.items()})
            term = torch.zeros_like(causes["nonfinite"])
            for c in causes.values():
                term = term | c
            reward = torch.where(term, torch.full_like(pe, -1.0), self.deepmimic(kin, ref)[0])
            # a whole clip's episode also ends hold_seconds after its last frame
            trunc = ((self.t >= self.max_decisions) | self.playback.ended(self.k, self.hold_steps)) & ~term
        return StepResult(loss=loss, terms=terms, reward=reward, pose_error=pe, terminated=term, truncated=trunc,
                          causes=causes, substates=subs)

    # ------------------------------------------------------------------------------------
    def pose_states(self, kin: dict, ref: dict, q=None, qd=None) -> tuple[PoseState, PoseState]:
        m = self.mass
        q = self.q if q is None else q
        qd = self.qd if qd is None else qd

        def com(v):
            return (v * m[None, :, None]).sum(1) / m.sum()

        sim = PoseState(body_pos=kin["body_pos"], body_quat=kin["body_quat"], body_vel=kin["com_vel"],
                        body_angvel=kin["body_angvel"], q=q, qd=qd, com_pos=com(kin["com_pos"]),
                        com_vel=com(kin["com_vel"]))
        refs = PoseState(body_pos=ref["body_pos"], body_quat=ref["body_quat"], body_vel=ref["body_vel"],
                         body_angvel=ref["body_angvel"], q=ref["q"], qd=ref["qd"], com_pos=None,
                         com_vel=ref["com_vel"])
        return sim, refs

    def deepmimic(self, kin: dict, ref: dict, q=None, qd=None):
        """DeepMimic's reward (W,) and its terms, without gradient"""
        with torch.no_grad():
            kin = {k: v.detach() for k, v in kin.items()}
            q = (self.q if q is None else q).detach()
            qd = (self.qd if qd is None else qd).detach()
            sim, refs = self.pose_states(kin, ref, q, qd)
            return deepmimic_reward(sim, refs, self.skeleton, self.deepmimic_cfg)

    def drive_effort(self, target: torch.Tensor, strength: torch.Tensor) -> torch.Tensor:
        """(W,) mean over driven joints of (|tau_j| / limit_j)^2, tau the drive law's torque at the
        current state (before its smooth limit), differentiable"""
        d = self.driven
        q = self.q[:, 7:][:, d - 6]
        qd = self.qd[:, d]
        t = self._kp * (target[:, d] - q) - self._kd * qd
        n2 = torch.zeros(q.shape[0], self.art.joint_count, dtype=t.dtype).index_add(1, self._dof_joint, t * t)
        return (n2 / self._lim2).mean(-1)

    def imitation_loss(self, kin: dict, ref: dict, action: torch.Tensor, target: torch.Tensor | None = None,
                       strength: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
        """the differentiable loss (W,) of LossConfig and its terms (detached)"""
        c = self.loss_cfg
        bp, rp = kin["body_pos"], ref["body_pos"]
        rel = (bp[:, 1:] - bp[:, :1]) - (rp[:, 1:] - rp[:, :1])
        pos = torch.sqrt((rel * rel).sum(-1) + 1e-6).mean(1)
        dot = (kin["body_quat"] * ref["body_quat"]).sum(-1)
        rot = (1.0 - dot * dot).mean(1)
        dv = kin["com_vel"] - ref["body_vel"]
        vel = (dv * dv).sum(-1).mean(1)
        dz = bp[:, 0, 2] - rp[:, 0, 2]
        root_h = torch.sqrt(dz * dz + 1e-6)
        drv = self.qd[:, 0:3] - ref["qd"][:, 0:3]
        root_vel = (drv * drv).sum(-1)
        dxy = bp[:, 0, :2] - rp[:, 0, :2]
        root_xy = torch.sqrt((dxy * dxy).sum(-1) + 1e-4)
        act = (action * action).mean(-1)
        w_xy = c.root_xy if self.cfg.track_root_xy else 0.0
        loss = (c.pos * pos + c.rot * rot + c.vel * vel + c.root_height * root_h + c.root_vel * root_vel
                + w_xy * root_xy + c.action * act)
        terms = {"pos": pos, "rot": rot, "vel": vel, "root_height": root_h, "root_vel": root_vel,
                 "root_xy": root_xy, "action": act}
        if c.effort > 0 and target is not None:
            eff = self.drive_effort(target, strength)
            loss = loss + c.effort * eff
            terms["effort"] = eff
        return loss, {k: v.detach() for k, v in terms.items()}
