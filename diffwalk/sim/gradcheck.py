"""Gradient regression: tape gradients of the simulator against central finite differences.

Each case rolls out the walker in float64 for a horizon of control steps (one control step is
one 75 Hz physics step of 8 substeps, the rate at which the thesis applies actions), with
ground contact, and compares projected Jacobians ``P J V`` of ``M`` scalar losses (random
weightings of the states at every control step) with respect to one input group:

- ``controls``: drive targets of every driven axis at every step,
- ``strength``: drive strengths of every joint at every step,
- ``state``: initial coordinates (root position, hinge angles) and velocities,
- ``mass``: the body masses (model parameters),
- ``gains``: drive stiffness and damping (model parameters),

along ``K`` random directions ``V`` (directional central differences). A "substep" case takes
the full Jacobian of one substep. Reported per case: cosine similarity and largest relative
error between the analytic and finite-difference matrices, the norm of the analytic gradient
and the count of NaN/Inf values in states and gradients.

Terrain cases (``terrain_cases``) run the same problems on a heightfield
(``diffwalk.sim.terrain``): ``walker_slope`` stands (weak drives) on a 5 degree incline
rising across the walker's path, ``walker_rough`` marches in place on smooth noise of +-3 cm.

``diffwalk gradcheck [--format json]`` runs the cases, the terrain cases (``--no-terrain``:
not) and a stress test (random rollouts in float32 with perturbed start poses and random
actions, checked for NaN/Inf).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import warp as wp

from ..character import load_character
from .model import Model, Scratch, Simulator, Tape
from .rollout import PHYSICS_HZ, Rollout

SUBSTEPS = 8
COSINE_MIN = 0.999
"""a case passes with cosine >= COSINE_MIN, max_rel_err <= its tolerance and no NaN/Inf"""
GROUPS = ("controls", "strength", "state", "mass", "gains")


@dataclass
class CaseResult:
    name: str
    horizon: int
    cosine: float
    max_rel_err: float
    grad_norm: float
    nan_count: int
    tolerance: float
    passed: bool
    seconds: float


@wp.kernel
def _accumulate_loss(q: wp.array2d(dtype=wp.float64), qd: wp.array2d(dtype=wp.float64),
                     wq: wp.array2d(dtype=wp.float64), wqd: wp.array2d(dtype=wp.float64),
                     loss: wp.array(dtype=wp.float64)):
    # loss[m] += sum_w,i wq[m, i] q[w, i] + wqd[m, i] qd[w, i]
    m, w = wp.tid()
    s = wp.float64(0.0)
    for i in range(q.shape[1]):
        s += wq[m, i] * q[w, i]
    for i in range(qd.shape[1]):
        s += wqd[m, i] * qd[w, i]
    wp.atomic_add(loss, m, s)


def stepping_targets(art, steps: int, dt: float, period: float = 0.8) -> np.ndarray:
    """Marching in place: hips and knees flex alternately. Shape (steps, nv) [rad]."""
    tg = np.zeros((steps, art.dof_count))
    names = art.dof_names
    t = (np.arange(steps) + 1) * dt
    for side, phase in (("l", 0.0), ("r", 0.5)):
        lift = 0.5 * (1 - np.cos(2 * np.pi * (t / period + phase)))
        for d, n in enumerate(names):
            if n == f"thigh_{side}:y":
                tg[:, d] = -0.7 * lift
            elif n == f"shin_{side}:y":
                tg[:, d] = 1.2 * lift
            elif n == f"foot_{side}:y":
                tg[:, d] = -0.3 * lift
    return tg


class Problem:
    """One rollout configuration whose losses can be evaluated at perturbed inputs."""

    def __init__(self, model: Model, horizon: int, base_targets: np.ndarray, q0: np.ndarray, qd0: np.ndarray,
                 n_losses: int, rng: np.random.Generator, strength: np.ndarray | None = None):
        self.model = model
        self.sim = Simulator(model)
        self.horizon = horizon
        self.dt = 1.0 / PHYSICS_HZ
        self.base = {
            "controls": base_targets[:horizon].copy(),
            "strength": (np.ones((horizon, max(model.joint_count, 1))) if strength is None
                         else strength[:horizon].copy()),
            "state": np.concatenate([q0, qd0]),
            "mass": model.articulation.body_mass.copy(),
            "gains": np.concatenate([model.articulation.dof_stiffness, model.articulation.dof_drive_damping]),
        }
        nq, nv = model.coord_count, model.dof_count
        self.wq = rng.normal(size=(n_losses, nq)) / np.sqrt(horizon)
        self.wqd = rng.normal(size=(n_losses, nv)) * 0.01 / np.sqrt(horizon)
        self.n_losses = n_losses
        art = model.articulation
        driven = art.dof_joint >= 0
        # which entries of each group are free inputs (the others are not used by the dynamics)
        self.mask = {
            "controls": np.broadcast_to(driven, (horizon, nv)).copy(),
            "strength": np.ones((horizon, max(model.joint_count, 1)), bool),
            "state": np.concatenate([np.r_[[True] * 3, [False] * 4, [True] * (nq - 7)], np.ones(nv, bool)]),
            "mass": np.ones(art.body_count, bool),
            "gains": np.concatenate([driven, driven]),
        }
        self.scale = {"controls": 1.0, "strength": 0.5, "state": 0.1, "mass": 5.0, "gains": 1e4}

    def _apply(self, inputs: dict, rollout: Rollout) -> None:
        m = self.model
        nq = m.coord_count
        st = inputs["state"]
        rollout.initial.q.assign(st[None, :nq])
        rollout.initial.qd.assign(st[None, nq:])
        for t, c in enumerate(rollout.controls):
            c.target.assign(inputs["controls"][t][None])
            c.strength.assign(inputs["strength"][t][None])
        m.body_mass.assign(inputs["mass"])
        nv = m.dof_count
        m.dof_stiffness.assign(inputs["gains"][:nv])
        m.dof_drive_damping.assign(inputs["gains"][nv:])

    def losses(self, inputs: dict, rollout: Rollout | None = None) -> np.ndarray:
        r = rollout or Rollout(self.sim, 1, self.horizon, SUBSTEPS, self.dt, requires_grad=False)
        self._apply(inputs, r)
        loss = wp.zeros(self.n_losses, dtype=wp.float64, requires_grad=r.requires_grad)
        wq = wp.array(self.wq, dtype=wp.float64)
        wqd = wp.array(self.wqd, dtype=wp.float64)
        for t in range(self.horizon):
            r.run(t, t + 1)
            s = r.state_at(t + 1)
            wp.launch(_accumulate_loss, dim=(self.n_losses, 1), inputs=[s.q, s.qd, wq, wqd, loss])
        self._last_loss = loss
        return loss.numpy()

    def gradients(self) -> tuple[dict, int]:
        """analytic gradients of every loss w.r.t. every group: {group: (M, *shape)}, NaN count"""
        m = self.model
        r = Rollout(self.sim, 1, self.horizon, SUBSTEPS, self.dt, requires_grad=True)
        tape = Tape()
        with tape:
            self.losses(self.base, r)
        loss = self._last_loss
        nan = int(sum(np.count_nonzero(~np.isfinite(s.q.numpy())) for s in r.states))
        out = {g: [] for g in GROUPS}
        nq = m.coord_count
        for k in range(self.n_losses):
            seed = np.zeros(self.n_losses)
            seed[k] = 1.0
            tape.backward(grads={loss: wp.array(seed, dtype=wp.float64)})
            out["controls"].append(np.stack([c.target.grad.numpy()[0] for c in r.controls]))
            out["strength"].append(np.stack([c.strength.grad.numpy()[0] for c in r.controls]))
            out["state"].append(np.concatenate([r.initial.q.grad.numpy()[0], r.initial.qd.grad.numpy()[0]]))
            out["mass"].append(m.body_mass.grad.numpy().copy())
            out["gains"].append(np.concatenate([m.dof_stiffness.grad.numpy(), m.dof_drive_damping.grad.numpy()]))
            tape.zero()
        grads = {g: np.stack(v) for g, v in out.items()}
        for g in GROUPS:
            grads[g] = grads[g] * self.mask[g][None]
            nan += int(np.count_nonzero(~np.isfinite(grads[g])))
        _ = nq
        return grads, nan

    def directional_fd(self, group: str, V: np.ndarray, eps: float) -> np.ndarray:
        """(M, K) central differences of the losses along directions V (K, *shape)"""
        cols = []
        for v in V:
            plus = {g: x.copy() for g, x in self.base.items()}
            minus = {g: x.copy() for g, x in self.base.items()}
            plus[group] = plus[group] + eps * v
            minus[group] = minus[group] - eps * v
            cols.append((self.losses(plus) - self.losses(minus)) / (2 * eps))
        self._apply(self.base, Rollout(self.sim, 1, 0, SUBSTEPS, self.dt, requires_grad=False))
        return np.stack(cols, axis=1)


def compare(analytic: np.ndarray, fd: np.ndarray) -> tuple[float, float]:
    a, f = analytic.ravel(), fd.ravel()
    na, nf = np.linalg.norm(a), np.linalg.norm(f)
    if na == 0 and nf == 0:
        return 1.0, 0.0
    cos = float(a @ f / (na * nf + 1e-300))
    rel = float(np.max(np.abs(a - f)) / (np.max(np.abs(f)) + 1e-300))
    return cos, rel


def run_case(problem: Problem, name: str, groups=GROUPS, directions: int = 6, seed: int = 0,
             tolerance: float = 1e-3) -> list[CaseResult]:
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    grads, nan = problem.gradients()
    t_grad = time.perf_counter() - t0
    results = []
    for g in groups:
        t1 = time.perf_counter()
        mask = problem.mask[g]
        n_free = int(mask.sum())
        if n_free <= directions:
            V = np.zeros((n_free,) + mask.shape)
            idx = np.argwhere(mask)
            for k, ix in enumerate(idx):
                V[(k,) + tuple(ix)] = 1.0
        else:
            V = rng.normal(size=(directions,) + mask.shape) * mask[None]
            V /= np.linalg.norm(V.reshape(len(V), -1), axis=1).reshape((-1,) + (1,) * mask.ndim)
        V = V * problem.scale[g]
        eps = 1e-6
        fd = problem.directional_fd(g, V, eps)
        an = grads[g].reshape(len(grads[g]), -1) @ V.reshape(len(V), -1).T
        cos, rel = compare(an, fd)
        gnorm = float(np.linalg.norm(grads[g][0]))
        ok = cos >= COSINE_MIN and rel <= tolerance and nan == 0
        results.append(CaseResult(f"{name}/{g}", problem.horizon, cos, rel, gnorm, nan, tolerance, ok,
                                  round(time.perf_counter() - t1 + t_grad / len(groups), 3)))
    return results


def substep_case(model: Model, q0: np.ndarray, qd0: np.ndarray, target: np.ndarray,
                 tolerance: float = 1e-5) -> CaseResult:
    """Full Jacobian of one substep of (q, qd) w.r.t. (q, qd, target, strength, mass)."""
    t0 = time.perf_counter()
    sim = Simulator(model)
    h = 1.0 / PHYSICS_HZ / SUBSTEPS
    nq, nv, nj, nb = model.coord_count, model.dof_count, max(model.joint_count, 1), model.body_count
    art = model.articulation

    def forward(x, rg=False):
        s_in = model.state(1, requires_grad=rg)
        s_out = model.state(1, requires_grad=rg)
        c = model.control(1, requires_grad=rg)
        s_in.q.assign(x[None, :nq])
        s_in.qd.assign(x[None, nq:nq + nv])
        c.target.assign(x[None, nq + nv:nq + 2 * nv])
        c.strength.assign(x[None, nq + 2 * nv:nq + 2 * nv + nj])
        model.body_mass.assign(x[nq + 2 * nv + nj:])
        sim.step(s_in, s_out, c, h, scratch=Scratch(model, 1, True) if rg else None)
        return s_in, s_out, c

    x0 = np.concatenate([q0, qd0, target, np.ones(nj), art.body_mass])
    tape = Tape()
    with tape:
        s_in, s_out, c = forward(x0, True)
    rows = []
    for k in range(nq + nv):
        gq = np.zeros((1, nq))
        gqd = np.zeros((1, nv))
        (gq if k < nq else gqd)[0, k if k < nq else k - nq] = 1.0
        tape.backward(grads={s_out.q: wp.array(gq, dtype=wp.float64), s_out.qd: wp.array(gqd, dtype=wp.float64)})
        rows.append(np.concatenate([s_in.q.grad.numpy()[0], s_in.qd.grad.numpy()[0], c.target.grad.numpy()[0],
                                    c.strength.grad.numpy()[0], model.body_mass.grad.numpy()]))
        tape.zero()
    J = np.array(rows)
    free = np.concatenate([np.r_[[True] * 3, [False] * 4, [True] * (nq - 7)], np.ones(nv, bool),
                           art.dof_joint >= 0, np.ones(nj, bool), np.ones(nb, bool)])
    eps = 1e-7
    Jfd = np.zeros_like(J)
    for i in np.nonzero(free)[0]:
        xp, xm = x0.copy(), x0.copy()
        xp[i] += eps
        xm[i] -= eps
        _, op, _ = forward(xp)
        _, om, _ = forward(xm)
        Jfd[:, i] = (np.concatenate([op.q.numpy()[0], op.qd.numpy()[0]])
                     - np.concatenate([om.q.numpy()[0], om.qd.numpy()[0]])) / (2 * eps)
    model.body_mass.assign(art.body_mass)
    J = J * free[None]
    cos, rel = compare(J, Jfd)
    nan = int(np.count_nonzero(~np.isfinite(J)))
    ok = cos >= COSINE_MIN and rel <= tolerance and nan == 0
    return CaseResult("walker_standing/substep/full_jacobian", 0, cos, rel, float(np.linalg.norm(J)), nan,
                      tolerance, ok, round(time.perf_counter() - t0, 3))


def stress(character: str = "walker", rollouts: int = 1000, steps: int = 60, batch: int = 250, seed: int = 0
           ) -> CaseResult:
    """Random rollouts in float32 (perturbed start poses, random actions): NaN/Inf in states and
    gradients of a loss on the final state w.r.t. actions and the initial state."""
    t0 = time.perf_counter()
    art = load_character(character)
    model = Model(art, dtype="float32")
    sim = Simulator(model)
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(art.dof_lower), art.dof_lower, 0.0)
    hi = np.where(np.isfinite(art.dof_upper), art.dof_upper, 0.0)
    nan = 0
    gn = []
    done = 0
    while done < rollouts:
        W = min(batch, rollouts - done)
        r = Rollout(sim, W, steps, SUBSTEPS, 1.0 / PHYSICS_HZ, requires_grad=True)
        q0 = np.tile(art.rest_q(), (W, 1))
        q0[:, 7:] += rng.uniform(-0.15, 0.15, size=(W, art.hinge_count))
        q0[:, 7:] = np.clip(q0[:, 7:], lo[6:], hi[6:])
        q0[:, 2] += rng.uniform(0.0, 0.05, size=W)
        r.initial.q.assign(q0.astype(np.float32))
        r.initial.qd.assign(rng.normal(scale=0.3, size=(W, art.dof_count)).astype(np.float32))
        for c in r.controls:
            a = rng.uniform(-1, 1, size=(W, art.dof_count))
            c.target.assign((lo + (a + 1) / 2 * (hi - lo)).astype(np.float32))
            c.strength.assign(rng.uniform(0, 1, size=(W, max(art.joint_count, 1))).astype(np.float32))
        tape = Tape()
        with tape:
            r.run()
        qf = r.final.q.numpy()
        nan += int(np.count_nonzero(~np.isfinite(qf))) + int(np.count_nonzero(~np.isfinite(r.final.qd.numpy())))
        gq = np.zeros(qf.shape, np.float32)
        gq[:, 2] = 1.0  # d(root height) / d(inputs)
        tape.backward(grads={r.final.q: wp.array(gq, dtype=wp.float32)})
        g = [c.target.grad.numpy() for c in r.controls] + [r.initial.q.grad.numpy(), r.initial.qd.grad.numpy()]
        nan += sum(int(np.count_nonzero(~np.isfinite(x))) for x in g)
        gn.append(float(np.sqrt(sum(float((x.astype(np.float64) ** 2).sum()) for x in g)) / np.sqrt(W)))
        tape.reset()
        del r, tape
        done += W
    return CaseResult(f"{character}_stress/{rollouts}_random_rollouts", steps, float("nan"), float("nan"),
                      float(np.mean(gn)), nan, 0.0, nan == 0, round(time.perf_counter() - t0, 3))


def default_cases(horizons=(1, 8, 32, 60), directions: int = 6, seed: int = 0) -> list[CaseResult]:
    art = load_character("walker")
    model = Model(art, dtype="float64", requires_grad=True)
    rng = np.random.default_rng(seed)
    results = []
    q_rest = art.rest_q()
    q_rest[2] -= 0.001  # settled onto the ground
    rest_targets = np.zeros((max(horizons), art.dof_count))
    jitter = rng.uniform(-0.05, 0.05, size=art.hinge_count)
    q_stand = q_rest.copy()
    q_stand[7:] += jitter * (art.dof_joint[6:] >= 0)
    results.append(substep_case(model, q_stand, rng.normal(scale=0.1, size=art.dof_count),
                                rng.uniform(-0.1, 0.1, size=art.dof_count)))
    step_targets = stepping_targets(art, max(horizons), 1.0 / PHYSICS_HZ)
    for h in horizons:
        # weak drives, so that the force limit is active and strength gradients are not ~0
        weak = rng.uniform(0.005, 0.05, size=(max(horizons), max(art.joint_count, 1)))
        p = Problem(model, h, rest_targets + rng.uniform(-0.05, 0.05, size=rest_targets.shape), q_stand,
                    np.zeros(art.dof_count), 3, rng, strength=weak)
        results += run_case(p, f"walker_standing/h{h}", directions=directions, seed=seed,
                            tolerance=1e-3 if h <= 8 else 1e-2)
        p = Problem(model, h, step_targets, q_rest, np.zeros(art.dof_count), 3, rng)
        results += run_case(p, f"walker_stepping/h{h}", directions=directions, seed=seed,
                            tolerance=1e-3 if h <= 8 else 1e-2)
    return results


def terrain_cases(horizons=(1, 8, 32, 60), directions: int = 6, seed: int = 0) -> list[CaseResult]:
    """the standing and stepping problems on terrain (see the module docstring)"""
    from .terrain import Terrain, place_on

    art = load_character("walker")
    rng = np.random.default_rng(seed + 1)
    slope = Terrain.generate(slope_deg=5.0, direction_deg=90.0, size_m=(4.0, 4.0), origin_m=(-2.0, -2.0),
                             pixel_m=0.1)
    rough = Terrain.generate(rough_m=0.03, feature_m=0.4, seed=seed, size_m=(4.0, 4.0), origin_m=(-2.0, -2.0),
                             pixel_m=0.05, flat_start_m=-10.0)
    results = []
    rest_targets = np.zeros((max(horizons), art.dof_count))
    step_targets = stepping_targets(art, max(horizons), 1.0 / PHYSICS_HZ)
    for name, terrain in (("walker_slope", slope), ("walker_rough", rough)):
        model = Model(art, dtype="float64", requires_grad=True, terrain=terrain)
        q0 = place_on(terrain, art, art.rest_q(), clearance=0.0005)
        for h in horizons:
            if name == "walker_slope":
                weak = rng.uniform(0.005, 0.05, size=(max(horizons), max(art.joint_count, 1)))
                p = Problem(model, h, rest_targets + rng.uniform(-0.05, 0.05, size=rest_targets.shape), q0,
                            np.zeros(art.dof_count), 3, rng, strength=weak)
            else:
                p = Problem(model, h, step_targets, q0, np.zeros(art.dof_count), 3, rng)
            results += run_case(p, f"{name}/h{h}", directions=directions, seed=seed,
                                tolerance=1e-3 if h <= 8 else 1e-2)
    return results


def add_arguments(parser) -> None:
    parser.add_argument("--format", choices=("text", "json"), default="text", help="output format")
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 8, 32, 60],
                        help="rollout horizons in control steps (75 Hz, 8 substeps each)")
    parser.add_argument("--directions", type=int, default=6, help="random directions per input group")
    parser.add_argument("--stress-rollouts", type=int, default=1000,
                        help="random float32 rollouts checked for NaN/Inf (0: skip)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random states, actions and stress rollouts")
    parser.add_argument("--no-terrain", action="store_true", help="skip the cases on terrain (slope, rough ground)")
    parser.add_argument("--device", default="cpu",
                        help="Warp device the simulator runs on (cpu, cuda:0); finite differences run there too")


def run(args) -> int:
    wp.config.log_level = wp.LOG_WARNING
    t0 = time.perf_counter()
    try:
        device = wp.get_device(args.device)
    except Exception as e:  # noqa: BLE001 - Warp raises RuntimeError/ValueError for unknown devices
        print(f"diffwalk gradcheck: unknown device {args.device!r}: {e}", file=sys.stderr)
        return 2
    with wp.ScopedDevice(device):
        results = default_cases(tuple(args.horizons), args.directions, args.seed)
        if not args.no_terrain:
            results += terrain_cases(tuple(args.horizons), args.directions, args.seed)
        if args.stress_rollouts > 0:
            results.append(stress(rollouts=args.stress_rollouts, steps=max(args.horizons), seed=args.seed))
    passed = all(r.passed for r in results)
    if args.format == "json":
        out = {"cases": [{k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                          for k, v in asdict(r).items()} for r in results],
               "passed": passed, "device": str(device), "seconds": round(time.perf_counter() - t0, 2)}
        print(json.dumps(out, indent=1))
    else:
        print(f"{'case':48s} {'horizon':>7s} {'cosine':>12s} {'max_rel_err':>11s} {'grad_norm':>10s} {'nan':>4s}")
        for r in results:
            print(f"{r.name:48s} {r.horizon:7d} {r.cosine:12.9f} {r.max_rel_err:11.2e} {r.grad_norm:10.3e} "
                  f"{r.nan_count:4d} {'ok' if r.passed else 'FAIL'}")
        print(f"{'passed' if passed else 'FAILED'} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0 if passed else 1
