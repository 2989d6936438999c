"""Benchmarks. ``diffwalk bench sim``: simulator speed beside MuJoCo on the same model.

Scenario: the character (default ``walker``) standing on its drives, ground contact active,
every world starting at the rest pose with its own small random drive-target offsets (a
seed makes them reproducible), passed as one Control per control step. Control at 75 Hz
held for 8 substeps (timestep 1/600 s), float32 for Warp. For each world count (default 1,
64, 1024) one run measures, side by side:

- ``warp_substeps_per_s``: ``Simulator.simulate`` (all substeps of a control step in one
  launch, two States reused), the production non-differentiable path;
- ``warp_step_substeps_per_s``: ``Simulator.step`` once per substep on a ``diffwalk.sim.Tape`` through a
  :class:`~diffwalk.sim.rollout.Rollout` (one State and Scratch per substep), the forward of
  the differentiable path; the Rollout is made once and run at every repeat, so from the
  second repeat on each substep replays the launches it recorded (as a training loop's
  rollouts do);
- ``warp_grad_substeps_per_s``: that same rollout recorded on the tape plus
  ``tape.backward`` of a scalar loss (sum of the final root heights), timed together;
- ``mujoco_substeps_per_s``: MuJoCo on :func:`~diffwalk.character.mjcf.export_mjcf` of the
  same character (position actuators, drive damper folded into joint damping, Euler
  integrator -- implicit in joint damping, so stable at 1/600 s) through
  ``mujoco.rollout.rollout``, MuJoCo's fastest CPU path (C loop over ``mj_step``, no Python
  per step), with ``--threads`` MjData (default 1: one core, like Warp on the CPU).

Ratios: ``ratio_vs_mujoco`` = warp_substeps_per_s / mujoco_substeps_per_s (simulate path);
``grad_over_forward`` = time of forward+backward / time of the same differentiable forward
(``sim.step`` on the tape), for the same substeps; ``grad_over_simulate`` the same time over
that of the ``simulate`` path.

Contacts differ (see :mod:`diffwalk.sim.mujoco_compare`): diffwalk evaluates a smooth
penalty force (softplus spring, Hunt-Crossley damping, regularised Coulomb friction) at
every contact sphere and box corner of the character every substep, no broadphase;
MuJoCo collides the geoms with the plane and solves the active contacts as soft
constraints with its optimiser (Newton solver, pyramidal friction cones), in float64.

Timing: ``time.perf_counter`` around launches closed by ``wp.synchronize_device``; kernels
are compiled (warm-up) before any timing; the measurements run round-robin, each repeated
at least ``--min-repeats`` times and for ``--min-time`` seconds, and the median is reported.
Warp on the CPU runs a launch on one thread.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time

import numpy as np
import warp as wp

CONTROL_HZ = 75.0
"""control steps per second of the benchmark (the thesis' physics rate)"""
TARGET_NOISE_RAD = 0.02
"""standard deviation of each world's drive-target offset [rad], held for the whole run (per-step
noise of even 2 mrad at these gains makes MuJoCo's walker hop off the ground, contact lost)"""
SPEED_TARGETS = {"ratio_vs_mujoco_min": 1.0, "grad_over_forward_max": 3.0}
"""the issue's targets on the CPU, per core"""
CONTACT_NOTE = (
    "diffwalk: smooth penalty contact (softplus normal spring, Hunt-Crossley damping, "
    "regularised Coulomb friction) evaluated at all {ncp} contact spheres/box corners every substep "
    "(about {nact} per world pressing with > 1 N at the end), linearly implicit, float32; MuJoCo: "
    "geom-plane collision, only active contacts are solved (about {ncon} per world at the end), as soft "
    "constraints by its optimiser ({solver} solver, {cone} friction cones, condim 3), float64"
)
CONTACT_FORCE_MIN = 1.0
"""[N]: a diffwalk contact point counts as active above this normal force (the softplus is never 0)"""


@wp.kernel
def _root_height_sum(q: wp.array2d(dtype=wp.float32), loss: wp.array(dtype=wp.float32)):
    w = wp.tid()
    wp.atomic_add(loss, 0, q[w, 2])


# ----------------------------------------------------------------------------------------
# scenario


class Scenario:
    """Initial coordinates and drive targets of ``worlds`` worlds for ``steps`` control steps."""

    def __init__(self, art, worlds: int, steps: int, substeps: int, seed: int):
        self.art = art
        self.worlds = worlds
        self.steps = steps
        self.substeps = substeps
        self.dt = 1.0 / CONTROL_HZ
        """control step [s]"""
        self.h = self.dt / substeps
        """substep = MuJoCo timestep [s]"""
        rng = np.random.default_rng(seed)
        nv = art.dof_count
        self.driven = np.nonzero(art.dof_joint >= 0)[0]
        self.q0 = np.tile(art.rest_q(), (worlds, 1))
        """(worlds, nq) initial coordinates"""
        tg = np.zeros((steps, worlds, nv))
        offset = rng.normal(scale=TARGET_NOISE_RAD, size=(worlds, len(self.driven)))
        lo, hi = art.dof_lower[self.driven], art.dof_upper[self.driven]
        rest = art.rest_q()[self.driven + 1]  # hinge dof d is coordinate d + 1 (the root has 7 and 6)
        tg[:, :, self.driven] = np.clip(rest + offset, lo, hi)[None]
        self.targets = tg
        """(steps, worlds, nv) drive targets [rad] (root entries 0)"""

    @property
    def total_substeps(self) -> int:
        return self.worlds * self.steps * self.substeps


def _sync(device) -> None:
    wp.synchronize_device(device)


def _interleave(timers: dict, min_time: float, max_repeats: int, min_repeats: int = 1) -> dict:
    """Call the timers round-robin (so a burst of load from other processes hits all of them)
    until each has run ``min_repeats`` times and for ``min_time`` seconds, or ``max_repeats``
    times. A timer returns the seconds of one repeat (or a tuple whose last entry is its whole
    time); returns the lists of what they returned."""
    out = {k: [] for k in timers}
    spent = dict.fromkeys(timers, 0.0)
    while True:
        busy = [k for k in timers if len(out[k]) < max(min_repeats, 1)
                or (spent[k] < min_time and len(out[k]) < max_repeats)]
        if not busy:
            return out
        for k in busy:
            r = timers[k]()
            out[k].append(r)
            spent[k] += r[-1] if isinstance(r, tuple) else r


# ----------------------------------------------------------------------------------------
# warp


class WarpBench:
    """The Warp paths of one scenario: ``simulate_timer`` and ``grad_timer`` give closures that
    time one repeat (arrays allocated and filled outside the timing)."""

    def __init__(self, art, device: str, layout: str | None = None):
        from .sim import Model, Simulator

        self.model = Model(art, dtype="float32", device=device, requires_grad=False, layout=layout)
        self.sim = Simulator(self.model)
        self.device = self.model.device
        self.last_simulate_q = None
        self.last_grad_norm = None

    def warmup(self, substeps: int) -> float:
        """compile (or load) every kernel used: simulate, step and its adjoint, the loss; returns seconds"""
        t0 = time.perf_counter()
        sc = Scenario(self.model.articulation, 1, 1, substeps, 0)
        self.simulate_timer(sc)()
        self.grad_timer(sc)()
        return time.perf_counter() - t0

    def simulate_timer(self, sc: Scenario):
        """one repeat: ``sim.simulate`` once per control step (all substeps in one launch)"""
        m, sim, W = self.model, self.sim, sc.worlds
        a, b = m.state(W, requires_grad=False), m.state(W, requires_grad=False)
        controls = []
        for t in range(sc.steps):
            c = m.control(W, requires_grad=False)
            c.target.assign(sc.targets[t].astype(np.float32))
            controls.append(c)
        q0 = wp.array(sc.q0.astype(np.float32), dtype=m.dtype, device=m.device)
        sim.scratch(W, False)  # allocated outside the timing

        def once() -> float:
            wp.copy(a.q, q0)
            a.qd.zero_()
            s_in, s_out = a, b
            _sync(self.device)
            t0 = time.perf_counter()
            for c in controls:
                sim.simulate(s_in, s_out, c, sc.h, sc.substeps)
                s_in, s_out = s_out, s_in
            _sync(self.device)
            dt = time.perf_counter() - t0
            self.last_simulate_q = s_in.q
            return dt

        return once

    def simulate_contacts(self, worlds: int) -> float:
        """mean count per world of contact points pressing with > CONTACT_FORCE_MIN at the last substep"""
        f = self.sim.scratch(worlds, False).contact_forces()[..., 2]  # normal forces [N]
        return float(np.mean(np.sum(f > CONTACT_FORCE_MIN, axis=1)))

    def grad_timer(self, sc: Scenario):
        """one repeat: (forward seconds, forward+backward seconds) of a Rollout on a wp.Tape;
        forward = ``sim.step`` per substep recorded on the tape, backward = ``tape.backward`` of
        the sum of the final root heights"""
        from .sim import Tape
        from .sim.rollout import Rollout

        m, W = self.model, sc.worlds
        ro = Rollout(self.sim, W, sc.steps, sc.substeps, sc.dt, requires_grad=True)
        ro.set_targets(sc.targets)
        q0 = sc.q0.astype(np.float32)
        loss = wp.zeros(1, dtype=wp.float32, device=m.device, requires_grad=True)

        def once() -> tuple[float, float]:
            ro.initial.q.assign(q0)
            ro.initial.qd.zero_()
            loss.zero_()
            tape = Tape()
            _sync(self.device)
            t0 = time.perf_counter()
            with tape:
                ro.run()
            _sync(self.device)
            t1 = time.perf_counter()
            with tape:
                wp.launch(_root_height_sum, dim=W, inputs=[ro.final.q], outputs=[loss], device=m.device)
            tape.backward(loss=loss)
            _sync(self.device)
            t2 = time.perf_counter()
            g = ro.initial.q.grad.numpy()
            if not np.all(np.isfinite(g)):
                raise RuntimeError("non-finite gradient in the benchmark rollout")
            self.last_grad_norm = float(np.linalg.norm(g))
            tape.zero()
            return (t1 - t0, t2 - t0)

        return once


# ----------------------------------------------------------------------------------------
# mujoco


class MujocoBench:
    """MuJoCo on the exported MJCF through ``mujoco.rollout`` (a C loop over ``mj_step``),
    one MjData per thread."""

    def __init__(self, art, h: float, threads: int, integrator: str = "Euler"):
        import mujoco
        import mujoco.rollout

        from .character.mjcf import export_mjcf

        self.mujoco = mujoco
        self.integrator = integrator
        self.model = mujoco.MjModel.from_xml_string(
            export_mjcf(art, timestep=h, drives="position", integrator=integrator))
        m = self.model
        names = [m.actuator(i).name for i in range(m.nu)]
        driven = [art.dof_names[d] for d in np.nonzero(art.dof_joint >= 0)[0]]
        if names != driven:
            raise RuntimeError(f"MuJoCo actuators {names} do not follow the driven dofs {driven}")
        self.threads = threads
        self.datas = [mujoco.MjData(m) for _ in range(threads)]
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(m, self.spec)
        # the pool mujoco.rollout.rollout(..., persistent_pool=True) would keep: made once,
        # outside the timing (nthread 0: the rollouts run on the calling thread)
        self.pool = mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0)
        self.last_state = None

    def close(self) -> None:
        self.pool.close()

    def initial_state(self, q0: np.ndarray) -> np.ndarray:
        """(worlds, nstate) full physics states (mj_getState) at coordinates q0, at rest"""
        from .sim.mujoco_compare import to_mujoco_qpos

        mj, m = self.mujoco, self.model
        d = mj.MjData(m)
        out = np.empty((len(q0), self.nstate))
        for w, q in enumerate(q0):
            mj.mj_resetData(m, d)
            d.qpos[:] = to_mujoco_qpos(q)
            d.qvel[:] = 0.0
            mj.mj_forward(m, d)
            mj.mj_getState(m, d, out[w], self.spec)
        return out

    def timer(self, sc: Scenario, worlds: int):
        """one repeat: the first ``worlds`` worlds of the scenario, each control held for its substeps"""
        nstep = sc.steps * sc.substeps
        init = self.initial_state(sc.q0[:worlds])
        ctrl = np.repeat(sc.targets[:, :worlds][:, :, sc.driven], sc.substeps, axis=0)  # (nstep, W, nu)
        ctrl = np.ascontiguousarray(ctrl.transpose(1, 0, 2))
        state = np.empty((worlds, nstep, self.nstate))
        sens = np.empty((worlds, nstep, self.model.nsensordata))
        self.last_state = state

        def once() -> float:
            t0 = time.perf_counter()
            self.pool.rollout(self.model, self.datas, init, ctrl, nstep=nstep, state=state, sensordata=sens)
            return time.perf_counter() - t0

        return once

    def contacts(self) -> float:
        """mean active contacts at the final states of the last rollout (up to 64 worlds; untimed)"""
        mj, m = self.mujoco, self.model
        d = mj.MjData(m)
        ncon = []
        for w in range(min(len(self.last_state), 64)):
            mj.mj_setState(m, d, self.last_state[w, -1], self.spec)
            mj.mj_forward(m, d)
            ncon.append(d.ncon)
        return float(np.mean(ncon))

    def root_height(self) -> np.ndarray:
        """final root height per world of the last rollout"""
        return self.last_state[:, -1, 1 + 2]  # FULLPHYSICS: time, qpos (x, y, z, ...), ...


