"""diffwalk.rewards against hand-computed values, the thesis' breakpoints, and gradcheck."""

from __future__ import annotations

import math

import pytest
import torch

from diffwalk.rewards import (
    REWARDS,
    ArmSwingConfig,
    ConfigError,
    DeepMimicConfig,
    EnergyConfig,
    FootSwitchConfig,
    FootSwitchTracker,
    GaitPriorConfig,
    HeadTiltConfig,
    LookConfig,
    PoseState,
    RewardConfig,
    RewardInputError,
    RewardInputs,
    Skeleton,
    VelocityConfig,
    WalkerDemoConfig,
    arm_swing_reward,
    arm_swing_sum,
    compute_reward,
    deepmimic_reward,
    energy_reward,
    foot_switch_reward,
    foot_switch_step,
    gait_prior,
    get_reward,
    head_tilt_penalty,
    joint_power,
    leading_foot,
    look_direction,
    look_reward,
    pose_error_m,
    thesis_pose_reward,
    velocity_matching_reward,
    walker_demo_reward,
)
from diffwalk.rewards.quat import quat_from_axis_angle, quat_mul, quat_rotate

D = torch.float64

# A small tree: hips(0) - spine(1) - head(2), hand_l(3), hand_r(4) on the spine; feet(5, 6)
# on the hips.  Hands and feet are leaves and end effectors.
PARENT = (-1, 0, 1, 1, 1, 0, 0)
NB = len(PARENT)
SKEL = Skeleton(body_parent=PARENT, body_mass=(15, 10, 6, 2, 2, 5, 5), root=0,
                end_effectors=(3, 4, 5, 6), head=2, hand_l=3, hand_r=4, foot_l=5, foot_r=6,
                body_names=("hips", "spine", "head", "hand_l", "hand_r", "foot_l", "foot_r"))
REST_POS = torch.tensor([[0, 0, 1.0], [0, 0, 1.2], [0, 0, 1.6], [0, 0.2, 1.0],
                         [0, -0.2, 1.0], [0, 0.1, 0.05], [0, -0.1, 0.05]], dtype=D)

EZ = torch.tensor([0.0, 0.0, 1.0], dtype=D)
EY = torch.tensor([0.0, 1.0, 0.0], dtype=D)
EX = torch.tensor([1.0, 0.0, 0.0], dtype=D)


def t(*v, dtype=D):
    return torch.tensor(v, dtype=dtype)


def qaa(axis, angle, dtype=D):
    return quat_from_axis_angle(axis.to(dtype), torch.tensor(angle, dtype=dtype))


def identity_state(batch=1, dtype=D) -> PoseState:
    quat = torch.zeros(batch, NB, 4, dtype=dtype)
    quat[..., 3] = 1.0
    return PoseState(
        body_pos=REST_POS.to(dtype).expand(batch, NB, 3).clone(),
        body_quat=quat,
        body_vel=torch.zeros(batch, NB, 3, dtype=dtype),
        body_angvel=torch.zeros(batch, NB, 3, dtype=dtype),
        q=torch.zeros(batch, 7 + 10, dtype=dtype),
        qd=torch.zeros(batch, 6 + 10, dtype=dtype),
        com_pos=torch.zeros(batch, 3, dtype=dtype),
        com_vel=torch.zeros(batch, 3, dtype=dtype),
    )


def with_(state: PoseState, **changes) -> PoseState:
    d = {k: getattr(state, k) for k in ("body_pos", "body_quat", "body_vel", "body_angvel", "q", "qd", "com_pos", "com_vel")}
    d.update(changes)
    return PoseState(**d)


def random_state(gen, batch=2, dtype=D, requires_grad=False) -> PoseState:
    def r(*shape, scale=1.0):
        x = (torch.randn(*shape, generator=gen, dtype=dtype) * scale)
        return x.requires_grad_(requires_grad)

    quat = torch.randn(batch, NB, 4, generator=gen, dtype=dtype)
    quat = quat / quat.norm(dim=-1, keepdim=True)
    quat = torch.where(quat[..., 3:] < 0, -quat, quat).requires_grad_(requires_grad)
    return PoseState(body_pos=r(batch, NB, 3), body_quat=quat, body_vel=r(batch, NB, 3),
                     body_angvel=r(batch, NB, 3), q=None, qd=r(batch, 16),
                     com_pos=r(batch, 3), com_vel=r(batch, 3))


