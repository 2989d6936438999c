"""MJCF export and import, checked against MuJoCo's own compiled model and kinematics."""

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from diffwalk.character import Articulation, CharacterError, forward_kinematics, load_character
from diffwalk.character.articulation import quat_from_axis_angle, quat_from_matrix, quat_mul, quat_to_matrix
from diffwalk.character.mjcf import MJCFWarning, export_mjcf, load_mjcf, parse_mjcf

HUMANOID = Path(__file__).parent / "data" / "humanoid.xml"
TOL = 1e-9


def _xyzw(q_wxyz):
    return np.array([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


def _mj_inertia(m, i):
    """MuJoCo's principal inertia and iquat as the full tensor in the body frame"""
    R = quat_to_matrix(_xyzw(m.body_iquat[i]))
    return R @ np.diag(m.body_inertia[i]) @ R.T


def _dof(art, m, j, suffix=""):
    """our dof of MuJoCo joint j: named like it (exported models) or body:joint (imported)"""
    jname, bname = m.joint(j).name, m.body(m.jnt_bodyid[j]).name
    for name in (jname + suffix, f"{bname}:{jname}{suffix}"):
        if name in art.dof_names:
            return art.dof_names.index(name)
    raise KeyError(jname)


def _qpos(art, m, q):
    """MuJoCo qpos for our q; ball joints are our three hinges x, y, z in that order"""
    qpos = m.qpos0.copy()
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            qpos[a:a + 7] = np.r_[q[0:3], q[6], q[3:6]]
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            qpos[a] = q[_dof(art, m, j) + 1]
        else:
            r = np.array([0.0, 0.0, 0.0, 1.0])
            for axis, c in zip(np.eye(3), "xyz"):
                r = quat_mul(r, quat_from_axis_angle(axis, q[_dof(art, m, j, ":" + c) + 1]))
            qpos[a:a + 4] = np.r_[r[3], r[:3]]
    return qpos


def _random_q(art, rng):
    q = art.rest_q()
    q[0:3] += rng.normal(scale=0.5, size=3)
    r = rng.normal(size=4)
    q[3:7] = r / np.linalg.norm(r)
    lo = np.where(np.isfinite(art.dof_lower), art.dof_lower, -math.pi)[6:]
    hi = np.where(np.isfinite(art.dof_upper), art.dof_upper, math.pi)[6:]
    q[7:] = rng.uniform(lo, hi)
    return q


def assert_matches_mujoco(art: Articulation, m: mujoco.MjModel, samples: int = 20):
    """masses, inertias, geoms and world body frames at random q equal MuJoCo's"""
    ids = [m.body(n).id for n in art.body_names]
    np.testing.assert_allclose(m.body_mass[ids], art.body_mass, rtol=0, atol=TOL)
    np.testing.assert_allclose(m.body_ipos[ids], art.body_com, rtol=0, atol=TOL)
    for b, i in enumerate(ids):
        np.testing.assert_allclose(_mj_inertia(m, i), art.body_inertia[b], rtol=0, atol=TOL, err_msg=art.body_names[b])
    # geoms (MuJoCo's first geom is the floor where there is one)
    g0 = m.ngeom - art.geom_count
    np.testing.assert_array_equal(m.geom_bodyid[g0:], np.array(ids)[art.geom_body])
    np.testing.assert_allclose(m.geom_pos[g0:], art.geom_pos, atol=TOL)
    np.testing.assert_allclose(m.geom_quat[g0:][:, [1, 2, 3, 0]], art.geom_quat, atol=TOL)
    np.testing.assert_allclose(m.geom_size[g0:][:, :3] * (art.geom_size != 0), art.geom_size, atol=TOL)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for _ in range(samples):
        q = _random_q(art, rng)
        d.qpos[:] = _qpos(art, m, q)
        mujoco.mj_kinematics(m, d)
        pos, rot = forward_kinematics(art, q)
        np.testing.assert_allclose(d.xpos[ids], pos, rtol=0, atol=TOL)
        np.testing.assert_allclose(d.xmat[ids].reshape(-1, 3, 3), rot, rtol=0, atol=TOL)
        # quaternions up to sign
        xq = d.xquat[ids][:, [1, 2, 3, 0]]
        ours = np.array([quat_from_matrix(R) for R in rot])
        np.testing.assert_allclose(np.abs(np.einsum("bi,bi->b", xq, ours)), 1.0, rtol=0, atol=TOL)


def assert_same_articulation(a: Articulation, b: Articulation, atol=1e-12):
    assert a.body_names == b.body_names and a.dof_names == b.dof_names
    for f in dataclasses.fields(Articulation):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape and x.dtype == y.dtype, f.name
            if x.dtype == bool or np.issubdtype(x.dtype, np.integer):
                np.testing.assert_array_equal(x, y, err_msg=f.name)
            else:
                np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=f.name)


# --------------------------------------------------------------------------------------
# export


@pytest.mark.parametrize("name", ["walker", "ybot"])
@pytest.mark.parametrize("drives", ["none", "position"])
def test_export_matches_mujoco(name, drives):
    art = load_character(name)
    m = mujoco.MjModel.from_xml_string(export_mjcf(art, drives=drives))
    assert m.nbody == art.body_count + 1 and m.nv == art.dof_count and m.nq == art.coord_count
    assert_matches_mujoco(art, m)
    # the same layout: q is qpos (root quaternion reordered), qd is qvel
    for d in range(6, art.dof_count):
        j = m.joint(art.dof_names[d]).id
        assert (m.jnt_qposadr[j], m.jnt_dofadr[j]) == (d + 1, d)
        np.testing.assert_allclose(m.jnt_range[j], [art.dof_lower[d], art.dof_upper[d]])
        np.testing.assert_allclose(m.jnt_axis[j], art.dof_axis[d])
        np.testing.assert_allclose(m.jnt_pos[j], art.dof_anchor[d])
    np.testing.assert_allclose(m.dof_armature, art.dof_armature)
    drive_damping = art.dof_drive_damping if drives == "position" else 0.0
    np.testing.assert_allclose(m.dof_damping, art.dof_damping + drive_damping)
    # contacts with the floor only
    floor = m.geom("floor").id
    body_geoms = [g for g in range(m.ngeom) if g != floor]
    for g in body_geoms:
        assert m.geom_contype[g] & m.geom_conaffinity[floor] or m.geom_contype[floor] & m.geom_conaffinity[g]
        for h in body_geoms:
            assert not (m.geom_contype[g] & m.geom_conaffinity[h])
    if drives == "none":
        assert m.nu == 0
        return
    driven = [d for d in range(art.dof_count) if art.dof_joint[d] >= 0]
    assert m.nu == len(driven) == art.action_size - art.joint_count
    for d in driven:
        u = m.actuator(art.dof_names[d])
        assert m.actuator_trnid[u.id, 0] == m.joint(art.dof_names[d]).id
        np.testing.assert_allclose(u.gainprm[0], art.dof_stiffness[d])
        np.testing.assert_allclose(u.biasprm[:3], [0, -art.dof_stiffness[d], 0])
        np.testing.assert_allclose(u.ctrlrange, [art.dof_lower[d], art.dof_upper[d]])
        fmax = art.joint_max_force[art.dof_joint[d]]
        np.testing.assert_allclose(u.forcerange, [-fmax, fmax])


def test_export_options_and_atomic_write(tmp_path):
    art = load_character("walker")
    out = tmp_path / "walker.xml"
    text = export_mjcf(art, out, timestep=0.002, integrator="implicitfast", floor=False, gravity=False,
                       friction=0.8)
    assert out.read_text() == text
    assert [p.name for p in tmp_path.iterdir()] == ["walker.xml"]
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.opt.timestep == 0.002 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_array_equal(m.opt.gravity, [0, 0, 0])
    assert m.ngeom == art.geom_count and np.all(m.geom_friction[:, 0] == 0.8)
    m = mujoco.MjModel.from_xml_string(export_mjcf(art))
    assert m.opt.timestep == pytest.approx(1 / 600) and m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    with pytest.raises(ValueError, match="drives"):
        export_mjcf(art, drives="torque")


@pytest.mark.parametrize("name", ["walker", "ybot"])
def test_round_trip(tmp_path, name):
    art = load_character(name)
    out = tmp_path / f"{name}.xml"
    export_mjcf(art, out, drives="position")
    back = load_mjcf(out)
    assert back.name == name
    assert_same_articulation(art, back)


def test_humanoid_round_trip(tmp_path):
    with pytest.warns(MJCFWarning):
        art = load_mjcf(HUMANOID)
    out = tmp_path / "humanoid.xml"
    export_mjcf(art, out, drives="position")
    assert_same_articulation(art, load_mjcf(out))
    assert_matches_mujoco(art, mujoco.MjModel.from_xml_path(str(out)))


def test_position_drives_are_the_spring_damper():
    """MuJoCo's actuator and damper forces of the export: kp (target - q) - (d + d_drive) qd"""
    art = load_character("walker")
    m = mujoco.MjModel.from_xml_string(export_mjcf(art, drives="position"))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    d.qpos[:] = _qpos(art, m, _random_q(art, rng))
    d.qvel[:] = rng.normal(scale=0.01, size=m.nv)
    driven = np.nonzero(art.dof_joint >= 0)[0]
    q = d.qpos[driven + 1]
    # targets within the joint range, and kp * 0.02 rad = 800 N m within the 20000 N m force limit
    d.ctrl[:] = np.clip(q + rng.uniform(-0.02, 0.02, size=m.nu), art.dof_lower[driven], art.dof_upper[driven])
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_actuator[driven], art.dof_stiffness[driven] * (d.ctrl - q), rtol=1e-12)
    damping = art.dof_damping + art.dof_drive_damping
    np.testing.assert_allclose(d.qfrc_damper, -damping * d.qvel, rtol=1e-12, atol=1e-12)


