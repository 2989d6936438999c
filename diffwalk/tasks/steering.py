"""The steering environment: W worlds of one character following live commands.

It is the imitation environment (:class:`diffwalk.envs.imitation.ImitationEnv`: the same
simulator, actions, losses, rewards, terminations, demonstration replay and randomisation)
with the clip replaced by a *commanded reference* (:mod:`diffwalk.tasks.reference`): per world
a kinematic motion that the command makes -- a path at the commanded velocity and facing, the
pose from the gait library -- and the command itself observed by the policy. So one
controller learns every command and the switches between them, by gradients through the
simulator (the imitation loss towards the commanded reference, times ``style.weight``, minus
the problem's registered rewards) or by PPO (DeepMimic's reward towards it, times
``style.weight``, plus the registered rewards).

The observation is the imitation observation (the reference's next pose and phase included)
followed by the command in the character's heading frame (6): the commanded velocity (2),
cos and sin of the commanded facing relative to the character's heading (2), the stand flag,
the commanded speed.

``auto_commands`` (training): commands are sampled at every episode start, switch at random
times and targets respawn when reached; off (evaluation, ``diffwalk play``): the caller sets
them (``commands.set``).
"""

from __future__ import annotations

import dataclasses

import torch

from ..envs.imitation import ImitationEnv, StepResult
from ..learn.policy import RunningNorm
from ..rewards import RewardInputs, compute_reward
from ..rewards.gait import FootSwitchTracker, leading_foot
from ..rewards.quat import heading_frame, quat_rotate, rotate_z_inv
from .commands import CommandSampler
from .reference import CommandedReference, heading_of

COMMAND_FEATURES = 6