def close(a, b, tol=1e-12):
    return torch.allclose(torch.as_tensor(a, dtype=D), torch.as_tensor(b, dtype=D), atol=tol, rtol=0)


# --------------------------------------------------------------------------------------
# velocity matching
# --------------------------------------------------------------------------------------


def test_velocity_floor_at_target_speed_zero():
    speed = t(0.0, 0.0, 0.0, 0.0, 0.0)
    avg = torch.stack([t(0.0, 0, 0), t(0.05, 0, 0), t(0, 0.1, 0), t(0.3, 0, 0), t(0, 0.03, 0.04)])
    r, terms = velocity_matching_reward(avg, torch.zeros_like(avg), speed, VelocityConfig())
    assert close(r, [1.0, 0.5625, 0.0, 0.0, 0.5625])  # (1 - (0.05/0.1)^2)^2 = 0.5625
    assert close(terms["tolerance"], [0.1] * 5)


def test_velocity_tolerance_follows_target_speed():
    goal_dir = t(1.0, 0, 0).expand(3, 3)
    speed = t(2.0, 2.0, 0.05)
    goal = goal_dir * speed[:, None]
    avg = goal + torch.stack([t(1.0, 0, 0), t(0, 0, 0), t(0.05, 0, 0)])
    r, _ = velocity_matching_reward(avg, goal, speed)
    # u=2, d=1 -> (1 - 1/4)^2; exact match -> 1; target 0.05 below the floor -> u = 0.1
    assert close(r, [0.5625, 1.0, 0.5625])
    r2, _ = velocity_matching_reward(avg, goal, speed, VelocityConfig(floor=0.5))
    assert close(r2[2], (1 - (0.05 / 0.5) ** 2) ** 2)


# --------------------------------------------------------------------------------------
# look direction and head tilt
# --------------------------------------------------------------------------------------


def test_look_reward_facing_perpendicular_opposite():
    head = torch.stack([qaa(EZ, 0.0)] * 3)
    look = torch.stack([t(1.0, 0, 0), t(0, 1.0, 0), t(-1.0, 0, 0)])
    r, _ = look_reward(head, look, LookConfig())
    assert close(r, [1.0, 0.5, 0.0])
    # turning the head about z is the same as turning the look direction
    r_turned, _ = look_reward(qaa(EZ, math.pi / 2)[None], t(0, 1.0, 0)[None])
    assert close(r_turned, [1.0])


def test_look_reward_tilted_head_is_flattened_not_renormalised():
    pitch = math.radians(45)
    head = torch.stack([qaa(EZ, 0.0), qaa(EY, pitch), qaa(EY, math.pi / 2)])  # +y pitch looks down
    fwd = quat_rotate(head, EX.expand(3, 3))
    assert fwd[1, 2] < 0 and fwd[2, 2] < -0.999
    look = EX.expand(3, 3)
    r, terms = look_reward(head, look)
    assert close(r[1], (math.cos(pitch) + 1) / 2)
    assert r[1] < r[0]
    assert close(r[2], 0.5, 1e-12)  # straight down: the loophole, 0.5 whatever the target
    assert close(terms["head_forward_flat_norm"], [1.0, math.cos(pitch), 0.0])


def test_head_tilt_penalty():
    head = torch.stack([qaa(EZ, 1.0), qaa(EY, math.radians(45)), qaa(EY, math.pi / 2), qaa(EY, -math.radians(30))])
    p, terms = head_tilt_penalty(head, HeadTiltConfig(scale=1.0))
    assert close(p, [0.0, -0.5, -1.0, -0.25])
    p2, _ = head_tilt_penalty(head, HeadTiltConfig(scale=0.2))
    assert close(p2, 0.2 * p)


def test_look_direction_modes():
    g = t(1.0, 0, 0)[None]
    assert close(look_direction(g, "forward"), [[1, 0, 0]])
    assert close(look_direction(g, "left"), [[0, 1, 0]])
    assert close(look_direction(g, "right"), [[0, -1, 0]])
    assert close(look_direction(g, "back"), [[-1, 0, 0]])
    with pytest.raises(ConfigError, match="forward, left, right, back"):
        LookConfig(mode="sideways")


