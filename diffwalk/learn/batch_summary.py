"""The summary of a batch of clips (``diffwalk imitate CLIPS... --out DIR``).

Per clip (per clip and seed with ``--seeds``) from its run's ``metrics.json``: the test's pose
error (``test/pose_error_m``: mean over the starts of DiffMimic's root-relative error), the
global root error (``test/root_error_mean_m``), falls (``test/starts`` minus
``test/starts_without_fall``), environment steps (``time/env_steps``), training time
(``time/wall_seconds``), and from the batch the clip's wall time (its subprocess from start to
end, summed over its attempts in this batch; an attempt killed with the batch is not counted),
the status (finished, failed, bad input, pending) and the error line of a clip that failed.
With ``--seeds`` a clip has one row per seed; its wall time is the clip's, all its seeds.

For the batch: its wall time (summed over its sessions: a resumed batch adds one), the sum of its
clips' wall times and ``wall_over_ideal`` = wall / (sum / parallel), with ``parallel`` the
clips that could run at once (workers, or the Ray cluster's CPUs): 1.0 is a perfect split of the
clips' own times over the workers, more is time lost to waiting (one long clip last) and to the
batch's own overhead. The clips' times are measured as they ran in the batch, sharing the
machine; that issue 12's target compares the batch's wall time with single-clip runs measured
*alone* (README) is a separate measurement.

Files: ``summary.csv`` (one row per clip, the columns of :data:`COLUMNS`), ``summary.md`` (the
same as a Markdown table, then the batch's times), ``summary.json`` (rows and batch times),
``summary.png`` (per clip bars of pose error, root error and falls; one row per clip, so ten or
more stay readable), each written atomically.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from ..rundir import atomic_savefig, atomic_write_text, jsonable, write_json

COLUMNS = ("clip", "seed", "status", "pose_error_m", "root_error_m", "falls", "starts", "env_steps", "train_seconds",
           "wall_seconds", "attempts", "file", "run", "error")
LABELS = {"clip": "clip", "seed": "seed", "status": "status", "pose_error_m": "pose error [m]",
          "root_error_m": "global root error [m]", "falls": "falls", "starts": "starts", "env_steps": "env steps",
          "train_seconds": "training [s]", "wall_seconds": "wall [s]", "attempts": "attempts", "file": "file",
          "run": "run", "error": "error"}


def _metrics_row(m: dict) -> dict:
    starts, walking = m.get("test/starts"), m.get("test/starts_without_fall")
    return {"seed": m.get("seed"), "pose_error_m": m.get("test/pose_error_m"),
            "root_error_m": m.get("test/root_error_mean_m"),
            "falls": None if starts is None or walking is None else starts - walking, "starts": starts,
            "env_steps": m.get("time/env_steps"), "train_seconds": m.get("time/wall_seconds")}


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def clip_rows(job) -> list[dict]:
    """the summary rows of one job (several with ``--seeds``)"""
    base = {"clip": job.name, "status": job.status, "wall_seconds": _clip_wall(job), "attempts": job.attempts,
            "file": job.clip, "run": job.out, "error": job.error}
    if job.status != "finished":
        return [base]
    out = Path(job.out)
    if Path(job.done_file).name == "seeds.json":
        seeds = (_read(Path(job.done_file)) or {}).get("seeds", [])
        rows = []
        for s in seeds:
            m = _read(out / f"seed-{s}" / "metrics.json")
            rows.append({**base, **(_metrics_row(m) if m else {"seed": s}), "run": str(out / f"seed-{s}")})
        return rows or [base]
    m = _read(out / "metrics.json")
    return [{**base, **_metrics_row(m)}] if m else [{**base, "status": "failed", "error": "metrics.json unreadable"}]


def _fmt(key: str, v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4f}" if key.endswith("_m") else f"{v:.1f}"
    if isinstance(v, int) and key == "env_steps":
        return f"{v:,}"
    return str(v).replace("|", "\\|")


def _markdown(s: dict) -> str:
    cols = [c for c in COLUMNS if c not in ("file", "run") and (c != "seed" or any(r.get("seed") is not None
                                                                                    for r in s["rows"]))]
    lines = [f"# Batch of {len(s['clips'])} clips: {s['backend']}", "",
             "| " + " | ".join(LABELS[c] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in s["rows"]:
        lines.append("| " + " | ".join(_fmt(c, r.get(c)) for c in cols) + " |")
    lines += ["", f"{s['finished']} of {len(s['clips'])} clips finished. Batch wall time "
                  f"{s['total_wall_seconds']:.1f} s ({s['sessions']} session(s)); the clips' wall times sum to "
                  f"{s['sum_clip_wall_seconds']:.1f} s over {s['parallel']} in parallel: wall / (sum / "
                  f"{s['parallel']}) = " + ("-" if s["wall_over_ideal"] is None else f"{s['wall_over_ideal']:.3f}"),
              ""]
    return "\n".join(lines)


def _csv(rows: list[dict]) -> str:
    f = io.StringIO()
    w = csv.DictWriter(f, fieldnames=list(COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: "" if r.get(c) is None else r[c] for c in COLUMNS})
    return f.getvalue()


def _plot(s: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    rows = s["rows"]
    labels = [r["clip"] + ("" if r.get("seed") is None or len(rows) == len({x["clip"] for x in rows})
                           else f" s{r['seed']}") for r in rows]
    n = max(len(rows), 1)
    fig, axes = plt.subplots(1, 3, figsize=(13, 1.2 + 0.32 * n), sharey=True, squeeze=False)
    panels = (("pose_error_m", "test pose error [m]", "tab:blue"),
              ("root_error_m", "global root error [m]", "tab:orange"),
              ("falls", "falls (of the test's starts)", "tab:red"))
    y = list(range(len(rows)))
    for ax, (key, title, color) in zip(axes[0], panels):
        vals = [r.get(key) for r in rows]
        ax.barh(y, [0 if v is None else v for v in vals], color=color, height=0.7)
        top = max([v for v in vals if v is not None] or [1]) or 1
        for i, (v, r) in enumerate(zip(vals, rows)):
            text = r["status"] if r["status"] != "finished" else ("" if v is None else _fmt(key, v))
            if key == "falls" and v is not None and r.get("starts"):
                text = f"{v}/{r['starts']}"
            ax.text((0 if v is None else v) + 0.02 * top, i, text, va="center", fontsize=7,
                    color="black" if r["status"] == "finished" else "tab:red")
        ax.set_xlim(0, top * 1.25)
        if key == "falls":
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(title, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        ax.tick_params(labelsize=7)
    axes[0][0].set_yticks(y)
    axes[0][0].set_yticklabels(labels, fontsize=7)
    axes[0][0].invert_yaxis()
    fig.suptitle(f"{len(s['clips'])} clips ({s['backend']}): wall {s['total_wall_seconds']:.0f} s, clips' sum "
                 f"{s['sum_clip_wall_seconds']:.0f} s", fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def _clip_wall(job) -> float:
    """the clip's wall time in the batch; a clip that finished while the batch was being killed
    (before the batch recorded it): its run's own (``time/run_wall_seconds``)"""
    if job.attempts or job.status != "finished":
        return float(job.wall_seconds)
    m = _read(Path(job.out) / "metrics.json") or {}
    return float(m.get("time/run_wall_seconds") or 0.0)


def summarise(batch) -> dict:
    rows = [r for j in batch.jobs for r in clip_rows(j)]
    total = batch.total_wall_seconds()
    clip_sum = float(sum(_clip_wall(j) for j in batch.jobs))
    parallel = max(min(batch.parallel or len(batch.jobs), len(batch.jobs)), 1)
    return {"backend": batch.backend, "clips": [j.name for j in batch.jobs], "columns": list(COLUMNS), "rows": rows,
            "finished": sum(j.status == "finished" for j in batch.jobs), "sessions": len(batch.sessions),
            "total_wall_seconds": total, "sum_clip_wall_seconds": clip_sum, "parallel": parallel,
            "wall_over_ideal": (total / (clip_sum / parallel)) if clip_sum > 0 else None}


def write_summary(batch) -> dict:
    """summary.csv, .md, .json and .png in the batch directory; the summary"""
    s = summarise(batch)
    out = batch.out
    atomic_write_text(out / "summary.csv", _csv(s["rows"]), newline="")
    atomic_write_text(out / "summary.md", _markdown(s))
    write_json(out / "summary.json", jsonable(s))
    _plot(s, out / "summary.png")
    return s
