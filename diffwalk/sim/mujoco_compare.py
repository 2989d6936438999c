"""Cross-check of the simulator against MuJoCo on the same character exported to MJCF.

- dynamics terms: mass matrix and bias forces at random states (float64),
- trajectories without contact: passive (free fall with spinning, limbs swinging under
  gravity and joint damping) at the same timestep with MuJoCo's Euler integrator, and with
  drives at a small timestep where both converge to the same continuous motion,
- outcomes with ground contact: standing on drives and falling without them, on the plane
  and on a terrain (``compare_contact(..., terrain=)``: MuJoCo gets an ``<hfield>`` of the
  terrain's grid, the character starts on it with its lowest point touching).

How the contact models differ: diffwalk's ground contact is a smooth penalty (a softplus
spring of 1e5 N/m per contact sphere or box corner, Hunt-Crossley damping, regularised
Coulomb friction, all linearly implicit); MuJoCo's is a soft constraint solved by its
optimiser (solref/solimp, pyramidal friction cones, exact stick). Penetration, impact
restitution and sticking differ in the millimetres and milliseconds; the outcome of a
rollout (standing height, where the fallen body lies) agrees.

``python -m diffwalk.sim.mujoco_compare`` prints the numbers.
"""

from __future__ import annotations

import json

import numpy as np

from ..character import Articulation, load_character
from ..character.mjcf import export_mjcf
from .model import Model, SimOptions, Simulator
from .terms import dynamics_terms, passive_articulation


def to_mujoco_qpos(q: np.ndarray) -> np.ndarray:
    """diffwalk q (pos, quat xyzw, hinges) -> MuJoCo qpos (pos, quat wxyz, hinges)"""
    return np.concatenate([q[..., :3], q[..., 6:7], q[..., 3:6], q[..., 7:]], axis=-1)


def from_mujoco_qpos(qpos: np.ndarray) -> np.ndarray:
    return np.concatenate([qpos[..., :3], qpos[..., 4:7], qpos[..., 3:4], qpos[..., 7:]], axis=-1)


def random_state(art: Articulation, rng: np.random.Generator, speed: float = 1.0):
    q = art.rest_q()
    q[:3] += rng.normal(size=3)
    r = rng.normal(size=4)
    q[3:7] = r / np.linalg.norm(r)
    q[7:] = rng.uniform(art.dof_lower[6:], art.dof_upper[6:])
    return q, rng.normal(size=art.dof_count) * speed


def compare_terms(art: Articulation, states: int = 20, seed: int = 0) -> dict:
    import mujoco

    mm = mujoco.MjModel.from_xml_string(export_mjcf(passive_articulation(art), floor=False))
    md = mujoco.MjData(mm)
    rng = np.random.default_rng(seed)
    err_m, err_b = 0.0, 0.0
    for _ in range(states):
        q, qd = random_state(art, rng)
        M, c = dynamics_terms(art, q, qd)
        md.qpos[:] = to_mujoco_qpos(q)
        md.qvel[:] = qd
        mujoco.mj_forward(mm, md)
        Mm = np.zeros((mm.nv, mm.nv))
        mujoco.mj_fullM(mm, md, Mm)
        err_m = max(err_m, float(np.abs(M - Mm).max() / np.abs(Mm).max()))
        err_b = max(err_b, float(np.abs(c - md.qfrc_bias).max() / np.abs(md.qfrc_bias).max()))
    return {"states": states, "mass_matrix_rel_err": err_m, "bias_rel_err": err_b}


def unlimited(art: Articulation) -> Articulation:
    """the character without joint limits (MuJoCo's limits are constraints, ours springs)"""
    return art.replace(dof_lower=np.full(art.dof_count, -np.inf), dof_upper=np.full(art.dof_count, np.inf))