def test_walker_demo_is_product_plus_optional_tilt():
    avg = t(0.5, 0, 0)[None]
    goal_dir = t(1.0, 0, 0)[None]
    speed = t(1.0)
    head = qaa(EY, math.radians(45))[None]
    r, terms = walker_demo_reward(avg, goal_dir, speed, head)
    r_v = (1 - 0.5 ** 2) ** 2
    r_look = (math.cos(math.radians(45)) + 1) / 2
    assert close(r, [r_v * r_look])
    assert close(terms["velocity"], [r_v]) and close(terms["look"], [r_look])
    cfg = WalkerDemoConfig.from_dict({"head_tilt": {"scale": 1.0}})
    r2, _ = walker_demo_reward(avg, goal_dir, speed, head, cfg=cfg)
    assert close(r2, [r_v * r_look - 0.5])
    # sidestep left: walk along +x, look along +y
    r3, t3 = walker_demo_reward(avg, goal_dir, speed, qaa(EZ, math.pi / 2)[None],
                                cfg=WalkerDemoConfig.from_dict({"look": {"mode": "left"}}))
    assert close(t3["look"], [1.0])


# --------------------------------------------------------------------------------------
# gait priors
# --------------------------------------------------------------------------------------


def test_foot_switch_breakpoints():
    times = t(0.0, 1.0, 1.2, 2.2, 3.2, 5.2, 8.0)
    r, _ = foot_switch_reward(times, FootSwitchConfig())
    assert close(r, [0, 0, 0, -0.25, -0.5, -1.0, -1.0], 1e-12)


def test_energy_breakpoints_and_power():
    power = t(0.0, 100.0, 150.0, 1650.0, 3150.0, 5000.0)
    r, _ = energy_reward(power, EnergyConfig())
    assert close(r, [0, 0, 0, -0.5, -1.0, -1.0], 1e-12)
    tau = torch.tensor([[[10.0, 0, 0], [0, 2.0, 0], [1.0, 1.0, 0]]], dtype=D)
    omega = torch.tensor([[[3.0, 5, 0], [0, -4.0, 7], [2.0, -2.0, 9]]], dtype=D)
    assert close(joint_power(tau, omega), [30.0 + 8.0 + 0.0])  # |30| + |-8| + |2-2|


def test_arm_swing_breakpoints_and_sum():
    s = t(-3.0, -1.0, 0.0, 0.5, 1.0, 2.0)
    r, _ = arm_swing_reward(s, ArmSwingConfig())
    assert close(r, [-1.0, -1.0, -0.5, -0.25, 0.0, 0.0], 1e-12)
    target = t(10.0, 0, 0).expand(2, 3)
    root = torch.zeros(2, 3, dtype=D)
    hand_l = t(-0.5, 0.2, 0).expand(2, 3)
    hand_r = t(0.5, -0.2, 0).expand(2, 3)
    left_leading = torch.tensor([True, False])
    s = arm_swing_sum(root, hand_l, hand_r, target, left_leading)
    d_l, d_r, d_root = (hand_l[0] - target[0]).norm(), (hand_r[0] - target[0]).norm(), 10.0
    assert close(s[0], (d_root - d_r) + (d_l - d_root))  # left foot leads, right hand ahead: good
    assert close(s[1], -s[0])
    r, _ = arm_swing_reward(s)
    assert close(r, [min(0.0, s[0].item() / 2 - 0.5), max(-1.0, s[1].item() / 2 - 0.5)])


def test_gait_prior_is_min_of_enabled():
    r_fs, r_e, r_arm = t(-0.2, 0.0), t(-0.5, -0.1), t(-0.1, -0.3)
    assert close(gait_prior(r_fs, r_e, r_arm, GaitPriorConfig()), [-0.5, -0.3])
    cfg = GaitPriorConfig(energy=False)
    assert close(gait_prior(r_fs, None, r_arm, cfg), [-0.2, -0.3])
    with pytest.raises(RewardInputError, match="r_e"):
        gait_prior(r_fs, None, r_arm, GaitPriorConfig())
    with pytest.raises(ConfigError, match="at least one"):
        GaitPriorConfig(foot_switch=False, energy=False, arm_swing=False)