# ----------------------------------------------------------------------------------------


def bench_sim(character: str = "walker", device: str = "cpu", worlds=(1, 64, 1024), steps: int = 10,
              substeps: int = 8, threads: int = 1, seed: int = 0, min_time: float = 1.0,
              min_repeats: int = 3, max_repeats: int = 200, mujoco_max_worlds: int = 1024,
              integrator: str = "Euler", progress=None) -> list[dict]:
    """One dict per world count (see the module docstring for the fields)."""
    from .character import load_character

    art = load_character(character)
    wb = WarpBench(art, device)
    warm = wb.warmup(substeps)
    h = 1.0 / CONTROL_HZ / substeps
    mb = MujocoBench(art, h, threads, integrator)
    results = []
    try:
        for W in worlds:
            sc = Scenario(art, W, steps, substeps, seed)
            Wm = min(W, mujoco_max_worlds)
            runs = _interleave({"simulate": wb.simulate_timer(sc), "grad": wb.grad_timer(sc),
                                "mujoco": mb.timer(sc, Wm)}, min_time, max_repeats, min_repeats)
            t_sim = statistics.median(runs["simulate"])
            t_fwd = statistics.median(r[0] for r in runs["grad"])
            t_fb = statistics.median(r[1] for r in runs["grad"])
            t_mj = statistics.median(runs["mujoco"])
            z_sim = wb.last_simulate_q.numpy()[:, 2]
            z_mj = mb.root_height()
            c_sim, c_mj = wb.simulate_contacts(W), mb.contacts()
            n = sc.total_substeps
            sim_rate, step_rate, grad_rate = n / t_sim, n / t_fwd, n / t_fb
            mj_rate = Wm * steps * substeps / t_mj
            m = mb.model
            results.append({
                "device": str(wb.device),
                "worlds": W,
                "warp_substeps_per_s": sim_rate,
                "warp_grad_substeps_per_s": grad_rate,
                "mujoco_substeps_per_s": mj_rate,
                "ratio_vs_mujoco": sim_rate / mj_rate,
                "grad_over_forward": t_fb / t_fwd,
                "grad_over_forward_of": "forward+backward time / forward time of sim.step on the tape "
                                        "(the same rollout, the differentiable path's forward)",
                "warp_step_substeps_per_s": step_rate,
                "ratio_step_vs_mujoco": step_rate / mj_rate,
                "grad_over_simulate": t_fb / t_sim,
                "grad_over_simulate_of": "forward+backward time / time of sim.simulate for the same substeps",
                "character": character,
                "dtype": "float32",
                "steps": steps,
                "substeps": substeps,
                "timestep": h,
                "control_hz": CONTROL_HZ,
                "threads": threads,
                "warp_cpu_threads": 1 if wb.device.is_cpu else None,
                "mujoco_device": "cpu",
                "mujoco_path": "mujoco.rollout (C loop over mj_step), one MjData per thread",
                "mujoco_integrator": integrator,
                "mujoco_worlds_timed": Wm,
                "mujoco_scaled": Wm != W,
                "repeats": {k: len(v) for k, v in runs.items()},
                "seconds_median": {"simulate": t_sim, "step_forward": t_fwd, "forward_backward": t_fb,
                                   "mujoco": t_mj},
                "warmup_s": warm,
                "active_contacts_final_mean": {"warp_simulate": c_sim, "mujoco": c_mj},
                "root_height_final_mean": {"warp_simulate": float(z_sim.mean()), "mujoco": float(z_mj.mean())},
                "grad_norm_initial_q": wb.last_grad_norm,
                "contacts": CONTACT_NOTE.format(
                    ncp=wb.model.contact_point_count, nact=f"{c_sim:.1f}", ncon=f"{c_mj:.1f}",
                    solver=mb.mujoco.mjtSolver(m.opt.solver).name.removeprefix("mjSOL_").lower(),
                    cone=mb.mujoco.mjtCone(m.opt.cone).name.removeprefix("mjCONE_").lower()),
                "host": {"cpus": os.cpu_count(), "machine": platform.machine(),
                         "processor": platform.processor() or None},
            })
            if progress:
                progress(results[-1])
    finally:
        mb.close()
    return results