def test_export_refuses_what_mujoco_cannot_hold():
    art = load_character("walker")
    lower = art.dof_lower.copy()
    lower[6] = art.dof_upper[6]
    with pytest.raises(CharacterError, match="spine:y.*lower < upper"):
        export_mjcf(art.replace(dof_lower=lower))
    with pytest.raises(CharacterError, match="parts.spine.drive.max_force"):
        export_mjcf(art.replace(joint_max_force=np.zeros(art.joint_count)), drives="position")


def test_round_trip_without_drives_keeps_the_body():
    art = load_character("walker")
    back = parse_mjcf(export_mjcf(art))
    assert back.joint_count == 0 and np.all(back.dof_stiffness == 0)
    np.testing.assert_allclose(back.dof_damping, art.dof_damping)
    np.testing.assert_allclose(back.body_inertia, art.body_inertia, atol=1e-12)


# --------------------------------------------------------------------------------------
# import


def test_humanoid_matches_mujoco():
    with pytest.warns(MJCFWarning) as w:
        art = load_mjcf(HUMANOID)
    msg = str(w[0].message)
    for skipped in ("camera", "light", "fixed tendon", "hamstring_right", "contact exclude", "stiffness"):
        assert skipped in msg
    m = mujoco.MjModel.from_xml_path(str(HUMANOID))
    assert art.name == "Humanoid" and art.body_count == m.nbody - 1 == 16
    assert art.dof_count == m.nv == 27
    assert art.total_mass == pytest.approx(m.body_mass.sum(), abs=TOL)
    assert_matches_mujoco(art, m)
    np.testing.assert_allclose(art.dof_armature[6:], m.dof_armature[6:])
    np.testing.assert_allclose(art.dof_damping[6:], m.dof_damping[6:])
    for j in range(1, m.njnt):
        d = _dof(art, m, j)
        np.testing.assert_allclose([art.dof_lower[d], art.dof_upper[d]], m.jnt_range[j])
    # its 21 motors drive 12 parts; maximum torque = gear * max|ctrl|, the largest per part
    assert art.joint_count == 12 and art.action_size == 21 + 12
    thigh = list(art.joint_body).index(art.body_index("thigh_right"))
    assert art.joint_max_force[thigh] == 120
    assert art.joint_max_force[list(art.joint_body).index(art.body_index("foot_left"))] == 20