def test_foot_switch_tracker_and_leading_foot():
    target = t(5.0, 0, 0).expand(2, 3)
    fl = torch.stack([t(0.3, 0.1, 0), t(0.0, 0.1, 0)])
    fr = torch.stack([t(0.0, -0.1, 0), t(0.0, -0.1, 0)])  # env 1: a tie
    left = leading_foot(fl, fr, target)
    assert left.tolist() == [True, False]  # tie with no history: right (thesis' initial)
    assert leading_foot(fl, fr, target, torch.tensor([False, True])).tolist() == [True, True]

    tr = FootSwitchTracker(2, dtype=D)
    dt = 0.4
    seen = []
    for _ in range(8):  # env 0 switches to left at step 0, then holds; env 1 holds right
        seen.append(tr.update(dt, torch.tensor([True, False])).clone())
    assert close(seen[0], [0.0, 0.4])
    assert close(seen[3], [1.2, 1.6])
    r, _ = foot_switch_reward(seen[3])
    assert close(r, [0.0, -(1.6 / 4 - 0.3)], 1e-12)
    tr.reset(torch.tensor([False, True]))
    assert close(tr.time, [seen[-1][0], 0.0]) and tr.left_leading.tolist() == [True, False]
    held = tr.time
    tr.update(dt, torch.tensor([False, False]))  # env 0 switches back: 0
    assert close(tr.time, [0.0, 0.4])
    assert close(held, [seen[-1][0], 0.0])  # the tensor handed out earlier is not overwritten
    # the pure step
    t1, l1 = foot_switch_step(t(3.0, 3.0), torch.tensor([True, True]), torch.tensor([True, False]), 0.5)
    assert close(t1, [3.5, 0.0]) and l1.tolist() == [True, False]


# --------------------------------------------------------------------------------------
# DeepMimic
# --------------------------------------------------------------------------------------


def rotate_about_root(state: PoseState, q: torch.Tensor) -> PoseState:
    """The whole character rotated by ``q`` about its root position (velocities zero)."""
    root = state.body_pos[:, :1]
    pos = root + quat_rotate(q.expand(NB, 4)[None], state.body_pos - root)
    quat = quat_mul(q.expand(NB, 4)[None], state.body_quat)
    return with_(state, body_pos=pos, body_quat=quat)


def test_deepmimic_identical_is_one():
    s = identity_state(2)
    r, terms = deepmimic_reward(s, s, SKEL, DeepMimicConfig())
    assert close(r, [1.0, 1.0])
    for k in ("pose", "vel", "end_eff", "root", "com"):
        assert close(terms[k], [1.0, 1.0]) and close(terms[f"{k}_error"], [0.0, 0.0])
    # a randomly posed character against itself as well
    g = torch.Generator().manual_seed(3)
    s = random_state(g)
    r, _ = deepmimic_reward(s, s, SKEL)
    assert close(r, [1.0, 1.0], 1e-12)


def test_deepmimic_single_joint_rotation():
    ref = identity_state()
    quat = ref.body_quat.clone()
    quat[0, 3] = qaa(EZ, 0.3)  # hand_l, a leaf: only its local rotation changes
    sim = with_(ref, body_quat=quat)
    r, terms = deepmimic_reward(sim, ref, SKEL, DeepMimicConfig())
    assert close(terms["pose_error"], [0.09])
    assert close(terms["pose"], [math.exp(-2 * 0.3 ** 2)])
    for k in ("vel", "end_eff", "root", "com"):
        assert close(terms[k], [1.0])
    assert close(r, [0.5 * math.exp(-2 * 0.09) + 0.5])
    # the released code's constants: joint weights normalised, pose scale 2/15 * J
    rel = DeepMimicConfig.released_code(NB)
    _, terms = deepmimic_reward(sim, ref, SKEL, rel)
    assert close(terms["pose"], [math.exp(-(2.0 / 15 * NB) * 0.09 / NB)])
    # per-joint weights
    w = (1, 1, 1, 0.5, 1, 1, 1)
    _, terms = deepmimic_reward(sim, ref, SKEL, DeepMimicConfig(joint_weights=w))
    assert close(terms["pose"], [math.exp(-2 * 0.5 * 0.09)])


