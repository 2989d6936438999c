"""What the rewards read: the simulator's per-step state, the character's static layout,
and the task inputs.

World frame Z-up, X forward, Y left; SI units; quaternions (x, y, z, w).  Every batched
tensor has a leading batch dimension B.  The local joint rotation of body ``b`` is
``conj(body_quat[parent[b]]) * body_quat[b]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from torch import Tensor


class RewardInputError(ValueError):
    """A reward was called without an input it needs, or with a badly shaped one."""


@dataclass(frozen=True)
class PoseState:
    """One step of a batch of simulated (or reference) characters."""

    body_pos: Tensor
    """body frame origins in the world [m], shape (B, nb, 3)"""
    body_quat: Tensor
    """body orientations in the world (x, y, z, w), shape (B, nb, 4)"""
    body_vel: Tensor | None = None
    """linear velocity of each body's centre of mass in the world [m/s], shape (B, nb, 3)"""
    body_angvel: Tensor | None = None
    """angular velocity of each body in the world [rad/s], shape (B, nb, 3)"""
    q: Tensor | None = None
    """generalized coordinates: root position [m], root quaternion (x, y, z, w), hinge angles
    [rad], shape (B, nq)"""
    qd: Tensor | None = None
    """generalized velocities: root linear velocity in the world [m/s], root angular velocity
    in the root's body frame [rad/s], hinge rates [rad/s], shape (B, nv)"""
    com_pos: Tensor | None = None
    """centre of mass of the whole character [m], shape (B, 3)"""
    com_vel: Tensor | None = None
    """velocity of the centre of mass [m/s], shape (B, 3)"""

    @property
    def batch_size(self) -> int:
        return int(self.body_pos.shape[0])

    @property
    def body_count(self) -> int:
        return int(self.body_pos.shape[1])

    def need(self, name: str, who: str) -> Tensor:
        """The field ``name``, or a :class:`RewardInputError` saying ``who`` needs it."""
        v = getattr(self, name)
        if v is None:
            raise RewardInputError(f"{who}: needs PoseState.{name}, which is None")
        return v

    def __post_init__(self):
        if self.body_pos.dim() != 3 or self.body_pos.shape[-1] != 3:
            raise RewardInputError(f"PoseState.body_pos: expected (B, nb, 3), got {tuple(self.body_pos.shape)}")
        b, nb = self.body_pos.shape[:2]
        expect = {
            "body_quat": (b, nb, 4), "body_vel": (b, nb, 3), "body_angvel": (b, nb, 3),
            "com_pos": (b, 3), "com_vel": (b, 3),
        }
        for name, shape in expect.items():
            v = getattr(self, name)
            if v is not None and tuple(v.shape) != shape:
                raise RewardInputError(f"PoseState.{name}: expected shape {shape}, got {tuple(v.shape)}")
        for name, minimum in (("q", 7), ("qd", 6)):
            v = getattr(self, name)
            if v is not None and (v.dim() != 2 or v.shape[0] != b or v.shape[1] < minimum):
                raise RewardInputError(
                    f"PoseState.{name}: expected (B={b}, >= {minimum}), got {tuple(v.shape)}")

    def root_lin_vel(self, root: int = 0) -> Tensor:
        """World linear velocity of the root joint [m/s], (B, 3): ``qd[:, 0:3]`` when given,
        else the root body's COM velocity."""
        if self.qd is not None:
            return self.qd[:, 0:3]
        return self.need("body_vel", "root velocity")[:, root]

    def root_ang_vel(self, root: int = 0) -> Tensor:
        """World angular velocity of the root [rad/s], (B, 3): ``body_angvel[:, root]`` when
        given, else ``qd[:, 3:6]`` rotated from the root's frame into the world."""
        if self.body_angvel is not None:
            return self.body_angvel[:, root]
        if self.qd is not None:
            from .quat import quat_rotate

            return quat_rotate(self.body_quat[:, root], self.qd[:, 3:6])
        raise RewardInputError("root angular velocity: needs PoseState.body_angvel or PoseState.qd")


def _index(name: str, value, nb: int | None = None) -> int | None:
    if value is None:
        return None
    i = int(value)
    if nb is not None and not (0 <= i < nb):
        raise RewardInputError(f"Skeleton.{name}: body index {i} out of range 0..{nb - 1}")
    return i