def test_humanoid_through_load_character():
    with pytest.warns(MJCFWarning):
        assert load_character(HUMANOID).body_count == 16


FEATURES = """\
<mujoco model="features">
  <compiler {compiler} inertiagrouprange="0 2"/>
  <default>
    <geom density="500"/>
    <joint damping="0.3" armature="0.02"/>
    <default class="limb">
      <geom type="capsule" size="0.04"/>
      <joint range="{a_1} {a1}"/>
      <default class="big">
        <geom size="0.06"/>
      </default>
    </default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <light pos="0 0 3"/>
    <body name="root" pos="0 0 1" euler="{a01} {a02} {a03}">
      <freejoint/>
      <geom type="box" size="0.1 0.15 0.2" axisangle="1 1 0 {a04}"/>
      <geom type="sphere" size="0.05" pos="0 0 0.3" mass="2"/>
      <geom type="sphere" size="0.3" group="3" contype="0" conaffinity="0"/>
      <site name="marker" pos="0 0 0.5"/>
      <body name="arm" pos="0.1 0.2 0.1" xyaxes="0 1 0 -1 0 0.2" childclass="limb">
        <joint name="shoulder" type="ball" pos="0 0 0.02" range="0 {a12}"/>
        <geom fromto="0 0 0 0.3 0 -0.1"/>
        <body name="forearm" pos="0.3 0 -0.1" zaxis="0 1 1">
          <joint name="elbow" axis="0 1 0.3"/>
          <geom class="big" fromto="0 0 0 0 0 -0.25"/>
          <geom type="box" fromto="0 0 -0.25 0.1 0 -0.3" size="0.03"/>
          <body name="hand" pos="0 0 -0.35" quat="0.9 0.1 0.3 -0.2">
            <inertial pos="0.01 0.02 -0.03" mass="0.4" quat="0.8 0.2 0.1 0.4" diaginertia="0.001 0.002 0.0025"/>
            <geom type="sphere" size="0.04"/>
          </body>
        </body>
      </body>
      <body name="leg" pos="0 -0.1 -0.2" childclass="limb">
        <joint name="hip_x" axis="1 0 0" pos="0 0 0.05"/>
        <joint name="hip_y" axis="0 1 0" range="{a_2} {a05}" limited="true"/>
        <joint name="spin" axis="0 0 1" limited="false"/>
        <geom class="big" fromto="0 0 0 0 0 -0.4"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hip_x" gear="50" ctrlrange="-1 1"/>
    <position joint="elbow" kp="300" kv="3" forcerange="-80 80"/>
    <velocity joint="hip_y" kv="1"/>
  </actuator>
</mujoco>
"""
ANGLES = {"a_1": -1, "a1": 1, "a01": 0.1, "a02": 0.2, "a03": 0.3, "a04": 0.4, "a12": 1.2, "a_2": -2, "a05": 0.5}