def test_deepmimic_root_heading_and_position():
    ref = identity_state()
    # the whole character turned by 0.3 rad about z: root rotation error only; end
    # effectors are compared in each character's own heading frame, so they agree
    sim = rotate_about_root(ref, qaa(EZ, 0.3))
    r, terms = deepmimic_reward(sim, ref, SKEL)
    assert close(terms["pose"], [math.exp(-2 * 0.09)])
    assert close(terms["root_error"], [0.1 * 0.09])
    assert close(terms["root"], [math.exp(-5 * 0.1 * 0.09)])
    assert close(terms["end_eff"], [1.0])
    assert close(r, [0.5 * math.exp(-0.18) + 0.2 * math.exp(-0.045) + 0.3])
    # shifted sideways by 0.1 m: root position error only
    sim = with_(ref, body_pos=ref.body_pos + t(0.1, 0.0, 0.0))
    _, terms = deepmimic_reward(sim, ref, SKEL)
    assert close(terms["root"], [math.exp(-5 * 0.01)]) and close(terms["end_eff"], [1.0])
    # lifted by 0.1 m: end effector heights are measured from the ground
    sim = with_(ref, body_pos=ref.body_pos + t(0.0, 0.0, 0.1))
    _, terms = deepmimic_reward(sim, ref, SKEL)
    assert close(terms["end_eff_error"], [4 * 0.01])
    assert close(terms["end_eff"], [math.exp(-40 * 0.04)])


def test_deepmimic_end_effector_velocity_com():
    ref = identity_state()
    pos = ref.body_pos.clone()
    pos[0, 5, 0] += 0.1  # foot_l 10 cm forward
    _, terms = deepmimic_reward(with_(ref, body_pos=pos), ref, SKEL)
    assert close(terms["end_eff_error"], [0.01]) and close(terms["end_eff"], [math.exp(-0.4)])
    angvel = ref.body_angvel.clone()
    angvel[0, 3] = t(0.0, 0.0, 1.0)  # hand_l spins at 1 rad/s relative to the spine
    _, terms = deepmimic_reward(with_(ref, body_angvel=angvel), ref, SKEL)
    assert close(terms["vel_error"], [1.0]) and close(terms["vel"], [math.exp(-0.1)])
    _, terms = deepmimic_reward(with_(ref, com_vel=t(1.0, 0, 0)[None]), ref, SKEL)
    assert close(terms["com_error"], [0.1]) and close(terms["com"], [math.exp(-1.0)])
    qd = ref.qd.clone()
    qd[0, 0] = 1.0  # root moving at 1 m/s
    _, terms = deepmimic_reward(with_(ref, qd=qd), ref, SKEL)
    assert close(terms["root_error"], [0.01]) and close(terms["root"], [math.exp(-0.05)])


def test_pose_error_m():
    ref = REST_POS[None].clone()
    sim = ref.clone()
    sim[0, 2, 0] += 0.3  # the head 30 cm off
    assert close(pose_error_m(sim, ref), [0.3 / (NB - 1)])
    assert close(pose_error_m(ref + t(5.0, -2.0, 1.0), ref), [0.0])  # root-relative


# --------------------------------------------------------------------------------------
# the thesis' pose reward (B.7)
# --------------------------------------------------------------------------------------


def test_thesis_pose_reward():
    ref = identity_state()
    r, terms = thesis_pose_reward(ref.body_quat, ref.body_quat, PARENT)
    assert close(r, [0.0])
    quat = ref.body_quat.clone()
    quat[0, 4] = qaa(EX, math.pi / 2)  # hand_r: 90 degrees
    r, terms = thesis_pose_reward(quat, ref.body_quat, PARENT)
    assert close(terms["mean_angle_deg"], [90.0 / (NB - 1)], 1e-9)
    assert close(r, [-(90.0 / (NB - 1)) / 180.0], 1e-12)
    # upright roots: the flattened up vectors are zero, the yaw is ignored
    sim = rotate_about_root(ref, qaa(EZ, 1.0))
    r, _ = thesis_pose_reward(sim.body_quat, ref.body_quat, PARENT)
    assert close(r, [0.0])
    # the root tilted forward (about y) versus tilted sideways (about x): 90 degrees apart
    a = rotate_about_root(ref, qaa(EY, 0.2))
    b = rotate_about_root(ref, qaa(EX, 0.2))
    r, terms = thesis_pose_reward(a.body_quat, b.body_quat, PARENT)
    assert close(terms["root_angle_deg"], [90.0], 1e-9)
    assert close(r, [-(90.0 / (NB - 1)) / 180.0], 1e-12)


# --------------------------------------------------------------------------------------
# gradients
# --------------------------------------------------------------------------------------


def _gc(fn, *inputs):
    assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


