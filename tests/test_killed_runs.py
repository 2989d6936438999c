"""Killed runs (issue 14): the atomic writes of diffwalk.rundir, the harness's file checks (they
find a torn file of every kind), TensorBoard's purge of a resumed run, --resume's bad use, one
killed and resumed run per command in the default suite, and the campaign (10 SIGKILLs at
random moments per command, tests/killed_runs.py) in the slow one."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import killed_runs as kr  # noqa: E402

from diffwalk.cli import main  # noqa: E402
from diffwalk.rundir import (atomic_npz, atomic_open, atomic_savefig, atomic_torch_save, atomic_write_text,  # noqa: E402
                             is_temp, make_run_dir, remove_stale_temps, resume_run_dir, temp_path, write_json)

# ------------------------------------------------------------------------------ atomic writes


def test_an_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "metrics.json"
    write_json(p, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic_open(p, "w") as f:
            f.write('{"a": 2, "b": ')
            raise RuntimeError("killed mid-write")
    assert json.loads(p.read_text()) == {"a": 1}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["metrics.json"]


def test_a_killed_writer_leaves_a_hidden_temporary_that_resume_removes(tmp_path):
    """a process SIGKILLed inside atomic_open: the file is the old version, the temporary is
    recognised as one, and resume_run_dir deletes it (and only it)"""
    p = tmp_path / "history.csv"
    atomic_write_text(p, "a,b\n1,2\n")
    code = ("import os, signal, sys; from diffwalk.rundir import atomic_open\n"
            f"with atomic_open({str(p)!r}, 'w') as f:\n"
            "    f.write('a,b\\n1,2\\n3,'); f.flush(); os.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=kr.ROOT, timeout=120)
    assert r.returncode == -signal.SIGKILL
    temps = [x for x in tmp_path.iterdir() if x.name != "history.csv"]
    assert len(temps) == 1 and is_temp(temps[0]) and temps[0].name.startswith(".history.csv.tmp-")
    assert temps[0].read_text() == "a,b\n1,2\n3,"  # the partial write is there, under its temporary name
    assert p.read_text() == "a,b\n1,2\n"
    assert kr.check_run_dir(tmp_path)["temps"] == [temps[0].name] and not kr.check_run_dir(tmp_path)["corrupt"]
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / ".policy.pt.tmp-12-0").write_bytes(b"x")
    assert resume_run_dir(tmp_path) == tmp_path
    assert sorted(str(x.relative_to(tmp_path)) for x in tmp_path.rglob("*") if x.is_file()) == ["history.csv"]


def test_temporary_names(tmp_path):
    for name in ("metrics.json", "policy.pt", "events.out.tfevents.1.host.2.0", "reference.npz"):
        t = temp_path(tmp_path / name)
        assert t.parent == tmp_path and t.name.startswith(f".{name}.tmp-{os.getpid()}-") and is_temp(t)
        assert not is_temp(tmp_path / name)
    assert temp_path(tmp_path / "a") != temp_path(tmp_path / "a")
    # earlier versions' names are temporaries too; outputs (hidden or not) are not
    for name in (".metrics.json.tmp", ".reference.npz.tmp.npz", ".convergence.tmp.png", ".motion.bvh.k2j_x.tmp"):
        assert is_temp(name), name
    for name in ("motion.bvh", ".hidden", "tmp.json", "x.tmp-1-2", ".gitignore"):
        assert not is_temp(name), name
    (tmp_path / ".a.json.tmp-1-2").write_text("{")
    (tmp_path / ".keep").write_text("")
    assert [p.name for p in remove_stale_temps(tmp_path)] == [".a.json.tmp-1-2"]
    assert (tmp_path / ".keep").exists()


def test_atomic_writers_of_every_kind(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    p = atomic_npz(tmp_path / "controls.npz", x=np.arange(3.0))
    assert p.name == "controls.npz" and list(np.load(p)["x"]) == [0.0, 1.0, 2.0]
    atomic_npz(tmp_path / "raw.bin", compressed=False, y=np.ones(2))  # no .npz appended
    assert (tmp_path / "raw.bin").is_file() and not (tmp_path / "raw.bin.npz").exists()
    atomic_torch_save({"w": torch.ones(2)}, tmp_path / "policy.pt")
    assert torch.load(tmp_path / "policy.pt", weights_only=True)["w"].sum() == 2
    fig = plt.figure()
    plt.plot([0, 1])
    atomic_savefig(fig, tmp_path / "a.png", dpi=30)
    atomic_savefig(fig, tmp_path / "a.pdf")
    plt.close(fig)
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG" and (tmp_path / "a.pdf").read_bytes()[:4] == b"%PDF"
    assert all(not is_temp(x) for x in tmp_path.iterdir())
    for f in ("controls.npz", "policy.pt", "a.png"):
        assert kr.check_file(tmp_path / f) == (True, None), f


def test_overwrite_removes_stale_temporaries_and_refusal_is_kept(tmp_path):
    from diffwalk.errors import UsageError

    out = tmp_path / "run"
    out.mkdir()
    (out / "report.json").write_text("{}\n")
    (out / ".report.json.tmp-9-9").write_text("{")
    with pytest.raises(UsageError, match="not empty"):
        make_run_dir(out, "x")
    assert (out / ".report.json.tmp-9-9").exists()
    make_run_dir(out, "x", overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    with pytest.raises(UsageError, match="--resume needs --out"):
        resume_run_dir(None)
    with pytest.raises(UsageError, match="no such run directory to resume"):
        resume_run_dir(tmp_path / "nothing")


# ------------------------------------------------------------------------------ the checks have teeth


@pytest.fixture(scope="module")
def complete_run(tmp_path_factory):
    """a directory with one complete file of each kind the runs write"""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from torch.utils.tensorboard import SummaryWriter

    from diffwalk.motion.bvh import read_bvh, write_bvh

    d = tmp_path_factory.mktemp("complete")
    write_json(d / "metrics.json", {"a": [1, 2, {"b": 3.5}], "c": "x"})
    atomic_write_text(d / "history.csv", "method,x,y\ngradient,1,2\ngradient,3,4\n")
    atomic_write_text(d / "config.yaml", "a: 1\nb:\n  c: 2\n  d: 3\n")
    write_json(d / "config.json", {"a": 1, "b": {"c": 2, "d": 3}})
    atomic_write_text(d / "evaluation.md", "# title\n\n| a | b |\n|---|---|\n| 1 | 2 |\n")
    atomic_npz(d / "reference.npz", q=np.random.default_rng(0).normal(size=(50, 20)), info=np.array('{"k": 1}'))
    atomic_torch_save({"w": torch.randn(64, 64), "b": torch.zeros(64)}, d / "policy.pt")
    fig = plt.figure(figsize=(3, 2))
    plt.plot(np.sin(np.arange(100)))
    atomic_savefig(fig, d / "plot.png", dpi=50)
    plt.close(fig)
    write_bvh(read_bvh(kr.ROOT / "mocap" / "walk.bvh"), d / "motion.bvh")
    tb = d / "tensorboard" / "gradient"
    w = SummaryWriter(log_dir=str(tb))
    for s in range(1, 30):
        w.add_scalar("train/loss", 1.0 / s, s)
    w.close()
    return d


def test_every_complete_file_passes(complete_run):
    res = kr.check_run_dir(complete_run)
    assert not res["corrupt"] and not res["temps"] and not res["notes"]
    assert len(res["files"]) == 10


@pytest.mark.parametrize("name", ["metrics.json", "history.csv", "config.yaml", "evaluation.md", "reference.npz",
                                  "policy.pt", "plot.png", "motion.bvh"])
def test_a_torn_file_of_each_kind_is_found(complete_run, tmp_path, name):
    """a file cut where a killed non-atomic write could have left it is corrupt to the checks"""
    data = (complete_run / name).read_bytes()
    mid = len(data) // 2
    while data[mid - 1:mid] == b"\n":  # inside a line
        mid -= 1
    cuts = {mid, len(data) - (2 if name.endswith(".json") else 1)}
    if name in ("config.yaml", "motion.bvh"):  # at a line's end too (a CSV or Markdown file cut there
        cuts.add(data.rindex(b"\n", 0, len(data) - 1) + 1)  # looks whole: hence the atomic writes)
    for cut in sorted(cuts):
        shutil.copy(complete_run / "config.json", tmp_path / "config.json")
        (tmp_path / name).write_bytes(data[:cut])
        ok, why = kr.check_file(tmp_path / name)
        assert not ok and why, (name, cut)


def test_tensorboard_event_files_torn_and_corrupt(complete_run, tmp_path):
    f = next((complete_run / "tensorboard" / "gradient").iterdir())
    data = f.read_bytes()
    whole, torn = kr.scan_event_file(f)
    assert whole == 30 and not torn  # the file version and 29 scalars
    g = tmp_path / f.name
    g.write_bytes(data[:-5])  # the last record torn (a kill during an append): tolerated
    assert kr.check_file(g) == (True, "torn last record (tolerated)") and kr.scan_event_file(g) == (29, True)
    b = bytearray(data)
    b[len(b) // 2] ^= 0x40  # a flipped byte inside: TensorBoard's reader stops there silently; the scan does not
    g.write_bytes(bytes(b))
    ok, why = kr.check_file(g)
    assert not ok and "CRC" in why


def test_an_unknown_kind_of_file_is_reported(tmp_path):
    (tmp_path / "out.xyz").write_text("?")
    ok, why = kr.check_file(tmp_path / "out.xyz")
    assert not ok and "no check" in why


def test_tensorboard_purge_step_replaces_the_steps_after_the_checkpoint(tmp_path):
    """what imitate's resumed writer does: the killed run logged steps 1..9, its checkpoint was at
    step 5; the resumed run's writer purges from 6 on and logs 6..9 again: TensorBoard shows each
    step once, with the resumed values"""
    from torch.utils.tensorboard import SummaryWriter

    d = tmp_path / "tb"
    w = SummaryWriter(log_dir=str(d), filename_suffix=".a")
    for s in range(1, 10):
        w.add_scalar("x", 10.0 + s, s)
    w.close()
    w = SummaryWriter(log_dir=str(d), purge_step=6, filename_suffix=".b")
    for s in range(6, 10):
        w.add_scalar("x", 20.0 + s, s)
    w.close()
    assert kr.tensorboard_scalars(tmp_path)["tb:x"] == [(s, 10.0 + s if s < 6 else 20.0 + s) for s in range(1, 10)]


def test_comparisons_find_differences(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    write_json(a / "m.json", {"x": 1.0, "time/wall_seconds": 3.0, "l": [1, 2]})
    write_json(b / "m.json", {"x": 1.0, "time/wall_seconds": 4.0, "l": [1, 2]})
    assert kr.compare_file("m.json", a / "m.json", b / "m.json", ("*wall_seconds",)) == []
    write_json(b / "m.json", {"x": 1.0 + 1e-15, "time/wall_seconds": 4.0, "l": [1, 2, 3]})
    keys = {d["key"] for d in kr.compare_file("m.json", a / "m.json", b / "m.json", ("*wall_seconds",))}
    assert keys == {"m.json:x", "m.json:l#len", "m.json:l[2]"}
    atomic_npz(a / "c.npz", x=np.zeros(3), info=np.array('{"seconds": 1, "k": 2}'))
    atomic_npz(b / "c.npz", x=np.zeros(3), info=np.array('{"seconds": 5, "k": 2}'))
    assert kr.compare_file("c.npz", a / "c.npz", b / "c.npz", ("*seconds",)) == []
    atomic_npz(b / "c.npz", x=np.array([0, 0, 1e-12]), info=np.array('{"seconds": 5, "k": 2}'))
    assert [d["key"] for d in kr.compare_file("c.npz", a / "c.npz", b / "c.npz", ("*seconds",))] == ["c.npz:x"]
    atomic_write_text(a / "h.csv", "method,x,time/wall_seconds\ng,1,0.5\n")
    atomic_write_text(b / "h.csv", "method,x,time/wall_seconds\ng,1,0.7\n")
    assert kr.compare_file("h.csv", a / "h.csv", b / "h.csv", ("*wall_seconds",)) == []
    atomic_write_text(b / "h.csv", "method,x,time/wall_seconds\ng,2,0.7\n")
    assert [d["key"] for d in kr.compare_file("h.csv", a / "h.csv", b / "h.csv", ("*wall_seconds",))] == ["h.csv:[0]/x"]


# ------------------------------------------------------------------------------ --resume's bad use


@pytest.mark.parametrize("command", [["imitate", str(kr.ROOT / "mocap" / "walk.bvh")],
                                     ["trajopt", str(kr.ROOT / "problems" / "reach_floor.yaml")],
                                     ["train", str(kr.ROOT / "problems" / "steer_stand.yaml")]])
def test_resume_bad_use_is_one_line(tmp_path, capsys, command):
    assert main(command + ["--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--resume needs --out" in err and len(err.splitlines()) == 1
    assert main(command + ["--resume", "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no such run directory to resume" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "none").exists()


def test_trajopt_resume_refuses_another_problem_or_another_command(tmp_path, capsys):
    reach, stand = str(kr.ROOT / "problems" / "reach_floor.yaml"), str(kr.ROOT / "problems" / "stand_up.yaml")
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text("{}\n")  # not a trajopt run
    assert main(["trajopt", reach, "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no problem.json: not a diffwalk trajopt run directory" in err and len(err.splitlines()) == 1
    (out / "metrics.json").unlink()
    from diffwalk.trajopt.cli import _fingerprint
    from diffwalk.trajopt.problem import load_problem

    prob = load_problem(kr.ROOT / "problems" / "reach_floor.yaml")
    write_json(out / "problem.json", {"problems": [_fingerprint(prob)], "options": {"no_replay": False}})
    write_json(out / "report.json", {"solve": {"max_violation": 0.0}, "replay": {"finite": True},
                                     "files": ["report.json"]})
    # the same problem, finished: reported, not solved again (it would take minutes)
    assert main(["trajopt", reach, "--out", str(out), "--resume"]) == 0
    assert "already finished" in capsys.readouterr().err
    # another problem, or the same with another option: refused in one line
    for extra in (["--max-seconds", "7"], ["--algorithm", "lbfgs"]):
        assert main(["trajopt", reach, "--out", str(out), "--resume"] + extra) == 2
        err = capsys.readouterr().err.strip()
        assert "made from a different problem or options" in err and len(err.splitlines()) == 1
    assert main(["trajopt", stand, "--out", str(out), "--resume"]) == 2


# ------------------------------------------------------------------------------ killed runs


def _assert_campaign(r):
    bad = [(t["trial"], t["corrupt_after_kill"], t["failed_resume"]) for t in r["records"]
           if t["corrupt_after_kill"] or t["failed_resume"]]
    assert r["corrupt_files"] == 0 and r["failed_resumes"] == 0, bad
    assert r["trials_with_differences"] == 0 and r["largest_difference"] == 0.0


@pytest.mark.parametrize("name", ["imitate-tiny", "trajopt-standing"])
def test_one_killed_run_resumes_to_the_uninterrupted_result(tmp_path, name):
    """one SIGKILL in the middle of a small run (the campaign's checks, one trial)"""
    for i, f in enumerate((0.5, 0.25, 0.1)):  # a loaded machine can make the run end before the kill
        r = kr.campaign(kr.CASES[name](tmp_path / f"case{i}"), tmp_path / f"c{i}", trials=1, log=print, fractions=[f])
        if r["killed"]:
            break
    _assert_campaign(r)
    assert r["killed"] == 1, "the kill came after the run's end: nothing was tested"
    assert r["records"][0]["resume_rc"] == r["uninterrupted"]["rc"]


@pytest.mark.slow
@pytest.mark.timeout(5400)
@pytest.mark.parametrize("name", ["imitate", "trajopt-shooting", "trajopt-collocation", "train"])
def test_killed_run_campaign(tmp_path, name):
    """issue 14's campaign: 10 SIGKILLs per command at moments spread over the run; 0 corrupt
    files, 0 failed resumes, the uninterrupted run's numbers bit for bit (wall clock aside)"""
    r = kr.campaign(kr.CASES[name](tmp_path), tmp_path / "c", trials=10, seed=14, log=print, warmup=True)
    print(json.dumps({k: v for k, v in r.items() if k != "records"}))
    _assert_campaign(r)
    assert r["killed"] >= 8