@pytest.mark.parametrize("compiler, scale", [('angle="radian" eulerseq="zyX"', 1.0),
                                             ('eulerseq="XYZ"', 180 / math.pi),
                                             ("", 180 / math.pi)])
def test_features_match_mujoco(tmp_path, compiler, scale):
    """default classes, childclass, every orientation form, ball joints, fromto boxes, explicit
    inertials, geom masses and densities, inertiagrouprange, angle units"""
    f = tmp_path / "features.xml"
    f.write_text(FEATURES.format(compiler=compiler, **{k: repr(v * scale) for k, v in ANGLES.items()}))
    with pytest.warns(MJCFWarning) as w:
        art = load_mjcf(f)
    msg = str(w[0].message)
    assert "light" in msg and "site: marker" in msg and "velocity actuators" in msg and "partly actuated" in msg
    assert_matches_mujoco(art, mujoco.MjModel.from_xml_path(str(f)))
    assert art.dof_names[6:9] == ("arm:shoulder:x", "arm:shoulder:y", "arm:shoulder:z")
    np.testing.assert_allclose(art.dof_upper[6:9], 1.2)
    assert np.isinf(art.dof_upper[art.dof_names.index("leg:spin")])
    np.testing.assert_allclose(art.dof_damping[6:], 0.3)
    np.testing.assert_allclose(art.dof_armature[6:], 0.02)
    assert not art.geom_contact[2] and art.geom_contact[0]
    # drives: the position servo as it is, the motor with the default gains and its torque limit
    assert [art.body_names[b] for b in art.joint_body] == ["forearm", "leg"]
    assert art.dof_stiffness[art.dof_names.index("forearm:elbow")] == 300
    assert art.dof_drive_damping[art.dof_names.index("forearm:elbow")] == 3
    np.testing.assert_array_equal(art.joint_max_force, [80, 50])
    assert art.dof_stiffness[art.dof_names.index("leg:spin")] == 40000  # the whole part is driven