def test_gradcheck_walker_rewards():
    g = torch.Generator().manual_seed(0)
    avg = (torch.randn(3, 3, generator=g, dtype=D) * 0.3).requires_grad_()
    goal = torch.randn(3, 3, generator=g, dtype=D).mul(0.3).requires_grad_()
    speed = t(1.5, 0.7, 2.0).requires_grad_()
    _gc(lambda a, b, s: velocity_matching_reward(a, b, s)[0], avg, goal, speed)
    head = torch.randn(3, 4, generator=g, dtype=D)
    head = (head / head.norm(dim=-1, keepdim=True)).requires_grad_()
    look = torch.randn(3, 3, generator=g, dtype=D).requires_grad_()
    _gc(lambda h, l: look_reward(h, l)[0], head, look)
    _gc(lambda h: head_tilt_penalty(h)[0], head)
    gdir = torch.randn(3, 3, generator=g, dtype=D).requires_grad_()
    cfg = WalkerDemoConfig.from_dict({"head_tilt": {"scale": 0.3}})
    _gc(lambda a, d, s, h: walker_demo_reward(a, d * 0.1, s, h, cfg=cfg)[0], avg, gdir, speed, head)


def test_gradcheck_gait_priors():
    _gc(lambda x: foot_switch_reward(x)[0], t(1.5, 3.2, 4.9).requires_grad_())
    g = torch.Generator().manual_seed(1)
    tau = (torch.randn(2, 5, 3, generator=g, dtype=D) * 20).requires_grad_()
    om = torch.randn(2, 5, 3, generator=g, dtype=D).requires_grad_()
    _gc(lambda a, b: energy_reward(joint_power(a, b))[0], tau, om)
    target = t(3.0, 0.5, 0.0).expand(2, 3).clone().requires_grad_()
    root = torch.randn(2, 3, generator=g, dtype=D).mul(0.1).requires_grad_()
    hl = torch.randn(2, 3, generator=g, dtype=D).mul(0.3).requires_grad_()
    hr = torch.randn(2, 3, generator=g, dtype=D).mul(0.3).requires_grad_()
    left = torch.tensor([True, False])
    s = arm_swing_sum(root, hl, hr, target, left)
    assert (s.abs() < 1).all()  # inside the linear part of the clamp
    _gc(lambda a, b, c, d: arm_swing_reward(arm_swing_sum(a, b, c, d, left))[0], root, hl, hr, target)
    a, b, c = t(-0.2, -0.7).requires_grad_(), t(-0.5, -0.1).requires_grad_(), t(-0.1, -0.3).requires_grad_()
    _gc(lambda x, y, z: gait_prior(x, y, z), a, b, c)


def test_gradcheck_deepmimic_and_pose_errors():
    g = torch.Generator().manual_seed(2)
    ref = random_state(g, batch=2)
    sim0 = random_state(g, batch=2)
    # small deviations so that no exp term underflows
    cfg = DeepMimicConfig()

    def f(pos, quat, angvel, qd, com_vel):
        sim = PoseState(body_pos=ref.body_pos + 0.05 * pos, body_quat=quat, body_vel=None,
                        body_angvel=ref.body_angvel + 0.3 * angvel, qd=ref.qd + 0.3 * qd,
                        com_vel=ref.com_vel + 0.3 * com_vel)
        return deepmimic_reward(sim, ref, SKEL, cfg)[0]

    quat = (ref.body_quat + 0.1 * sim0.body_quat)
    quat = (quat / quat.norm(dim=-1, keepdim=True)).requires_grad_()
    args = [sim0.body_pos.requires_grad_(), quat, sim0.body_angvel.requires_grad_(),
            sim0.qd.requires_grad_(), sim0.com_vel.requires_grad_()]
    _gc(f, *args)
    _gc(lambda p: pose_error_m(p, ref.body_pos), sim0.body_pos)
    _gc(lambda a, b: thesis_pose_reward(a, b, PARENT)[0], quat, ref.body_quat.clone().requires_grad_())


def test_gradcheck_catches_a_wrong_gradient():
    """The harness is not vacuous: a deliberately wrong backward fails gradcheck."""

    class Wrong(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x):
            ctx.save_for_backward(x)
            return foot_switch_reward(x)[0]

        @staticmethod
        def backward(ctx, grad):
            (x,) = ctx.saved_tensors
            return grad * torch.full_like(x, -0.5)  # true slope is -0.25

    x = t(2.0, 3.0).requires_grad_()
    assert not torch.autograd.gradcheck(Wrong.apply, (x,), raise_exception=False)


