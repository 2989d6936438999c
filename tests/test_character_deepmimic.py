"""DeepMimic character files (humanoid3d), strength presets, and clips on a character's own
skeleton (DeepMimic motions on humanoid3d without retargeting)."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from diffwalk.character import CharacterError, forward_kinematics, load_character
from diffwalk.character.deepmimic import load_deepmimic_character
from diffwalk.character.spec import BUILTIN_DIR, builtin_names
from diffwalk.motion import read
from diffwalk.motion.native import native_reference, skeleton_matches

SHARED = Path(__file__).resolve().parents[2] / "shared"
MOCAP = Path(__file__).resolve().parents[1] / "mocap"


def _shared(path: str) -> Path:
    p = SHARED / path
    if not p.is_file():
        pytest.skip(f"{p} is absent")
    return p


@pytest.fixture(scope="module")
def h3d():
    return load_character("humanoid3d")


def test_humanoid3d_is_deepmimics_character(h3d):
    assert "humanoid3d" in builtin_names()
    assert h3d.body_count == 15 and h3d.total_mass == pytest.approx(45.0)
    text = json.loads((BUILTIN_DIR / "humanoid3d.txt").read_text())
    ctrl = json.loads((BUILTIN_DIR / "humanoid3d_ctrl.txt").read_text())
    torque = {j["Name"]: j.get("TorqueLim", 0) for j in text["Skeleton"]["Joints"]}
    kp = {c["Name"]: c["Kp"] for c in ctrl["PDControllers"]}
    kd = {c["Name"]: c["Kd"] for c in ctrl["PDControllers"]}
    for j in range(h3d.joint_count):
        name = h3d.body_names[h3d.joint_body[j]]
        assert h3d.joint_max_force[j] == torque[name]
        dofs = np.nonzero(h3d.dof_body == h3d.joint_body[j])[0]
        assert np.all(h3d.dof_stiffness[dofs] == kp[name]) and np.all(h3d.dof_drive_damping[dofs] == kd[name])
    counts = {n: int(h3d.body_dof_count[h3d.body_index(n)]) for n in ("chest", "right_hip", "right_knee", "right_wrist")}
    assert counts == {"chest": 3, "right_hip": 3, "right_knee": 1, "right_wrist": 0}
    assert h3d.control_hz == 30.0
    falls = {n for n, f in zip(h3d.body_names, h3d.fall_contact) if f}
    assert falls == {"root", "chest", "neck"}
    # standing on the ground at rest: the soles at z = 0
    from diffwalk.character.articulation import contact_points
    X, R = forward_kinematics(h3d, h3d.rest_q())
    cb, cl, cr = contact_points(h3d)
    z = X[cb, 2] + np.einsum("nij,nj->ni", R[cb], cl)[:, 2] - cr
    assert z.min() == pytest.approx(0.0, abs=1e-9)
    # the shipped file equals the shared original
    orig = SHARED / "characters" / "deepmimic" / "humanoid3d.txt"
    if orig.is_file():
        other = load_character(orig)
        np.testing.assert_allclose(other.body_pos, h3d.body_pos)
        np.testing.assert_allclose(other.joint_max_force, h3d.joint_max_force)


def test_strength_presets_of_walker_and_ybot():
    for name in ("walker", "ybot"):
        art = load_character(name)
        assert art.strength == "file" and set(art.strength_names) == {"file", "thesis", "human"}
        human = art.with_strength("human")
        assert human.strength == "human" and art.with_strength("auto").strength == "human"
        hip = human.joint_max_force[list(human.joint_body).index(human.body_index("thigh_l"))]
        assert hip == pytest.approx(200.0 * 109.0 / 45.0, rel=1e-3)  # humanoid3d's hip per kg
        assert np.all(human.joint_max_force < 500) and np.all(art.joint_max_force == 20000)
        back = human.with_strength("file")
        np.testing.assert_array_equal(back.joint_max_force, art.joint_max_force)
        np.testing.assert_array_equal(back.dof_stiffness, art.dof_stiffness)
        with pytest.raises(CharacterError, match="no strength preset 'strong'"):
            art.with_strength("strong")
    h3d = load_character("humanoid3d")
    auto = h3d.with_strength("auto")  # DeepMimic's limits and gains
    assert auto.strength == "human"
    np.testing.assert_array_equal(auto.joint_max_force, h3d.joint_max_force)
    np.testing.assert_array_equal(auto.dof_stiffness, h3d.dof_stiffness)


def test_strength_preset_errors(tmp_path):
    src = (BUILTIN_DIR / "walker.yaml").read_text()
    bad = src.replace("      thigh_l: {stiffness: 1211", "      thigh_x: {stiffness: 1211")
    p = tmp_path / "w.yaml"
    p.write_text(bad)
    with pytest.raises(CharacterError, match="strength.human.parts: unknown part 'thigh_x'"):
        load_character(p)
    p.write_text(src.replace("defaults: {stiffness: 40000, damping: 5000, max_force: 20000}\n  human",
                             "defaults: {stiffness: 40000, damping: 5000, max_forc: 20000}\n  human"))
    with pytest.raises(CharacterError, match="unknown key 'max_forc'"):
        load_character(p)


def _write_variant(tmp_path, change, ctrl=True):
    d = json.loads((BUILTIN_DIR / "humanoid3d.txt").read_text())
    change(d)
    p = tmp_path / "h.txt"
    p.write_text(json.dumps(d))
    if ctrl:
        (tmp_path / "h_ctrl.txt").write_text((BUILTIN_DIR / "humanoid3d_ctrl.txt").read_text())
    return p


@pytest.mark.parametrize("change, message", [
    (lambda d: d["Skeleton"]["Joints"][3].update(Type="prismatic"), "Type: 'prismatic' is not supported"),
    (lambda d: d["Skeleton"]["Joints"][3].update(Parent=7), "Parent: expected -1 or an earlier"),
    (lambda d: d["Skeleton"]["Joints"][3].update(AttachThetaX=0.3), "AttachTheta"),
    (lambda d: d["BodyDefs"][4].update(Shape="cylinder"), "Shape: 'cylinder' is not supported"),
    (lambda d: d["BodyDefs"][4].update(Mass=-1), "Mass: must be positive"),
    (lambda d: d["BodyDefs"].pop(), "14 bodies for 15 joints"),
    (lambda d: d["Skeleton"]["Joints"][2].update(TorqueLimit=5), "unknown key 'TorqueLimit'"),
    (lambda d: d["Skeleton"]["Joints"][4].update(LimLow0=1.0), "LimLow0 1 > LimHigh0 0"),
])
def test_broken_deepmimic_characters_are_clear_errors(tmp_path, change, message):
    p = _write_variant(tmp_path, change)
    with pytest.raises(CharacterError, match=message) as e:
        load_character(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_a_character_without_controller_warns_and_still_loads(tmp_path):
    p = _write_variant(tmp_path, lambda d: None, ctrl=False)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        art = load_deepmimic_character(p)
    assert any("no controller file" in str(x.message) for x in w)
    assert art.control_hz is None and np.all(art.dof_stiffness[6:] > 0)


def test_deepmimic_walk_on_humanoid3d_is_converted_exactly(h3d):
    clip = read(_shared("mocap/deepmimic/humanoid3d_walk.txt"))
    assert clip.loop is True
    assert skeleton_matches(clip, h3d) is None
    ref = native_reference(clip, h3d)
    assert ref.info["convention"] == "native" and ref.loop
    assert ref.info["keypoint_error_m"]["max"] < 1e-9  # the character's bodies on the clip's joints
    assert ref.info["limit_violations"] == 0
    assert ref.frame_count == clip.frame_count and ref.fps == pytest.approx(clip.fps)
    assert ref.contacts.any(axis=0).all()  # both feet touch the ground


def test_other_skeletons_are_not_native(h3d):
    from diffwalk.motion.retarget import character_clip

    # mocap/walk.bvh is DeepMimic's walk written as BVH: humanoid3d's own skeleton
    clip = read(MOCAP / "walk.bvh")
    assert skeleton_matches(clip, h3d) is None
    walker = load_character("walker")
    assert native_reference(clip, walker) is None
    own = character_clip(walker, np.tile(walker.rest_q(), (3, 1)), 30.0)
    assert skeleton_matches(own, h3d) is not None and skeleton_matches(own, walker) is None


def test_hinge_angles_of_every_kind_of_chain():
    from scipy.spatial.transform import Rotation

    from diffwalk.motion.native import hinge_angles

    rng = np.random.default_rng(0)
    for axes in (np.array([[0.0, -1, 0], [0, 0, 1], [1, 0, 0]]), np.array([[0.0, 1, 0]]),
                 np.array([[0.0, 1, 0], [1, 0, 0]]), np.array([[1.0, 1, 0], [0, 0, 1], [1, -1, 0.5]])):
        n = len(axes)
        ang = rng.uniform(-1.0, 1.0, size=(20, n))
        ax = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        rot = Rotation.identity(20)
        for k in range(n):
            rot = rot * Rotation.from_rotvec(ang[:, k:k + 1] * ax[k][None])
        got = hinge_angles(rot, axes, np.full(n, -np.pi), np.full(n, np.pi))
        np.testing.assert_allclose(got, ang, atol=1e-6, err_msg=str(axes))


def test_a_clip_standing_in_the_floor_is_lifted_onto_it(h3d):
    """DeepMimic's punch stands about 3.4 cm in the floor: the native conversion lifts it by its
    stance level (the planted foot's median height), keeping the motion; its walk, which stands
    above the floor, is left where it is; a world started on the lifted clip at any frame has
    no contact point below the floor"""
    import torch

    from diffwalk.envs.imitation import ImitationEnv
    from diffwalk.learn.playback import make_playback
    from diffwalk.motion.native import floor_lift

    punch = native_reference(read(Path("mocap/deepmimic/humanoid3d_punch.txt")), h3d)
    lift = punch.info["floor_lift_m"]
    assert 0.025 < lift < 0.045
    assert punch.info["penetration_m"] < punch.info["penetration_before_lift_m"] - 0.02
    walk = native_reference(read(Path("mocap/deepmimic/humanoid3d_walk.txt")), h3d)
    assert walk.info["floor_lift_m"] == 0.0
    # the stance level: still points count, swinging ones do not
    pts = np.zeros((20, 2, 3))
    pts[:, 0, 2] = -0.03  # a foot planted 3 cm deep
    pts[:, 1, 0] = np.arange(20) * 0.1  # a foot swept fast (3 m/s at 30 fps), deeper at first
    pts[:, 1, 2] = np.where(np.arange(20) < 5, -0.05, 0.1)
    assert floor_lift(pts, np.zeros(2), 30.0) == pytest.approx(0.03)
    pts[:, :, 2] += 0.1
    assert floor_lift(pts, np.zeros(2), 30.0) == 0.0
    # starts at every frame: lifted where the clip still dips into the floor
    pb = make_playback(punch, h3d, hz=60.0, dtype=torch.float64)
    W = pb.frames
    env = ImitationEnv(h3d, pb, worlds=W, sim_threads=1)
    env.reset(torch.ones(W, dtype=torch.bool), phase_steps=torch.arange(W))
    low = env.observer.lowest_point(env.observer.kinematics(env.q, None)).min(1).values
    assert float(low.min()) >= -1e-6  # (float32 states)
    env.close()