def test_settotalmass_scales_masses_and_inertias():
    # not compiled by MuJoCo here: it deprecates settotalmass and logs a warning to a file
    text = FEATURES.format(compiler='angle="radian"', **{k: repr(v) for k, v in ANGLES.items()})
    with pytest.warns(MJCFWarning):
        art = parse_mjcf(text)
        scaled = parse_mjcf(text.replace('inertiagrouprange="0 2"', 'inertiagrouprange="0 2" settotalmass="30"'))
    assert scaled.total_mass == pytest.approx(30.0)
    k = 30.0 / art.total_mass
    np.testing.assert_allclose(scaled.body_mass, k * art.body_mass)
    np.testing.assert_allclose(scaled.body_inertia, k * art.body_inertia)
    np.testing.assert_array_equal(scaled.body_com, art.body_com)


BROKEN = {
    "mesh": ('<geom type="sphere" size="0.05" pos="0 0 0.3" mass="2"/>',
             '<geom type="mesh" mesh="m"/>', "<geom>", "mesh"),
    "cylinder": ('<geom type="sphere" size="0.05" pos="0 0 0.3" mass="2"/>',
                 '<geom name="can" type="cylinder" size="0.05 0.1"/>', "<geom name='can'>", "cylinder"),
    "slider": ('<joint name="spin" axis="0 0 1" limited="false"/>',
               '<joint name="slide" type="slide"/>', "<joint name='slide'>", "slide"),
    "tendon": ("</actuator>", '</actuator><tendon><spatial name="t"><site site="marker"/></spatial></tendon>',
               "<spatial name='t'>", "tendon"),
    "equality": ("</actuator>", '</actuator><equality><weld body1="hand"/></equality>', "<weld>", "equality"),
    "fixed root": ("<freejoint/>", "", "<body name='root'>", "free joint"),
    "unknown class": ('class="big" fromto="0 0 0 0 0 -0.4"', 'class="huge" fromto="0 0 0 0 0 -0.4"',
                      "<geom>", "unknown class 'huge'"),
    "bad number": ('mass="0.4"', 'mass="heavy"', "<inertial>", "expected numbers"),
    "massless": ('mass="0.4"', 'mass="0"', "<inertial>", "mass must be positive"),
    "bad XML": ("</worldbody>", "", "line", "not valid XML"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_unsupported_mjcf_errors_name_file_and_element(tmp_path, case):
    old, new, element, word = BROKEN[case]
    text = FEATURES.format(compiler='angle="radian"', **{k: repr(v) for k, v in ANGLES.items()})
    assert old in text
    f = tmp_path / "broken.xml"
    f.write_text(text.replace(old, new, 1))
    with pytest.raises(CharacterError) as e:
        load_mjcf(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: line "), msg
    assert element in msg and word in msg, msg



HOSTILE = {
    # "billion laughs": nested entities that expand to gigabytes
    "entity expansion": '<?xml version="1.0"?>\n<!DOCTYPE mujoco [\n<!ENTITY a "aaaaaaaaaa">\n'
                        + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">\n' for p, c in zip("abcdefgh", "bcdefghi"))
                        + ']>\n<mujoco model="&i;"><worldbody/></mujoco>\n',
    # an external entity: a file of the machine read into the model
    "external entity": '<?xml version="1.0"?>\n<!DOCTYPE mujoco [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
                       '<mujoco model="&x;"><worldbody/></mujoco>\n',
    "external DTD": '<?xml version="1.0"?>\n<!DOCTYPE mujoco SYSTEM "http://example.com/evil.dtd">\n'
                    '<mujoco><worldbody/></mujoco>\n',
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_xml_is_refused_fast_with_a_clear_error(tmp_path, case, capsys):
    from diffwalk.cli import main

    f = tmp_path / "hostile.xml"
    f.write_text(HOSTILE[case])
    with pytest.raises(CharacterError, match=r"line \d+: a DOCTYPE or entity declaration"):  # before any expansion
        load_mjcf(f)
    assert main(["character", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "DOCTYPE" in err and len(err.splitlines()) == 1