def test_float32_and_inputs_untouched():
    s64 = identity_state(2)
    s = PoseState(**{k: (None if getattr(s64, k) is None else getattr(s64, k).float())
                     for k in ("body_pos", "body_quat", "body_vel", "body_angvel", "q", "qd", "com_pos", "com_vel")})
    quat = s.body_quat.clone()
    quat[:, 3] = qaa(EZ, 0.3, torch.float32)
    sim = with_(s, body_quat=quat)
    versions = [sim.body_quat._version, sim.body_pos._version]
    before = sim.body_quat.clone()
    r, terms = deepmimic_reward(sim, s, SKEL)
    assert r.dtype == torch.float32
    assert abs(terms["pose"][0].item() - math.exp(-0.18)) < 1e-6
    assert torch.equal(sim.body_quat, before) and [sim.body_quat._version, sim.body_pos._version] == versions
    r, _ = look_reward(quat[:, 2], torch.tensor([[1.0, 0, 0]] * 2))
    assert r.dtype == torch.float32 and torch.allclose(r, torch.ones(2))


# --------------------------------------------------------------------------------------
# registry and configuration
# --------------------------------------------------------------------------------------


def test_registry_names_and_unknown():
    for name in ("deepmimic", "walker_velocity", "look_direction", "head_tilt", "walker_demo",
                 "thesis_pose", "foot_switch", "energy", "arm_swing", "gait_prior", "diffmimic_pose"):
        assert get_reward(name) is REWARDS[name]
    with pytest.raises(KeyError, match="known rewards are: deepmimic, .*walker_velocity"):
        get_reward("deep_mimic")


def test_configs_reject_unknown_keys():
    with pytest.raises(ValueError, match="'pose_scal'.*known keys are: pose_weight, .*pose_scale"):
        DeepMimicConfig.from_dict({"pose_scal": 3.0})
    with pytest.raises(ValueError, match="GaitPriorConfig.energy_config: unknown key.*power_scale"):
        GaitPriorConfig.from_dict({"energy_config": {"power": 10}})
    with pytest.raises(ValueError, match="expected a number"):
        DeepMimicConfig.from_dict({"pose_scale": "2"})
    with pytest.raises(ValueError, match="floor"):
        VelocityConfig.from_dict({"floor": 0.0})
    with pytest.raises(KeyError, match="known rewards are"):
        RewardConfig.from_dict({"walker_demoo": 1.0})
    with pytest.raises(ValueError, match="known keys are: weight, velocity, look, head_tilt"):
        RewardConfig.from_dict({"walker_demo": {"wieght": 1.0}})
    with pytest.raises(ValueError, match="unknown key"):
        DeepMimicConfig().replace(com_scal=1.0)
    cfg = DeepMimicConfig.from_dict({"end_eff_scale": 10, "joint_weights": [1, 2, 3]})
    assert cfg.end_eff_scale == 10.0 and cfg.joint_weights == (1, 2, 3)


