"""What a shooting problem starts from: the character, the simulator model (float64), the
reference at the physics rate, the start state, the standing pose."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..problem import ProblemError


@dataclass
class Setup:
    art: object
    model: object
    playback: object | None
    """diffwalk.learn.playback.Playback of the reference clip at the physics rate (float64)"""
    offset: int
    """the reference's step at the start of the horizon"""
    steps: int
    """physics steps of the horizon"""
    start_q: np.ndarray
    start_qd: np.ndarray
    rest: dict
    """standing pose: body_pos (nb, 3) torch, com (3,) torch"""
    displacement: np.ndarray
    """the reference's root displacement over the horizon (3,) (zeros without one)"""
    notes: list

    def reference_at(self, steps: np.ndarray) -> dict:
        r = self.playback.at(torch.as_tensor(np.asarray(steps) + self.offset))
        return {k: v.double() for k, v in r.items()}


def load_art(prob):
    from ...character import CharacterError, load_character

    name = prob.character
    p = Path(name)
    if not p.is_absolute() and (Path(prob.base_dir) / p).suffix in (".yaml", ".yml", ".xml", ".txt") \
            and (Path(prob.base_dir) / p).exists():
        name = str(Path(prob.base_dir) / p)
    try:
        return load_character(name).with_strength(prob.strength)
    except CharacterError as e:
        raise ProblemError(f"{prob.source}: character: {e}") from None


def _lowest_point(art, q: np.ndarray) -> float:
    from ...character.articulation import contact_points, forward_kinematics

    b, local, r = contact_points(art)
    pos, rot = forward_kinematics(art, q)
    pts = pos[b] + np.einsum("nij,nj->ni", rot[b], local)
    return float((pts[:, 2] - r).min())


def settle(model, q: np.ndarray, targets: np.ndarray, seconds: float = 1.0, hz: float = 75.0, substeps: int = 8):
    """q after ``seconds`` of holding the drive targets (the hinge angles of q) from rest: a
    state at rest on the ground"""
    from ...sim import Simulator

    sim = Simulator(model)
    a, b = model.state(1), model.state(1)
    a.q.assign(q[None])
    a.qd.zero_()
    c = model.control(1)
    tg = np.zeros((1, model.articulation.dof_count))
    tg[0, 6:] = targets
    c.target.assign(tg)
    c.strength.fill_(1.0)
    sim.simulate(a, b, c, 1.0 / hz / substeps, int(round(seconds * hz)) * substeps)
    return b.q.numpy()[0].copy(), b.qd.numpy()[0].copy()


def _pose(art, kind: str) -> np.ndarray:
    """generalized coordinates of a named pose (standing | lying_back), its lowest contact
    point 2 mm above the ground"""
    from scipy.spatial.transform import Rotation

    q = art.rest_q()
    if kind == "lying_back":  # pitched back by 90 degrees: the front faces up
        r = Rotation.from_euler("y", -90, degrees=True) * Rotation.from_quat(q[3:7])
        q[3:7] = r.as_quat()
    q[2] -= _lowest_point(art, q) - 0.002
    return q


def make_setup(prob, log=None) -> Setup:
    from ...sim import Model
    from ...sim.model import SimOptions

    log = log or (lambda m: None)
    notes = []
    art = load_art(prob)
    try:
        opts = SimOptions.from_dict(dict(prob.sim))
    except (TypeError, ValueError) as e:
        raise ProblemError(f"{prob.source}: sim: {e}") from None
    model = Model(art, options=opts, dtype="float64", device="cpu")
    hz = prob.physics_hz
    playback, offset, disp = None, 0, np.zeros(3)
    path = prob.clip_path()
    if path is not None:
        from ...learn.playback import make_playback
        from ...learn.reference import load_reference
        from ...motion.errors import MotionError

        if not path.exists():
            raise ProblemError(f"{prob.source}: reference.clip: no such file {path}")
        try:
            ref, how = load_reference(path, art)
        except MotionError as e:
            raise ProblemError(f"{prob.source}: reference.clip: {e}") from None
        playback = make_playback(ref, art, hz=hz, dtype=torch.float64, episode="loop")
        offset = int(round(prob.reference.phase * playback.frames))
        notes.append(f"reference {path} ({how}); cycle of {playback.frames} physics steps "
                     f"({playback.period:.3f} s)")
    if prob.horizon.cycles is not None:
        steps = int(round(prob.horizon.cycles * playback.frames))
    else:
        steps = int(round(prob.horizon.seconds * hz))
    steps = max(1, steps)
    if playback is not None:
        r = playback.at(torch.as_tensor([offset, offset + steps]))
        disp = (r["q"][1, :3] - r["q"][0, :3]).double().numpy()
    # the standing pose at rest (for final_pose and the standing start)
    q_stand = _pose(art, "standing")
    q_stand, _ = settle(model, q_stand, q_stand[7:], 1.0, hz, prob.substeps)
    from ...sim.torch_bridge import TorchKinematics

    kin = TorchKinematics(art, dtype=torch.float64)
    k = kin(torch.as_tensor(q_stand)[None])
    mass = torch.tensor(np.array(art.body_mass, dtype=float))
    rest = {"body_pos": k["body_pos"][0], "com": (k["com_pos"][0] * mass[:, None]).sum(0) / mass.sum(),
            "q": q_stand}
    src = prob.start.source
    if src == "reference":
        r = playback.at(torch.as_tensor([offset]))
        q0, qd0 = r["q"][0].double().numpy(), r["qd"][0].double().numpy()
    elif src == "standing":
        q0, qd0 = q_stand, np.zeros(art.dof_count)
    else:
        q0 = _pose(art, src)
        q0, qd0 = settle(model, q0, q0[7:], 1.5, hz, prob.substeps)
        qd0 = np.zeros(art.dof_count)
    if not np.all(np.isfinite(q0)):
        raise ProblemError(f"{prob.source}: start.source: {src}: the settled start state is not finite")
    log(f"{art.name} ({art.strength} strength), {steps} physics steps at {hz:g} Hz ({steps / hz:.3f} s), "
        f"start: {src}")
    return Setup(art=art, model=model, playback=playback, offset=offset, steps=steps, start_q=np.asarray(q0, float),
                 start_qd=np.asarray(qd0, float), rest=rest, displacement=disp, notes=notes)
