"""``diffwalk imitate CLIPS... --out DIR`` (diffwalk.learn.batch): clips from files, folders and
globs and their run names; two tiny clips on two local workers (sub-runs, summary files); a bad
clip among good ones; a batch killed (SIGKILL of its process group) and resumed; the same
batch through a Ray head node started here, with the same numbers. Tiny budgets: the file
runs in a few minutes."""

import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import killed_runs as kr  # noqa: E402

from diffwalk.cli import main  # noqa: E402
from diffwalk.errors import UsageError  # noqa: E402
from diffwalk.learn import batch as B  # noqa: E402
from diffwalk.learn.batch_summary import COLUMNS  # noqa: E402
from diffwalk.rundir import is_temp  # noqa: E402

ROOT = kr.ROOT
CLIPS = ["mocap/walk.bvh", "mocap/deepmimic/humanoid3d_walk.txt"]  # a BVH and a DeepMimic clip
NAMES = ["walk", "humanoid3d_walk"]
TINY = kr.IMITATE_TINY + ["--steps", "48", "--video", "none", "--set", "gradient.max_minutes=60"]


def _batch_cmd(*args):
    return [sys.executable, "-m", "diffwalk", "imitate", *args]


def _env():
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _same_run(a: Path, b: Path) -> list:
    """differences of two runs of one clip: metrics.json but its wall-clock keys, and the policies"""
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    diffs = kr.compare_values(kr.flatten(ma), kr.flatten(mb), ignore=kr.WALL_IMITATE, dirs=(a, b))
    for f in ("policy.pt", "policy_last.pt", "motion.bvh"):
        if (a / f).read_bytes() != (b / f).read_bytes():
            diffs.append({"key": f})
    return diffs


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """the two tiny clips on two local workers, uninterrupted"""
    out = tmp_path_factory.mktemp("batch") / "ref"
    rc = main(["imitate", *CLIPS, "--out", str(out), "--workers", "2", *TINY])
    assert rc == 0
    return out


# ------------------------------------------------------------------------------ the clips

def test_folders_globs_and_names(tmp_path):
    d = tmp_path / "clips"
    (d / "sub").mkdir(parents=True)
    shutil.copy(ROOT / "mocap/walk.bvh", d / "walk.bvh")
    shutil.copy(ROOT / "mocap/walk.bvh", d / "sub" / "walk.bvh")
    shutil.copy(ROOT / "mocap/deepmimic/humanoid3d_walk.txt", d / "b walk.txt")
    shutil.copy(ROOT / "mocap/deepmimic/humanoid3d.txt", d / "humanoid3d.txt")  # a character file: not a clip
    (d / "notes.txt").write_text("a licence\n")
    (d / "LICENSE").write_text("MIT\n")
    got = B.expand_clips([str(d)])
    assert got == [str(d / "b walk.txt"), str(d / "walk.bvh")]  # sorted; the character file and notes left out
    # a quoted glob is expanded here; a file named twice is trained once, in the first place it came
    got = B.expand_clips([str(d / "walk.bvh"), str(d / "**" / "*.bvh")])
    assert got == [str(d / "walk.bvh"), str(d / "sub" / "walk.bvh")]
    assert B.clip_names(got) == ["clips_walk", "sub_walk"]  # a shared stem takes its folder's name
    assert B.clip_names(["a/x y.bvh", "b/x y.txt", "logs.bvh"]) == ["a_x_y", "b_x_y", "logs-clip"]
    assert B.clip_names(["a/w.bvh", "a/w.txt", "w-2.bvh"]) == ["a_w", "a_w-2", "w-2"]
    for bad, msg in ((str(d / "nope.bvh"), "no such file"), (str(d / "*.fbx"), "no clip matches"),
                     (str(tmp_path), "folder without clips")):
        with pytest.raises(UsageError, match=msg):
            B.expand_clips([bad])


def test_every_option_is_passed_on_or_handled():
    import argparse

    from diffwalk.learn import imitate

    p = argparse.ArgumentParser()
    imitate.add_arguments(p)
    dests = {a.dest for a in p._actions if a.dest != "help"}
    assert dests == set(B.PASSED) | B.OWN, dests ^ (set(B.PASSED) | B.OWN)
    ns = p.parse_args(["a.bvh", "--quick", "--set", "x=1", "--set", "y=2", "--seeds", "0", "1", "--method", "both"])
    assert B.options_argv(ns) == ["--method", "both", "--quick", "--seeds", "0", "1", "--set", "x=1", "--set", "y=2",
                                  "--no-progress"]
    assert not B.is_batch(p.parse_args(["mocap/walk.bvh"])) and not B.is_batch(p.parse_args(["missing.bvh"]))
    assert B.is_batch(p.parse_args(["mocap"])) and B.is_batch(p.parse_args(["mocap/*.bvh"]))
    assert B.is_batch(p.parse_args(["mocap/walk.bvh", "--workers", "1"]))