def test_reward_config_composes_terms():
    ref = identity_state(2)
    quat = ref.body_quat.clone()
    quat[:, 2] = qaa(EY, math.radians(45))  # head pitched down 45 degrees
    vel = torch.zeros(2, NB, 3, dtype=D)
    vel[..., 0] = 0.5
    sim = with_(ref, body_quat=quat, body_vel=vel)
    inputs = RewardInputs(
        sim=sim, skeleton=SKEL, ref=ref,
        goal_dir=EX.expand(2, 3), target_speed=t(1.0, 1.0),
        target_pos=t(10.0, 0, 0).expand(2, 3),
        joint_torque=torch.zeros(2, NB - 1, 3, dtype=D),
        time_since_switch=t(0.0, 3.2),
    )
    cfg = RewardConfig.from_dict({
        "walker_demo": 1.0,
        "head_tilt": {"weight": 0.5},
        "gait_prior": {"weight": 2.0, "energy": False},
        "deepmimic": 0.1,
    })
    total, terms = compute_reward(inputs, cfg)
    r_v = (1 - 0.5 ** 2) ** 2
    r_look = (math.cos(math.radians(45)) + 1) / 2
    assert close(terms["walker_demo"], [r_v * r_look] * 2)
    assert close(terms["head_tilt"], [-0.5] * 2)
    assert close(terms["gait_prior/foot_switch"], [0.0, -0.5])
    # hands level with the hips: pendulum sum 0 -> arm swing -0.5, the min of the two
    assert close(terms["gait_prior/arm_swing"], [-0.5, -0.5])
    assert close(terms["gait_prior"], [-0.5, -0.5])
    assert close(terms["deepmimic/pose"], [math.exp(-2 * math.radians(45) ** 2)] * 2)
    expect = terms["walker_demo"] + 0.5 * terms["head_tilt"] + 2.0 * terms["gait_prior"] + 0.1 * terms["deepmimic"]
    assert close(total, expect)
    assert close(cfg(inputs)[0], total)
    # a missing input names itself
    with pytest.raises(RewardInputError, match="time_since_switch"):
        compute_reward(RewardInputs(sim=sim, skeleton=SKEL, target_pos=inputs.target_pos,
                                    joint_torque=inputs.joint_torque),
                       RewardConfig.from_dict({"gait_prior": 1.0}))
    # energy via the registry: the driven bodies' world angular velocity
    om = torch.zeros(2, NB, 3, dtype=D)
    om[:, 1:, 0] = 2.0
    tau = torch.zeros(2, NB - 1, 3, dtype=D)
    tau[..., 0] = 100.0
    r, t_e = get_reward("energy")(RewardInputs(sim=with_(sim, body_angvel=om), skeleton=SKEL, joint_torque=tau))
    assert close(t_e["power"], [1200.0] * 2) and close(r, [-(1200 / 3000 - 0.05)] * 2)


def test_skeleton_from_articulation_duck_typed():
    class Art:
        body_names = ("hips", "head", "hand_l", "hand_r", "foot_l", "foot_r")
        body_parent = (-1, 0, 0, 0, 0, 0)
        body_mass = (15, 6, 2, 2, 5, 5)
        joint_body = (1, 4, 5)

    sk = Skeleton.from_articulation(Art)
    assert (sk.head, sk.hand_l, sk.foot_r, sk.end_effectors, sk.driven_bodies()) == (1, 2, 5, (2, 3, 4, 5), (1, 4, 5))
    with pytest.raises(RewardInputError, match="no body 'neck'"):
        Skeleton.from_articulation(Art, head="neck")


def test_no_config_field_clashes_with_term_weight():
    for name, spec in REWARDS.items():
        assert "weight" not in spec.config_cls.known_keys(), name


def test_builtin_walker_conventions():
    """With the real walker: at rest the head looks along +x and is level; bending the
    head's pitch hinge by 0.3 rad lowers the look reward, costs a head-tilt penalty and is
    a 0.3 rad DeepMimic pose error of the head alone."""
    import numpy as np

    from diffwalk.character import forward_kinematics, load_character
    from diffwalk.character.articulation import quat_from_matrix

    art = load_character("walker")
    sk = Skeleton.from_articulation(art)
    head = art.body_index("head")
    (pitch_dof,) = [d for d in np.nonzero(art.dof_body == head)[0] if art.dof_names[d] == "head:y"]

    def state(q):
        pos, rot = forward_kinematics(art, q)
        quat = np.stack([quat_from_matrix(m) for m in rot])
        nb = art.body_count
        return PoseState(body_pos=torch.tensor(pos, dtype=D)[None], body_quat=torch.tensor(quat, dtype=D)[None],
                         body_angvel=torch.zeros(1, nb, 3, dtype=D), qd=torch.zeros(1, art.dof_count, dtype=D),
                         com_vel=torch.zeros(1, 3, dtype=D))

    rest = state(art.rest_q())
    q = art.rest_q().copy()
    q[pitch_dof + 1] = 0.3
    bent = state(q)
    look = EX[None]
    r0, _ = look_reward(rest.body_quat[:, head], look)
    r1, _ = look_reward(bent.body_quat[:, head], look)
    assert close(r0, [1.0]) and close(r1, [(math.cos(0.3) + 1) / 2])
    p1, _ = head_tilt_penalty(bent.body_quat[:, head])
    assert close(p1, [-math.sin(0.3) ** 2])
    assert quat_rotate(bent.body_quat[:, head], look)[0, 2] < 0  # positive pitch looks down
    _, terms = deepmimic_reward(bent, rest, sk)
    assert close(terms["pose_error"], [0.09], 1e-10)