def _ours(art: Articulation, q0, qd0, h: float, steps: int, targets=None, options=None, strength=1.0,
          record_every: int | None = None, terrain=None):
    model = Model(art, options=options, dtype="float64", terrain=terrain)
    sim = Simulator(model)
    a, b = model.state(1), model.state(1)
    a.q.assign(q0[None])
    a.qd.assign(qd0[None])
    c = model.control(1)
    c.strength.fill_(strength)
    if targets is not None:
        c.target.assign(targets[None])
    out = []
    every = record_every or steps
    done = 0
    while done < steps:
        n = min(every, steps - done)
        sim.simulate(a, b, c, h, n)
        a, b = b, a
        done += n
        out.append(a.q.numpy()[0].copy())
    return np.array(out), a


def _mujoco(xml: str, q0, qd0, steps: int, ctrl=None, record_every: int | None = None):
    import mujoco

    mm = mujoco.MjModel.from_xml_string(xml)
    md = mujoco.MjData(mm)
    md.qpos[:] = to_mujoco_qpos(q0)
    md.qvel[:] = qd0
    if ctrl is not None:
        md.ctrl[:] = ctrl
    out = []
    every = record_every or steps
    for i in range(steps):
        mujoco.mj_step(mm, md)
        if (i + 1) % every == 0:
            out.append(from_mujoco_qpos(md.qpos.copy()))
    return np.array(out), md