@dataclass(frozen=True)
class Skeleton:
    """The static layout the rewards need: tree, masses and the bodies with a role."""

    body_parent: tuple[int, ...]
    """parent index per body, -1 for the root, shape (nb,)"""
    body_mass: tuple[float, ...] | None = None
    """[kg], shape (nb,)"""
    root: int = 0
    end_effectors: tuple[int, ...] = ()
    """bodies whose positions DeepMimic's end-effector term compares (hands and feet)"""
    head: int | None = None
    hand_l: int | None = None
    hand_r: int | None = None
    foot_l: int | None = None
    foot_r: int | None = None
    joint_body: tuple[int, ...] | None = None
    """child body of each driven joint, in the order of the joint torques given to the
    energy prior; None: every body but the root"""
    body_names: tuple[str, ...] = ()

    def __post_init__(self):
        nb = len(self.body_parent)
        object.__setattr__(self, "body_parent", tuple(int(p) for p in self.body_parent))
        roots = [i for i, p in enumerate(self.body_parent) if p < 0]
        if roots != [self.root]:
            raise RewardInputError(f"Skeleton.body_parent: expected exactly body {self.root} as root (-1), got roots {roots}")
        for i, p in enumerate(self.body_parent):
            if p >= nb:
                raise RewardInputError(f"Skeleton.body_parent[{i}]: {p} out of range")
        if self.body_mass is not None:
            object.__setattr__(self, "body_mass", tuple(float(m) for m in self.body_mass))
            if len(self.body_mass) != nb:
                raise RewardInputError(f"Skeleton.body_mass: {len(self.body_mass)} masses for {nb} bodies")
        object.__setattr__(self, "end_effectors", tuple(_index("end_effectors", e, nb) for e in self.end_effectors))
        for name in ("head", "hand_l", "hand_r", "foot_l", "foot_r"):
            object.__setattr__(self, name, _index(name, getattr(self, name), nb))
        if self.joint_body is not None:
            object.__setattr__(self, "joint_body", tuple(_index("joint_body", j, nb) for j in self.joint_body))
        object.__setattr__(self, "body_names", tuple(self.body_names))

    @property
    def body_count(self) -> int:
        return len(self.body_parent)

    def need(self, name: str, who: str) -> int:
        v = getattr(self, name)
        if v is None:
            raise RewardInputError(f"{who}: needs Skeleton.{name} (a body index), which is None")
        return v

    def driven_bodies(self) -> tuple[int, ...]:
        if self.joint_body is not None:
            return self.joint_body
        return tuple(i for i in range(self.body_count) if i != self.root)

    @classmethod
    def from_articulation(cls, art, *, head="auto", hand_l="auto", hand_r="auto",
                          foot_l="auto", foot_r="auto", end_effectors="auto") -> "Skeleton":
        """From a compiled :class:`diffwalk.character.Articulation` (anything with
        ``body_names``, ``body_parent``, ``body_mass``, ``joint_body``), naming the role
        bodies; ``auto``: the character's own (``Articulation.role_bodies``: by name, else from
        its rest pose), None: left unset. ``end_effectors``: auto is the hands and feet."""
        names = tuple(art.body_names)
        auto = {k: k for k in ("head", "hand_l", "hand_r", "foot_l", "foot_r")}  # the built-ins' names
        if "auto" in (head, hand_l, hand_r, foot_l, foot_r, end_effectors) and hasattr(art, "role_bodies"):
            auto = {k: names[v] for k, v in art.role_bodies().items()}
        head, hand_l, hand_r, foot_l, foot_r = (auto.get(k) if v == "auto" else v for k, v in (
            ("head", head), ("hand_l", hand_l), ("hand_r", hand_r), ("foot_l", foot_l), ("foot_r", foot_r)))
        if end_effectors == "auto":
            end_effectors = tuple(n for n in (hand_l, hand_r, foot_l, foot_r) if n is not None)

        def idx(n):
            if n is None:
                return None
            if n not in names:
                raise RewardInputError(f"Skeleton.from_articulation: no body {n!r}; bodies are {', '.join(names)}")
            return names.index(n)

        return cls(
            body_parent=tuple(int(p) for p in np.asarray(art.body_parent)),
            body_mass=tuple(float(m) for m in np.asarray(art.body_mass)),
            root=0,
            end_effectors=tuple(idx(n) for n in end_effectors),
            head=idx(head), hand_l=idx(hand_l), hand_r=idx(hand_r),
            foot_l=idx(foot_l), foot_r=idx(foot_r),
            joint_body=tuple(int(j) for j in np.asarray(art.joint_body)),
            body_names=names,
        )


@dataclass(frozen=True)
class RewardInputs:
    """Everything a registered reward may read.  Fields a reward does not use may be None;
    a reward missing a field it needs raises :class:`RewardInputError` naming it."""

    sim: PoseState
    """the simulated characters"""
    skeleton: Skeleton
    ref: PoseState | None = None
    """the reference (mocap) state at the same time, for imitation rewards"""
    goal_dir: Tensor | None = None
    """unit horizontal walking direction (the demo's orientation cube forward), (B, 3)"""
    target_speed: Tensor | None = None
    """goal walking speed [m/s], (B,)"""
    look_dir: Tensor | None = None
    """unit horizontal look direction, (B, 3); None: from goal_dir and LookConfig.mode"""
    target_pos: Tensor | None = None
    """position of the walk target [m], (B, 3)"""
    joint_torque: Tensor | None = None
    """torque of each driven joint on its child body in the world [N m], (B, nj, 3), in the
    order of Skeleton.driven_bodies()"""
    joint_angvel: Tensor | None = None
    """angular velocity the joint power uses [rad/s], (B, nj, 3); None: the world angular
    velocity of each driven joint's child body (the thesis' ``rb.angularVelocity``)"""
    time_since_switch: Tensor | None = None
    """time since the leading foot last changed [s], (B,) (see FootSwitchTracker)"""
    left_leading: Tensor | None = None
    """bool (B,): the left foot is the leading one; None: the foot closer to the target"""

    def need(self, name: str, who: str):
        v = getattr(self, name)
        if v is None:
            raise RewardInputError(f"{who}: needs RewardInputs.{name}, which is None")
        return v

