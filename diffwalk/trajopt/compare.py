"""``diffwalk trajopt A.yaml --compare B.yaml --out DIR``: two problems of one motion side by side.

Each is solved into ``DIR/<its file name>``; both solutions' Warp replays are measured on the
same footing against the reference clip of the shooting problem (or of A): the posture error
(mean distance of root-relative body positions) at the best phase alignment over the clip's
cycle, the root path error with the start points and headings aligned, both over the replayed
duration; and each replay's drift from its own optimised motion. ``compare.md`` and
``compare.json`` hold the table.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

from ..rundir import atomic_write_text, jsonable, write_json


def tracking_vs_playback(art, q: np.ndarray, playback) -> dict:
    """posture and root path errors of a motion q (T, nq) at the playback's rate against the
    playback, at the best start offset in its cycle (heading and start point aligned)"""
    from scipy.spatial.transform import Rotation

    from ..character.articulation import forward_kinematics

    T = len(q)
    pos, _ = forward_kinematics(art, q)
    rel = pos - pos[:, :1]
    best = None
    for off in range(playback.frames):
        r = playback.at(torch.arange(off, off + T))
        rq = r["q"].double().numpy()
        rp = r["body_pos"].double().numpy()
        yaw = lambda qq: Rotation.from_quat(qq[3:7]).as_euler("ZYX")[0]  # noqa: E731
        dyaw = yaw(rq[0]) - yaw(q[0])
        R = Rotation.from_euler("z", dyaw).as_matrix()
        rel_al = rel @ R.T
        rrel = rp - rp[:, :1]
        pe = np.linalg.norm(rel_al - rrel, axis=-1).mean(1)
        root = (q[:, :3] - q[0, :3]) @ R.T + rq[0, :3]
        root[:, 2] = q[:, 2]
        re = np.linalg.norm(root - rq[:, :3], axis=-1)
        key = pe.mean()
        if best is None or key < best[0]:
            best = (key, off, pe, re)
    _, off, pe, re = best
    return {"phase_offset_steps": int(off), "posture_error_m": float(pe.mean()), "posture_error_max_m": float(pe.max()),
            "root_path_error_m": float(re.mean()), "root_path_error_max_m": float(re.max())}


def run_compare(args) -> int:
    from .cli import finished_run, open_run_dir, shooting_changes
    from .problem import load_problem
    from .shooting.runner import run_shooting
    from .shooting.setup import make_setup

    log = (lambda m: print(m, file=sys.stderr, flush=True))
    paths = [args.problem, args.compare]
    probs = [load_problem(p) for p in paths]
    names = [Path(p).stem for p in paths]
    if names[0] == names[1]:
        names = [names[0] + "-a", names[1] + "-b"]
    probs = [p if p.method == "collocation" else shooting_changes(p, args, path) for p, path in zip(probs, paths)]
    if finished_run(args, probs, "compare.json") is not None:
        print((Path(args.out) / "compare.md").read_text(encoding="utf-8"), end="")
        return 0
    setups = {}
    for i, (p, path) in enumerate(zip(probs, paths)):
        if p.method != "collocation":
            setups[i] = make_setup(p, log)
        else:
            clip = p.clip_path()
            if clip is not None and not clip.exists():
                from .problem import ProblemError

                raise ProblemError(f"{path}: warm_start.clip: no such file {clip}")
    out = open_run_dir(args, probs, "trajopt-compare", "compare.json")
    # the yardstick: the shooting problem's reference (its playback at the physics rate)
    judge = next((setups[i] for i in setups if setups[i].playback is not None), None)
    rows = []
    for i, (p, name) in enumerate(zip(probs, names)):
        sub = out / name
        sub.mkdir(exist_ok=True)
        t0 = time.perf_counter()
        if p.method != "collocation":
            r = run_shooting(p, sub, log=log, setup=setups[i])
            rep = r["report"]
            q = r["replay"]["q"][:r["transcription"].N + 1]
            art = r["transcription"].art
            row = {"problem": paths[i], "method": f"{p.method} ({rep['solve']['algorithm']})",
                   "seconds": rep["solve"]["seconds"], "iterations": rep["solve"]["evaluations"],
                   "largest_defect": rep["solve"]["max_defect"], "drift_m": rep["replay"].get("drift_max_m")}
        else:
            from .replay import replay as do_replay
            from .runner import run_problem

            r = run_problem(p, sub, replay=True, log=log)
            rep = r["report"]
            rp = do_replay(r["trajectory"], cycles=1, control=p.replay.control, substeps=p.replay.substeps)
            q = rp["q_sim"]
            art = r["trajectory"].model.articulation
            row = {"problem": paths[i], "method": f"collocation ({p.mesh.method}, IPOPT)",
                   "seconds": rep["solve"]["seconds"], "iterations": rep["solve"]["iterations"],
                   "largest_defect": rep["solve"]["max_constraint_violation"],
                   "drift_m": rp["report"]["max_body_drift_m"]}
        row["total_seconds"] = round(time.perf_counter() - t0, 2)
        row["replayed_s"] = round((len(q) - 1) / 75.0, 3)
        if judge is not None and judge.art.name == art.name:
            row.update(tracking_vs_playback(art, q, judge.playback))
        rows.append(row)
    write_json(out / "compare.json", jsonable({"rows": rows}))
    cols = [("method", "method"), ("seconds", "solve [s]"), ("iterations", "iterations / evaluations"),
            ("largest_defect", "largest defect"), ("posture_error_m", "posture error [m]"),
            ("root_path_error_m", "root path error [m]"), ("root_path_error_max_m", "root path max [m]"),
            ("drift_m", "replay drift [m]"), ("replayed_s", "replayed [s]")]
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        cells = []
        for k, _ in cols:
            v = row.get(k)
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v if v is not None else "-"))
        lines.append("| " + " | ".join(cells) + " |")
    atomic_write_text(out / "compare.md", "# side by side\n\nThe Warp replay of each solution against the reference "
                      "clip (posture at the best phase alignment, root path from the aligned start).\n\n"
                      + "\n".join(lines) + "\n")
    print(f"{out}: compare.md, compare.json, {', '.join(names)}/")
    print("\n".join(lines))
    return 0