# ----------------------------------------------------------------------------------------
# command line


def add_arguments(parser) -> None:
    parser.add_argument("what", choices=("sim",), help="what to benchmark")
    parser.add_argument("--format", choices=("text", "json"), default="text", help="output format (json: one object per world count)")
    parser.add_argument("--device", default="cpu", help="Warp device (cpu, cuda:0); MuJoCo always runs on the CPU")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 64, 1024], help="world counts")
    parser.add_argument("--steps", type=int, default=10,
                        help="control steps (75 Hz) per measurement, each of --substeps substeps")
    parser.add_argument("--substeps", type=int, default=8, help="substeps per control step (8: timestep 1/600 s)")
    parser.add_argument("--character", default="walker", help="built-in character or character file to simulate")
    parser.add_argument("--threads", type=int, default=1,
                        help="MuJoCo rollout threads (1: per-core comparison with Warp's single-threaded CPU launch)")
    parser.add_argument("--min-time", type=float, default=1.0,
                        help="repeat each measurement until this many seconds (and --min-repeats times); "
                             "the median is reported")
    parser.add_argument("--min-repeats", type=int, default=3, help="repeats of each measurement at least")
    parser.add_argument("--mujoco-max-worlds", type=int, default=1024,
                        help="time MuJoCo on at most this many worlds and scale (its worlds are independent)")
    parser.add_argument("--integrator", default="Euler", choices=("Euler", "implicitfast"),
                        help="MuJoCo integrator (Euler is implicit in joint damping: stable at 1/600 s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the drive-target offsets")


