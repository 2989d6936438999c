"""The files of a training run that every learner writes the same way: policies (finite ones
only), checkpoints, TensorBoard scalars with the progress bar, ``history.csv`` and the learning
curve, and the rules of the validation schedule and the budget (stop once stable, extend while
improving). Used by ``diffwalk imitate`` (one clip, ``--multi``) and ``diffwalk train``."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import torch

from ..errors import UsageError
from ..rundir import atomic_open, atomic_torch_save, load_weights


def finite_weights(sd) -> bool:
    """whether every floating-point tensor of a state_dict (or None) is finite"""
    return sd is not None and all(bool(torch.isfinite(v).all()) for v in sd.values()
                                  if torch.is_tensor(v) and v.is_floating_point())


def save_finite_policy(sd, path: Path, what: str = "the policy") -> bool:
    """write the policy ``sd`` to ``path`` only if its parameters are finite; otherwise leave the
    file as it is (the last finite policy written there, if any), say so on stderr, return False"""
    if finite_weights(sd):
        atomic_torch_save(sd, path)
        return True
    print(f"diffwalk imitate: {what} has non-finite parameters: not written; {path.name} keeps the last "
          f"finite policy" + ("" if path.is_file() else " (none yet)"), file=sys.stderr)
    return False


class Writer:
    """TensorBoard scalars (one subdirectory per method) and the progress bar."""

    def __init__(self, out: Path, method: str, total: int, progress: bool, initial: int = 0):
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        # the first event purges the steps logged after ``initial`` (by a killed run resumed from there)
        self.tb = SummaryWriter(log_dir=str(out / "tensorboard" / method), purge_step=initial + 1)
        self.method = method
        self.total = total
        self.bar = tqdm(total=total, initial=min(initial, total), unit="step", unit_scale=True, desc=method,
                        disable=not progress, dynamic_ncols=True, file=sys.stderr)
        self.last = min(initial, total)
        self.val = None

    def __call__(self, step: int, m: dict) -> None:
        for k, v in m.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
                self.tb.add_scalar(k, float(v), step)
        if "val/pose_error_m" in m:
            self.val = m
        step = min(step, self.total)
        self.bar.update(max(step - self.last, 0))
        self.last = step
        post = {"train_err": f"{m.get('train/pose_error_m', float('nan')):.3f}m"}
        if self.val is not None:  # the latest validation: starts that walk, their pose error
            post["val"] = (f"{self.val['val/starts_without_fall'] * 100:.0f}% walk, "
                           f"{self.val['val/pose_error_m']:.3f}m")
        if "train/grad_norm" in m:
            post["grad"] = f"{m['train/grad_norm']:.2g}"
        if m.get("train/nan_world_resets"):
            post["nan_resets"] = int(m["train/nan_world_resets"])
        self.bar.set_postfix(post, refresh=False)

    def close(self):
        self.bar.close()
        self.tb.flush()
        self.tb.close()


def finish_history(out: Path, histories: dict, art, cfg, what: str) -> None:
    """history.csv and learning_curve.png of a run"""
    from .plots import learning_curves

    learning_curves(histories, out / "learning_curve.png",
                    title=f"{art.name} imitating {what}: validation ({cfg.eval.starts} starts, action noise "
                          f"{cfg.eval.validation_noise:g}) during training")
    write_history(out, histories)


def write_history(out: Path, histories: dict[str, list[dict]]) -> None:
    keys = sorted({k for h in histories.values() for m in h for k in m})
    with atomic_open(out / "history.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method"] + keys)
        for method, h in histories.items():
            for m in h:
                w.writerow([method] + [m.get(k, "") for k in keys])


def eval_schedule(it: int, every: int) -> bool:
    """validate every ``every`` iterations, five times as often during the first 4 * every"""
    dense = max(every // 5, 1)
    return it % every == 0 or (it <= 4 * every and it % dense == 0)


def stable(history: list[dict], count: int, pose_error_m: float) -> bool:
    """the last ``count`` validations each had every start walking with a pose error of at
    most ``pose_error_m``"""
    vals = [m for m in history if "val/score" in m][-count:] if count else []
    if count <= 0 or len(vals) < count:
        return False
    return all(m["val/starts_without_fall"] >= 1.0 and m["val/pose_error_m"] <= pose_error_m for m in vals)


def improving(history: list[dict], window: int, min_gain: float) -> bool:
    """the best validation score of the last ``window`` validations beats every earlier one by
    at least ``min_gain`` (the validation still improves)"""
    scores = [m["val/score"] for m in history if "val/score" in m]
    if len(scores) <= window:
        return bool(scores)
    return max(scores[-window:]) >= max(scores[:-window]) + min_gain


def load_checkpoint(path: Path) -> dict:
    """a checkpoint, tensors and plain data only (``weights_only``: a pickle's code is never run)"""
    ckpt = load_weights(path, "not a diffwalk checkpoint")
    if not isinstance(ckpt, dict):
        raise UsageError(f"{path}: not a diffwalk checkpoint (a {type(ckpt).__name__}, expected a mapping)")
    return ckpt


def existing_checkpoint(out: Path):
    p = out / "checkpoint.pt"
    return load_checkpoint(p) if p.is_file() else None