def test_bad_use_is_one_line_and_exit_2(tmp_path, capsys):
    cases = [(["imitate"], "give a clip"), (["imitate", *CLIPS], "need --out"),
             (["imitate", CLIPS[0], str(tmp_path / "nope.bvh"), "--out", str(tmp_path / "o")], "nope.bvh: no such"),
             (["imitate", *CLIPS, "--out", str(tmp_path / "o"), "--workers", "0"], "--workers 0"),
             (["imitate", "--out", str(tmp_path / "o"), "--resume"], "no such batch directory"),
             (["imitate", *CLIPS, "--out", str(tmp_path / "o"), "--ray", f"127.0.0.1:{_free_port()}"],
              "no Ray head node answers")]  # nobody listens at a port just freed
    for argv, msg in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()  # nothing written
    keep = tmp_path / "k"
    keep.mkdir()
    (keep / "x.txt").write_text("mine")
    assert main(["imitate", *CLIPS, "--out", str(keep)]) == 2
    assert "not empty" in capsys.readouterr().err and (keep / "x.txt").read_text() == "mine"


# ------------------------------------------------------------------------------ runs

def test_two_clips_on_two_workers(reference):
    for name in NAMES:
        assert (reference / name / "metrics.json").is_file() and (reference / "logs" / f"{name}.log").is_file()
    log = (reference / "logs" / "walk.log").read_text()
    assert "--no-progress" in log and f"env.sim_threads={max(B.cpu_count() // 2, 1)}" in log
    with open(reference / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS and [r["clip"] for r in rows] == NAMES
    for r, name in zip(rows, NAMES):
        m = json.loads((reference / name / "metrics.json").read_text())
        assert r["status"] == "finished" and float(r["pose_error_m"]) == m["test/pose_error_m"]
        assert float(r["root_error_m"]) == m["test/root_error_mean_m"] and int(r["env_steps"]) == 48
        assert int(r["falls"]) == m["test/starts"] - m["test/starts_without_fall"] and r["error"] == ""
        assert float(r["wall_seconds"]) > float(r["train_seconds"]) > 0
    s = json.loads((reference / "summary.json").read_text())
    assert s["parallel"] == 2 and s["finished"] == 2 and s["sum_clip_wall_seconds"] > 0
    assert s["wall_over_ideal"] == pytest.approx(s["total_wall_seconds"] / (s["sum_clip_wall_seconds"] / 2))
    md = (reference / "summary.md").read_text()
    assert "| walk |" in md and "pose error [m]" in md and "wall / (sum / 2)" in md
    assert (reference / "summary.png").read_bytes()[:4] == b"\x89PNG"
    state = json.loads((reference / "batch.json").read_text())
    assert [c["status"] for c in state["clips"]] == ["finished"] * 2 and len(state["sessions"]) == 1


def test_a_bad_clip_does_not_stop_the_others(tmp_path, reference, capsys):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    out = tmp_path / "b"
    capsys.readouterr()
    assert main(["imitate", str(bad), CLIPS[0], "--out", str(out), "--workers", "2", *TINY]) == 2
    err = capsys.readouterr().err
    assert "1 of 2 clips bad input" in err and str(bad) in err
    rows = {r["clip"]: r for r in csv.DictReader(open(out / "summary.csv", newline=""))}
    assert rows["broken"]["status"] == "bad input" and "broken.bvh" in rows["broken"]["error"]
    assert rows["walk"]["status"] == "finished"
    assert "bad input" in (out / "summary.md").read_text()
    assert _same_run(reference / "walk", out / "walk") == []  # the good clip as in any other batch


def test_a_killed_batch_resumes_and_ends_as_an_uninterrupted_one(tmp_path, reference):
    """one worker, killed (SIGKILL, the whole process group) when the first clip has finished
    and the second has a checkpoint; ``--resume`` (without the clips: batch.json has them)
    keeps the first and continues the second from its checkpoint"""
    out = tmp_path / "k"
    p = subprocess.Popen(_batch_cmd(*CLIPS, "--out", str(out), "--workers", "1", *TINY), cwd=ROOT, env=_env(),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    first, second = out / NAMES[0], out / NAMES[1]
    t0 = time.time()
    while p.poll() is None and not ((first / "metrics.json").is_file() and (second / "checkpoint.pt").is_file()):
        assert time.time() - t0 < 600
        time.sleep(0.005)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    assert not (second / "metrics.json").exists(), "the second clip finished before the kill"
    before = (first / "metrics.json").read_bytes()
    r = subprocess.run(_batch_cmd("--out", str(out), "--resume", "--no-progress"), cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "2 clips (1 finished earlier)" in r.stderr
    assert (first / "metrics.json").read_bytes() == before  # kept, not run again
    assert "--resume" in (out / "logs" / f"{NAMES[1]}.log").read_text().split("===")[-1]  # from its checkpoint
    for name in NAMES:
        assert _same_run(reference / name, out / name) == [], name
    s = json.loads((out / "summary.json").read_text())
    assert s["finished"] == 2 and s["sessions"] == 2
    assert not [f for f in out.rglob("*") if is_temp(f)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_head(tmp: str):
    """``ray start --head --block`` in its own process group; (process, port) once it is up"""
    port = _free_port()
    ports = {f"--{k}": str(_free_port()) for k in ("ray-client-server-port", "node-manager-port", "object-manager-port",
                                                   "dashboard-agent-grpc-port", "dashboard-agent-listen-port",
                                                   "metrics-export-port", "runtime-env-agent-port")}
    ray = str(Path(sys.executable).with_name("ray"))
    argv = [ray, "start", "--head", f"--port={port}", "--num-cpus=2", f"--temp-dir={tmp}", "--include-dashboard=false",
            "--disable-usage-stats", "--block"] + [f"{k}={v}" for k, v in ports.items()]
    log = open(Path(tmp) / "head.log", "wb")
    p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                         env=_env(), cwd=ROOT)
    t0 = time.time()
    while b"block forever" not in (Path(tmp) / "head.log").read_bytes():
        if p.poll() is not None or time.time() - t0 > 120:
            raise RuntimeError("ray start failed: " + (Path(tmp) / "head.log").read_text()[-2000:])
        time.sleep(0.2)
    return p, port


def _stop(p):
    try:
        os.killpg(p.pid, signal.SIGKILL)  # the head and every process it started (one process group)
    except ProcessLookupError:
        pass
    p.wait()


def _ray_batch(out: Path, port: int, ship: bool = False):
    env = _env()
    if ship:
        env["DIFFWALK_RAY_SHIP"] = "1"
    return subprocess.run(_batch_cmd(*CLIPS, "--out", str(out), "--ray", f"127.0.0.1:{port}", *TINY), cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=600)


def test_ray_head_node_gives_the_local_numbers(tmp_path, reference):
    """a Ray head node started here (2 CPUs), the two clips as two tasks: the same policies and
    metrics as on local workers (a clip's run is bit-reproducible given its seed; its thread
    count does not enter the numbers)"""
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths have a length limit
    p = None
    try:
        p, port = _ray_head(tmp)
        r = _ray_batch(tmp_path / "r", port)
        assert r.returncode == 0, r.stderr[-3000:]
        for name in NAMES:
            assert _same_run(reference / name, tmp_path / "r" / name) == [], name
        s = json.loads((tmp_path / "r" / "summary.json").read_text())
        assert s["backend"] == f"ray 127.0.0.1:{port}" and s["parallel"] == 2 and s["finished"] == 2
    finally:
        if p is not None:
            _stop(p)
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.mark.slow
def test_ray_without_a_shared_filesystem_ships_the_files(tmp_path, reference):
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    p = None
    try:
        p, port = _ray_head(tmp)
        r = _ray_batch(tmp_path / "s", port, ship=True)
        assert r.returncode == 0, r.stderr[-3000:]
        for name in NAMES:
            assert _same_run(reference / name, tmp_path / "s" / name) == [], name
            assert "diffwalk-batch-" in (tmp_path / "s" / "logs" / f"{name}.log").read_text()  # trained on a copy
    finally:
        if p is not None:
            _stop(p)
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.mark.slow
def test_killed_batch_campaign(tmp_path):
    """SIGKILLs at moments spread over the batch (tests/killed_runs.py, case imitate-batch):
    every file complete after each kill, and the resumed batch ends as the uninterrupted one"""
    r = kr.campaign(kr.CASES["imitate-batch"](tmp_path), tmp_path / "c", trials=4, seed=12, log=print)
    assert r["killed"] >= 3 and r["corrupt_files"] == 0 and r["failed_resumes"] == 0, r