class SteeringEnv(ImitationEnv):
    def __init__(self, art, tables, problem, *, worlds: int = 1, seed: int = 0, randomize=None,
                 sim_threads: int | None = None, auto_commands: bool = True):
        # no clip: no contacts of one to allow (the problem refuses the key; its default is on)
        env_cfg = dataclasses.replace(problem.env.for_character(art), contacts_from_clip=False)
        dtype = torch.float64 if env_cfg.dtype == "float64" else torch.float32
        st = problem.style
        self.problem = problem
        self.tables = tables
        self.cref = CommandedReference.for_style(art, tables, worlds, env_cfg.physics_hz, st, dtype=dtype)
        self.commands = CommandSampler(problem.commands, self.cref, worlds, env_cfg.decision_seconds, seed, dtype)
        self.auto_commands = bool(auto_commands)
        self.style_weight = float(st.weight)
        self.follow_seconds = float(st.follow_seconds)
        self.reward_cfg = problem.reward_config()
        self.foot = FootSwitchTracker(worlds, dtype=dtype)
        super().__init__(art, self.cref, env_cfg, problem.loss, worlds=worlds, seed=seed, randomize=randomize,
                         sim_threads=sim_threads)
        if self._obs_stats is not None:
            self._obs_stats = RunningNorm(self.observation_size)
        self._head = self.skeleton.head
        self._feet = (self.skeleton.foot_l, self.skeleton.foot_r)

    # ------------------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self.observer.size + COMMAND_FEATURES

    def state_dict(self) -> dict:
        d = super().state_dict()
        d["cref"] = self.cref.state_dict()
        d["commands"] = self.commands.state_dict()
        d["foot"] = {"time": self.foot.time.clone(), "left": self.foot.left_leading.clone()}
        return d

    def load_state_dict(self, d: dict) -> None:
        super().load_state_dict(d)
        self.cref.load_state_dict(d["cref"])
        self.commands.load_state_dict(d["commands"])
        self.foot.time, self.foot.left_leading = d["foot"]["time"].clone(), d["foot"]["left"].clone()

    def reset(self, mask: torch.Tensor, phase_steps=None) -> None:
        """new episodes in the masked worlds: new commands (``auto_commands``), the reference
        started at the origin at a random phase (0 with ``random_start`` off, or ``phase_steps``
        / the longest gait's frames), the character on it"""
        if not bool(mask.any()):
            return
        W = self.worlds
        self.t = torch.where(mask, torch.zeros_like(self.t), self.t)
        origin = torch.where(mask[:, None], torch.zeros(W, 2, dtype=self.dtype), self.cref.xy)
        if self.auto_commands:
            self.commands.sample(mask, origin)
        self.commands.write(origin)
        if phase_steps is not None:
            ph = (torch.as_tensor(phase_steps, dtype=self.dtype) / self.cref.frames).expand(W) % 1.0
        elif self.cfg.random_start:
            ph = torch.rand(W, generator=self.generator, dtype=torch.float64).to(self.dtype)
        else:
            ph = torch.zeros(W, dtype=self.dtype)
        self.cref.reset(mask, self.k, origin, ph)
        self.foot.reset(mask)
        if self._random_terrain:  # randomised training worlds: a terrain variant per episode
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
    def command_features(self) -> torch.Tensor:
        kin = self.kinematics()
        c, s = heading_frame(kin["body_quat"][:, 0], (1.0, 0.0, 0.0))
        v = self.cref.target_world_velocity()
        v3 = torch.cat([v, torch.zeros(self.worlds, 1, dtype=v.dtype)], -1)
        vh = rotate_z_inv(c.detach(), s.detach(), v3)[:, :2]
        yaw = torch.atan2(s, c).detach()
        rel = self.cref.cmd_facing - yaw
        stand = self.cref.cmd_stand.to(self.dtype)
        speed = torch.linalg.vector_norm(v, dim=-1)
        return torch.cat([vh, torch.cos(rel)[:, None], torch.sin(rel)[:, None], stand[:, None], speed[:, None]], -1)

    def observe(self) -> torch.Tensor:
        k_next = self.k + self.cfg.frame_skip
        obs = self.observer(self.q, self.qd, self.strength, self.kinematics(), self.ref(k_next), self.cref.phase)
        obs = torch.cat([obs, self.command_features()], -1)
        if self._obs_stats is not None:
            self._obs_stats.update(obs.detach())
            std = torch.sqrt(self._obs_stats.var.to(obs.dtype) + self._obs_stats.eps)
            noise = torch.randn(obs.shape, generator=self.generator, dtype=obs.dtype)
            obs = obs + self.randomizer.cfg.observation_noise * std[None] * noise
        return obs

    # ------------------------------------------------------------------------------------
    def task_inputs(self, kin: dict, ref: dict) -> RewardInputs:
        """what the registered rewards read, for the current state and command"""
        sim, refs = self.pose_states(kin, ref)
        origin = self.cref.xy
        travel = self.commands.travel_direction(origin)
        z = torch.zeros_like(travel)
        goal = torch.stack([torch.cos(travel), torch.sin(travel), z], -1)
        look = torch.stack([torch.cos(self.cref.cmd_facing), torch.sin(self.cref.cmd_facing), z], -1)
        speed = torch.where(self.cref.cmd_stand, torch.zeros_like(self.commands.speed), self.commands.speed)
        tgt = torch.cat([self.commands.target, torch.zeros(self.worlds, 1, dtype=self.dtype)], -1)
        return RewardInputs(sim=sim, skeleton=self.skeleton, ref=refs, goal_dir=goal, target_speed=speed,
                            look_dir=look, target_pos=tgt, time_since_switch=self.foot.time,
                            left_leading=self.foot.left_leading)

    def task_errors(self, kin: dict) -> dict:
        """(W,) detached: velocity error [m/s] (root, horizontal), facing error [rad] of the root,
        look error [rad] of the head's flattened forward, against the command"""
        with torch.no_grad():
            v = self.qd.detach()[:, :2]
            ev = torch.linalg.vector_norm(v - self.cref.target_world_velocity(), dim=-1)
            yaw = heading_of(kin["body_quat"][:, 0].detach())
            eh = torch.atan2(torch.sin(yaw - self.cref.cmd_facing), torch.cos(yaw - self.cref.cmd_facing)).abs()
            el = torch.zeros_like(eh)
            if self._head is not None:
                f = quat_rotate(kin["body_quat"][:, self._head].detach(),
                                torch.tensor([1.0, 0.0, 0.0], dtype=self.dtype).expand(self.worlds, 3))
                hy = torch.atan2(f[:, 1], f[:, 0])
                el = torch.atan2(torch.sin(hy - self.cref.cmd_facing), torch.cos(hy - self.cref.cmd_facing)).abs()
            return {"velocity_error": ev, "facing_error": eh, "look_error": el}

    def joint_drive(self, target: torch.Tensor, strength: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """per driven joint (W, nj, 3): the drive law's torques of its axes at the current state
        (limited smoothly to the joint's torque limit times its strength) and the axes' rates, so
        that their dot product is the joint's mechanical power (the energy prior's input)"""
        d = self.driven
        q = self.q[:, 7:][:, d - 6]
        qd = self.qd[:, d]
        t = self._kp * (target[:, d] - q) - self._kd * qd
        lim = torch.sqrt(self._lim2)[self._dof_joint] * strength[:, self._dof_joint].clamp_min(1e-6)
        t = lim * torch.tanh(t / lim)
        W, nj = q.shape[0], self.art.joint_count
        slot = self._axis_slot
        tau = torch.zeros(W, nj * 3, dtype=t.dtype).index_add(1, slot, t).reshape(W, nj, 3)
        om = torch.zeros(W, nj * 3, dtype=t.dtype).index_add(1, slot, qd).reshape(W, nj, 3)
        return tau, om

    @property
    def _axis_slot(self) -> torch.Tensor:
        """index joint * 3 + (the axis' place in its joint) of every driven axis"""
        if not hasattr(self, "_slot"):
            seen: dict[int, int] = {}
            slot = []
            for j in self._dof_joint.tolist():
                slot.append(3 * j + seen.get(j, 0))
                seen[j] = seen.get(j, 0) + 1
            self._slot = torch.tensor(slot, dtype=torch.long)
        return self._slot

    def step(self, action: torch.Tensor, **kw) -> StepResult:
        control = self.actions_to_control(action) if self.reward_cfg is not None else None
        r = super().step(action, **kw)
        self.cref.commit(self.k)
        if self.follow_seconds > 0:
            a = min(1.0, self.cfg.decision_seconds / self.follow_seconds)
            root = self.cref.at(self.k)["q"][:, :2]  # (the path plus the gait's sway)
            self.cref.shift(a * (self.q.detach()[:, :2].to(self.dtype) - root))
        if r.loss is not None:
            kin = self.kinematics()
            if self._feet[0] is not None and self._feet[1] is not None:
                bp = kin["body_pos"].detach()
                tgt = torch.cat([self.commands.target, torch.zeros(self.worlds, 1, dtype=self.dtype)], -1)
                left = leading_foot(bp[:, self._feet[0]], bp[:, self._feet[1]], tgt, self.foot.left_leading)
                self.foot.update(self.cfg.decision_seconds, left)
            loss = self.style_weight * r.loss
            reward = self.style_weight * r.reward.clamp_min(0.0)
            terms = dict(r.terms)
            if self.reward_cfg is not None:
                inputs = self.task_inputs(kin, self.ref(self.k))
                tau, om = self.joint_drive(*control)
                inputs = dataclasses.replace(inputs, joint_torque=tau, joint_angvel=om)
                task_r, tterms = compute_reward(inputs, self.reward_cfg)
                loss = loss - task_r
                reward = reward + task_r.detach()
                for k_, v_ in tterms.items():
                    if v_.dim() == 1:
                        terms[f"reward/{k_}"] = v_.detach()
            reward = torch.where(r.terminated, torch.full_like(reward, -1.0), reward)
            terms.update(self.task_errors(kin))
            r = StepResult(loss=loss, terms=terms, reward=reward, pose_error=r.pose_error, terminated=r.terminated,
                           truncated=r.truncated, causes=r.causes, substates=r.substates)
        if self.auto_commands:
            self.commands.update(self.cref.xy)
        else:
            self.commands.write(self.cref.xy)
        return r


__all__ = ["SteeringEnv", "COMMAND_FEATURES"]