def compare_passive(art: Articulation, seconds: float = 1.0, h: float = 1.0 / 600.0, seed: int = 0,
                    damping: float = 2.0) -> dict:
    """free fall with spinning and limbs swinging under gravity and joint damping, no contact"""
    a = unlimited(art)
    a = passive_articulation(a).replace(dof_damping=np.r_[np.zeros(6), np.full(a.dof_count - 6, damping)])
    rng = np.random.default_rng(seed)
    q0, _ = random_state(art, rng)
    qd0 = np.zeros(art.dof_count)
    qd0[:3] = rng.normal(size=3)
    qd0[3:6] = rng.normal(size=3) * 3.0  # spinning
    qd0[6:] = rng.normal(size=art.dof_count - 6)
    steps = int(round(seconds / h))
    opts = SimOptions(contact=False, limit_stiffness=0.0, limit_damping=0.0)
    ours, _ = _ours(a, q0, qd0, h, steps, options=opts, strength=0.0, record_every=steps // 10)
    mj, _ = _mujoco(export_mjcf(a, floor=False, timestep=h, integrator="Euler"), q0, qd0, steps,
                    record_every=steps // 10)
    return {"seconds": seconds, "timestep": h, "max_abs_err": _qerr(ours, mj)}


def _qerr(a: np.ndarray, b: np.ndarray) -> float:
    """largest difference of positions [m] and angles [rad] (quaternion sign-safe)"""
    pos = np.abs(a[:, :3] - b[:, :3]).max()
    dots = np.abs(np.sum(a[:, 3:7] * b[:, 3:7], axis=1)).clip(0, 1)
    rot = (2 * np.arccos(dots)).max()
    hinge = np.abs(a[:, 7:] - b[:, 7:]).max() if a.shape[1] > 7 else 0.0
    return float(max(pos, rot, hinge))


def compare_drives(art: Articulation, seconds: float = 1.0, h: float = 1e-4, seed: int = 0) -> dict:
    """drives toward random targets, no contact, no gravity-free tricks: both at a small timestep"""
    a = unlimited(art).replace(joint_max_force=np.full(art.joint_count, 1e12))
    rng = np.random.default_rng(seed)
    q0, _ = random_state(art, rng)
    qd0 = np.zeros(art.dof_count)
    qd0[:6] = rng.normal(size=6)
    qd0[6:] = rng.normal(size=art.dof_count - 6)
    targets = np.zeros(art.dof_count)
    targets[6:] = rng.uniform(art.dof_lower[6:], art.dof_upper[6:])
    steps = int(round(seconds / h))
    opts = SimOptions(contact=False, limit_stiffness=0.0, limit_damping=0.0)
    ours, _ = _ours(a, q0, qd0, h, steps, targets=targets, options=opts, record_every=steps // 10)
    driven = np.nonzero(art.dof_joint >= 0)[0]
    mj, _ = _mujoco(export_mjcf(a, floor=False, timestep=h, integrator="Euler", drives="position"), q0, qd0,
                    steps, ctrl=targets[driven], record_every=steps // 10)
    return {"seconds": seconds, "timestep": h, "max_abs_err": _qerr(ours, mj)}


def compare_contact(art: Articulation, scenario: str, seconds: float = 2.0, h: float = 1.0 / 600.0,
                    h_mujoco: float = 5e-4, terrain=None) -> dict:
    """standing on drives, or falling without them (pushed backwards): root heights after
    ``seconds``, on the plane z = 0 or on ``terrain`` (a Terrain; then also the root's height
    above the ground under it and the horizontal distance of the two roots)"""
    q0 = art.rest_q()
    if terrain is not None:
        from .terrain import place_on

        q0 = place_on(terrain, art, q0)
    qd0 = np.zeros(art.dof_count)
    if scenario == "standing":
        strength, drives, ctrl = 1.0, "position", np.zeros(int(np.count_nonzero(art.dof_joint >= 0)))
    elif scenario == "falling":
        strength, drives, ctrl = 0.0, "none", None
        qd0[4] = -1.0  # tipping backwards about the left axis
    else:
        raise ValueError(f"scenario must be 'standing' or 'falling', got {scenario!r}")
    ours, st = _ours(art, q0, qd0, h, int(round(seconds / h)), strength=strength, terrain=terrain)
    mj, md = _mujoco(export_mjcf(art, timestep=h_mujoco, integrator="implicitfast", drives=drives, terrain=terrain),
                     q0, qd0, int(round(seconds / h_mujoco)), ctrl=ctrl)
    z_ours, z_mj = float(ours[-1, 2]), float(mj[-1, 2])
    out = {"scenario": scenario, "seconds": seconds, "root_height_ours": z_ours, "root_height_mujoco": z_mj,
           "difference_m": abs(z_ours - z_mj)}
    if terrain is not None:
        g_ours = float(terrain.height(ours[-1, 0], ours[-1, 1]))
        out.update(terrain=terrain.source, root_above_ground_ours=z_ours - g_ours,
                   root_above_ground_mujoco=z_mj - float(terrain.height(mj[-1, 0], mj[-1, 1])),
                   horizontal_distance_m=float(np.linalg.norm(ours[-1, :2] - mj[-1, :2])))
    return out


def comparison_terrains() -> dict:
    """the terrains of the hfield cross-check, 4 m x 4 m around the start, sampled every 2 cm
    (there MuJoCo's piecewise-linear heightfield and diffwalk's bicubic one differ by well under
    0.1 mm): ``bumps``, smooth noise of +-2 cm with features of about 1.5 m (seed 0), and
    ``plateau``, a level disc 10 cm high of radius 0.7 m falling smoothly to 0 at 1.5 m"""
    from .terrain import Terrain

    x = np.arange(-2.0, 2.0 + 1e-9, 0.02)
    r = np.hypot(*np.meshgrid(x, x))
    u = np.clip((r - 0.7) / 0.8, 0.0, 1.0)
    return {
        "bumps": Terrain.generate(rough_m=0.02, feature_m=1.5, seed=0, size_m=(4.0, 4.0), origin_m=(-2.0, -2.0),
                                  pixel_m=0.02, flat_start_m=-10.0),
        "plateau": Terrain(0.1 * (1.0 - u * u * (3.0 - 2.0 * u)), 0.02, 0.02, -2.0, -2.0, source="plateau"),
    }


def main() -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    out = {}
    terrains = comparison_terrains()
    for name in ("walker", "ybot", "humanoid3d"):
        art = load_character(name)
        out[name] = {
            "terms": compare_terms(art),
            "passive": compare_passive(art),
            "drives": compare_drives(art),
            "standing": compare_contact(art, "standing"),
            "falling": compare_contact(art, "falling"),
        }
        for tname, t in terrains.items():
            for scenario in ("standing", "falling"):
                out[name][f"{scenario}_{tname}"] = compare_contact(art, scenario, terrain=t)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