def _check(args) -> None:
    from .cli import UsageError

    if any(w < 1 for w in args.worlds):
        raise UsageError("--worlds: expected positive world counts")
    for name in ("steps", "substeps", "threads", "mujoco_max_worlds", "min_repeats"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')}: expected a positive integer, got {getattr(args, name)}")
    if args.min_time < 0:
        raise UsageError("--min-time: expected seconds >= 0")


def _fmt_table(results: list[dict]) -> str:
    cols = [("worlds", "{:>7d}", "worlds"), ("warp_substeps_per_s", "{:>13,.0f}", "simulate/s"),
            ("warp_step_substeps_per_s", "{:>13,.0f}", "step(tape)/s"),
            ("warp_grad_substeps_per_s", "{:>13,.0f}", "fwd+bwd/s"),
            ("mujoco_substeps_per_s", "{:>13,.0f}", "mujoco/s"),
            ("ratio_vs_mujoco", "{:>9.2f}x", "sim/mj"), ("ratio_step_vs_mujoco", "{:>9.2f}x", "step/mj"),
            ("grad_over_forward", "{:>9.2f}x", "fb/step"), ("grad_over_simulate", "{:>9.2f}x", "fb/sim")]
    r0 = results[0]
    lines = [f"diffwalk bench sim: {r0['character']}, warp {r0['device']} {r0['dtype']}, timestep "
             f"{r0['timestep']:.6g} s ({r0['control_hz']:g} Hz x {r0['substeps']} substeps), {r0['steps']} control "
             f"steps per measurement; MuJoCo {r0['mujoco_integrator']} via mujoco.rollout, {r0['threads']} thread(s); "
             f"warm-up (compile) {r0['warmup_s']:.1f} s",
             "substeps per second (worlds x substeps / s):"]
    widths = [len(f.format(1)) for _, f, _ in cols]
    lines.append(" ".join(h.rjust(w) for (_, _, h), w in zip(cols, widths)))
    for r in results:
        lines.append(" ".join(f.format(r[k]) for k, f, _ in cols)
                     + (f"   (MuJoCo timed on {r['mujoco_worlds_timed']} worlds, scaled)" if r["mujoco_scaled"] else ""))
    lines.append("")
    for r in results:
        ok1 = r["ratio_vs_mujoco"] >= SPEED_TARGETS["ratio_vs_mujoco_min"]
        ok2 = r["grad_over_forward"] <= SPEED_TARGETS["grad_over_forward_max"]
        lines.append(f"{r['worlds']:>5d} worlds: forward (simulate) / MuJoCo = {r['ratio_vs_mujoco']:.2f}x "
                     f"(target >= 1.0x: {'met' if ok1 else 'NOT met'}); forward (sim.step on tape) / MuJoCo = "
                     f"{r['ratio_step_vs_mujoco']:.2f}x; forward+backward / forward (sim.step on tape) = "
                     f"{r['grad_over_forward']:.2f}x (target <= 3x: {'met' if ok2 else 'NOT met'}), / simulate = "
                     f"{r['grad_over_simulate']:.2f}x")
    lines.append("")
    lines.append("contacts: " + r0["contacts"])
    return "\n".join(lines)


def run(args) -> int:
    _check(args)
    wp.config.quiet = True
    wp.init()
    try:
        wp.get_device(args.device)
    except (RuntimeError, ValueError):
        from .cli import UsageError

        known = ", ".join(d.alias for d in wp.get_devices())
        raise UsageError(f"--device: {args.device!r} is not available; Warp sees: {known}") from None
    t0 = time.perf_counter()

    def progress(r):
        if args.format == "text":
            print(f"  {r['worlds']} worlds done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    results = bench_sim(args.character, args.device, tuple(args.worlds), args.steps, args.substeps, args.threads,
                        args.seed, args.min_time, min_repeats=args.min_repeats,
                        mujoco_max_worlds=args.mujoco_max_worlds,
                        integrator=args.integrator, progress=progress)
    if args.format == "json":
        print(json.dumps(results, indent=1))
    else:
        print(_fmt_table(results))
        print(f"done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
