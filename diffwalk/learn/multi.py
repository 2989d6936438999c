"""``diffwalk imitate --multi CLIPS... --out DIR [--track CLIP...]``: one tracker for many clips.

One policy learns every clip given (files, folders, globs: ``diffwalk.learn.batch.
expand_clips``) at once, by the same gradient method as a single clip
(``diffwalk.learn.imitate``): the training worlds draw a clip and a frame of it at every
episode start (:class:`~diffwalk.learn.multiclip.MultiPlayback`), the policy observes the
reference's upcoming pose and no phase, so that it tracks whatever reference it is shown.
Validation: 16 starts spread over the clips. The test, per clip: the single-clip test (16
starts, 20 s for a loop; the clip's own length plus the hold for a whole clip), the policy
unchanged. ``--track CLIP...``: clips that were not trained on, tested the same way without
retraining (``--resume --track NEW`` on a finished run tests more).

The run directory: ``config.json|yaml`` (the shared configuration), ``multi.json`` (the clips
and the tracks), ``references/<name>.npz``, ``policy.pt``, ``checkpoint.pt``, ``history.csv``,
TensorBoard, ``learning_curve.png``, ``metrics.json`` (per clip the test's headline and its
whole test), ``summary.md`` and ``summary.png`` (per clip: pose error, root error, starts
without a fall).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..rundir import jsonable, make_run_dir, write_json


def _load(clip: str, art, cfg):
    from .imitate import playback_for
    from .reference import load_reference

    ref, how = load_reference(clip, art)
    pb, fitted = playback_for(ref, art, cfg, say=False)
    print(f"  {clip}: {ref.frame_count} frames at {ref.fps:g} fps ({how}); {pb.episode}, {pb.period:.2f} s",
          file=sys.stderr)
    return ref, pb, fitted


def run_multi(args) -> int:
    """the ``--multi`` command (see the module docstring)"""
    from .batch import clip_names, expand_clips
    from .config import ConfigError, ImitateConfig, save_config
    from .imitate import _run_gradient, for_character, resolve_config
    from .runfiles import finish_history, load_checkpoint
    from .multiclip import MultiPlayback

    t_run = time.perf_counter()
    tracks_new = list(getattr(args, "track", None) or [])
    if args.resume:
        if args.out is None or not (Path(args.out) / "multi.json").is_file():
            raise UsageError(f"{args.out}: no multi.json: not a diffwalk imitate --multi run directory")
        out = Path(args.out)
        info = json.loads((out / "multi.json").read_text())
        clips, tracks = list(info["clips"]), list(info.get("tracks", []))
        try:
            cfg = ImitateConfig.from_run(json.loads((out / "config.json").read_text()), where=str(out / "config.json"))
        except ConfigError as e:
            raise UsageError(str(e)) from None
        ckpt = load_checkpoint(out / "checkpoint.pt") if (out / "checkpoint.pt").is_file() else None
    else:
        if not args.clip:
            raise UsageError("--multi: give the clips to train on (files, folders or globs)")
        clips, tracks = expand_clips(list(args.clip)), []
        args.clip = clips[0]
        try:
            cfg = resolve_config(args)
        except ConfigError as e:
            raise UsageError(str(e)) from None
        cfg = dataclasses.replace(cfg, clip=", ".join(clips), method="gradient")
        out, ckpt = None, None
    if cfg.method != "gradient":
        raise UsageError("--multi trains with the gradient method only (--method gradient)")
    tracks += [t for t in expand_clips(tracks_new) if t not in tracks] if tracks_new else []
    cfg, art = for_character(cfg)
    say = not args.no_progress
    print(f"diffwalk imitate --multi: {len(clips)} clips on {art.name}" +
          (f", {len(tracks)} to track without training" if tracks else ""), file=sys.stderr)
    loaded = [_load(c, art, cfg) for c in clips]  # bad clips fail before a run directory exists
    tracked = [_load(c, art, cfg) for c in tracks]
    if out is None:
        out = make_run_dir(args.out, "imitate-multi", args.overwrite)
    names = clip_names(clips + tracks)
    (out / "references").mkdir(exist_ok=True)
    for name, (ref, _, _) in zip(names, loaded + tracked):
        if not (out / "references" / f"{name}.npz").is_file():
            ref.save(out / "references" / f"{name}.npz")
    write_json(out / "multi.json", {"clips": clips, "tracks": tracks, "names": names})
    save_config(cfg, out)
    mp = MultiPlayback([pb for _, pb, _ in loaded], names[:len(clips)])
    res = _run_gradient(cfg, art, mp, out, ckpt, say)
    policy = res["policy"]
    rows = []
    for split, items, nm in (("train", loaded, names[:len(clips)]), ("track", tracked, names[len(clips):])):
        for name, clip, (ref, pb, fitted) in zip(nm, clips if split == "train" else tracks, items):
            rows.append(_test_clip(policy, art, pb, fitted, cfg, name, clip, split, say))
    finish_history(out, {"gradient": res["history"]}, art, cfg, f"{len(clips)} clips")
    summary = {"clips": rows, "character": art.name, "strength": art.strength, "seed": cfg.seed,
               "time/env_steps": res["env_steps"], "time/wall_seconds": res["train_wall_seconds"],
               "stopped_early": res["stopped_early"], "budget_extended": res.get("extended", False),
               "best_validation": res["best_validation"], "time/run_wall_seconds": time.perf_counter() - t_run}
    write_json(out / "metrics.json", jsonable(summary))
    _write_summary(out, rows, art.name, res)
    for r in rows:
        print(f"{out}: {r['split']:5s} {r['name']}: pose error {r['pose_error_m']:.4f} m (worst start "
              f"{r['pose_error_worst_m']:.4f}), root error {r['root_error_mean_m']:.3f} m, "
              f"{r['starts_without_fall']}/{r['starts']} starts {r['seconds']:g} s without a fall")
    return 0


def _test_clip(policy, art, pb, fitted, cfg, name, clip, split, say) -> dict:
    from ..evaluation.evaluate import test_rollouts
    from .multiclip import MultiPlayback

    if say:
        print(f"test {name} ({split}): {fitted.eval.starts} starts x {fitted.eval.seconds:g} s", file=sys.stderr)
    test, _ = test_rollouts(policy, art, MultiPlayback([pb], [name]), fitted.env, cfg.loss, fitted.eval)
    return {"name": name, "clip": clip, "split": split, "episode": pb.episode,
            "pose_error_m": test["pose_error_m"]["mean"], "pose_error_worst_m": test["pose_error_m"]["worst"],
            "root_error_mean_m": test["root_error_mean_m"]["mean"],
            "starts_without_fall": test["worlds_without_fall"], "starts": test["worlds"],
            "seconds": fitted.eval.seconds, "test": test}


def _write_summary(out: Path, rows: list[dict], character: str, res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [f"# One tracker for {sum(r['split'] == 'train' for r in rows)} clips ({character})", "",
             f"{res['env_steps']} environment steps, {res['train_wall_seconds'] / 60:.1f} min of training.", "",
             "| clip | split | episode | pose error [m] | worst start [m] | root error [m] | starts without a fall |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['split']} | {r['episode']} | {r['pose_error_m']:.4f} | "
                     f"{r['pose_error_worst_m']:.4f} | {r['root_error_mean_m']:.3f} | "
                     f"{r['starts_without_fall']}/{r['starts']} ({r['seconds']:g} s) |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 3, figsize=(12, 0.4 * len(rows) + 1.5), sharey=True)
    y = np.arange(len(rows))
    colors = ["tab:blue" if r["split"] == "train" else "tab:orange" for r in rows]
    for ax, key, label in zip(axes, ("pose_error_m", "root_error_mean_m", None),
                              ("pose error [m]", "root error [m]", "starts without a fall")):
        vals = [r[key] if key else r["starts_without_fall"] / max(r["starts"], 1) for r in rows]
        ax.barh(y, vals, color=colors)
        ax.set_xlabel(label)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [r["name"] for r in rows], fontsize=7)
    axes[0].invert_yaxis()
    fig.suptitle("one tracker: trained clips (blue), clips not trained on (orange)")
    fig.tight_layout()
    fig.savefig(out / "summary.png", dpi=110)
    plt.close(fig)
