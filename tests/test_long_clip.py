"""A 10-minute clip at 120 fps (72,000 frames) through ``diffwalk imitate``'s preprocessing: reading,
retargeting, the cycle search, the playback and the training environment, up to the moment
training starts, within 2 GB of peak memory (``-m slow``: it retargets 45,000 frames, minutes)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PEAK_LIMIT = 2 << 30
"""bytes"""

# imitate's run() up to training: _run_gradient is replaced by its first lines (the environment
# and the policy), then the peak resident memory and the time are printed as JSON
PREPROCESS = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from diffwalk.learn import imitate
from diffwalk.cli import main

def stop(cfg, art, pb, out, ckpt, progress):
    from diffwalk.envs.imitation import ImitationEnv
    from diffwalk.learn.policy import MLPPolicy
    env = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=cfg.gradient.worlds, seed=cfg.seed,
                       randomize=cfg.randomize)
    MLPPolicy(env.observation_size, env.action_size, cfg.policy)
    print(json.dumps({"peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                      "seconds": time.perf_counter() - t0, "cycle_frames": pb.frames,
                      "reference_frames": pb.ref.frame_count if hasattr(pb, "ref") else None}))
    sys.stdout.flush()
    raise SystemExit(0)

imitate._run_gradient = stop
sys.exit(main(sys.argv[1:]))
"""


def make_long_bvh(path: Path, minutes: float = 10.0, fps: float = 120.0,
                  source: Path = ROOT / "mocap" / "walk.bvh") -> int:
    """``source``'s frames tiled into a clip of ``minutes`` at ``fps`` (frame time 1/fps):
    interpolated to ``fps`` (angles the short way round), the root moved on by each tile's
    travel so that the walk goes on at its own speed; returns the frame count"""
    import numpy as np

    text = source.read_text()
    head, _, motion = text.partition("MOTION")
    lines = [ln for ln in motion.splitlines() if ln.strip()]
    src_dt = float(lines[1].split()[-1])
    table = np.array([[float(v) for v in ln.split()] for ln in lines[2:]])
    n = len(table)
    travel = (table[-1, :3] - table[0, :3]) * n / (n - 1)
    travel[1] = 0.0  # the root's height (Y up) stays
    count = int(round(minutes * 60.0 * fps))
    with open(path, "w") as f:
        f.write(f"{head}MOTION\nFrames: {count}\nFrame Time: {1.0 / fps:.10g}\n")
        for start in range(0, count, 4096):
            s = np.arange(start, min(start + 4096, count)) / fps / src_dt  # source frame, fractional
            i0 = np.floor(s).astype(int)
            w = (s - i0)[:, None]
            tile, a = np.divmod(i0, n)
            b = (a + 1) % n
            lo, hi = table[a].copy(), table[b].copy()
            hi[:, :3] += np.where((b == 0)[:, None], travel, 0.0)
            rows = lo + w * (hi - lo)
            d = (hi[:, 3:] - lo[:, 3:] + 180.0) % 360.0 - 180.0
            rows[:, 3:] = lo[:, 3:] + w * d
            rows[:, :3] += tile[:, None] * travel
            f.write("\n".join(" ".join(f"{v:.5f}" for v in row) for row in rows) + "\n")
    return count


def preprocess(clip: Path, out: Path) -> dict:
    """peak memory [bytes] and time [s] of imitate's preprocessing of ``clip``, in a process of
    its own"""
    r = subprocess.run([sys.executable, "-c", PREPROCESS, "imitate", str(clip), "--out", str(out), "--overwrite",
                        "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=3600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_make_long_bvh_reads_back(tmp_path):
    from diffwalk.motion import read

    n = make_long_bvh(tmp_path / "long.bvh", minutes=0.05, fps=120.0)
    clip = read(tmp_path / "long.bvh")
    assert clip.frame_count == n == 360 and abs(clip.fps - 120.0) < 1e-6
    x = clip.local_pos[:, 0, 0]
    assert x[-1] - x[0] > 2.0  # walks on across the tiles (3 s at about 1.2 m/s)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_ten_minute_clip_preprocessing_within_2_gb(tmp_path):
    clip = tmp_path / "ten_minutes.bvh"
    assert make_long_bvh(clip) == 72_000
    m = preprocess(clip, tmp_path / "run")
    print(f"\n10-minute clip at 120 fps: peak RSS {m['peak_rss_bytes'] / 2**20:.0f} MiB, {m['seconds']:.0f} s "
          f"to the start of training; {m}")
    assert m["peak_rss_bytes"] < PEAK_LIMIT
