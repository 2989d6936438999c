"""The Ray backend of a batch of clips (``diffwalk imitate CLIPS... --out DIR --ray auto|ADDRESS``).

``ray.init(address=...)`` connects to a running cluster: ``auto`` finds it the way Ray does
(``RAY_ADDRESS``, or the cluster ``ray start --head`` started on this machine), ``HOST:PORT``
names its head node (``ray start --head --port=PORT`` there; the nodes need Python with
diffwalk installed, the same version). Each clip is one remote task (``num_cpus=1``; the
clip's subprocess runs with one thread) that runs on its node the clip's command of
:mod:`diffwalk.learn.batch` as a subprocess, ``python -m diffwalk imitate CLIP --out
DIR/<name> ...`` (with ``--resume`` where the clip's run directory exists, which a retried
task finds too): its numbers are the single run's, as with local workers. ``--workers N``
caps the clips in flight (default: all; Ray queues what the cluster's CPUs cannot take).

Files. With a **shared filesystem** (the batch directory and the clips at the same paths on
every node, e.g. NFS, or a one-machine cluster) the task works in place: the clip's run
directory and its log ``DIR/logs/<name>.log`` are written on the node, atomically as by any
run, and only its exit status, times and error line come back. A node is taken to share the
filesystem when it can read the batch's ``DIR/batch.json`` with this batch's id and the clip.
**Without one**, the clip's file and its run directory so far (for ``--resume``) go to the node
as bytes, the clip trains in a temporary directory there, and its run files and log come back
as bytes and are written into ``DIR/<name>`` here (atomically, ``metrics.json`` last). Then a
clip interrupted with the batch restarts from its beginning (its checkpoints lived on the
node), ``metrics.json``'s ``clip`` names the node's copy where the clip was given as an
absolute path, and files named by options (``--config``, a character or strength file) must
exist on the nodes at the same paths. ``DIFFWALK_RAY_SHIP=1`` ships the files even where the
filesystem is shared (a test of that path, or a check that a cluster works without one).
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

from ..errors import UsageError
from ..rundir import atomic_write_bytes, error_line

DONE_FILES = ("metrics.json", "seeds.json")
TAIL = 8000
"""the characters of a clip's log (this attempt's end) that come back for its error line"""


# ------------------------------------------------------------------------------ on the node

def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _shared(spec: dict) -> bool:
    if spec.get("ship"):
        return False
    try:
        import json

        state = json.loads(Path(spec["cwd"], spec["batch_dir"], "batch.json").read_text())
    except (OSError, ValueError):
        return False
    return state.get("id") == spec["batch_id"] and Path(spec["cwd"], spec["clip"]).is_file()


def _local_path(tmp: Path, p: str) -> Path:
    """where a driver's path goes in the node's temporary tree (relative paths stay relative)"""
    return tmp / "cwd" / p if not os.path.isabs(p) else tmp / "abs" / p.lstrip(os.sep)


def run_clip_task(spec: dict) -> dict:
    """a Ray task: run one clip's command on this node (module docstring); its exit status,
    wall seconds, host, the end of its log, and without a shared filesystem its files"""
    from .batch import child_env, error_of, start_clip

    env = child_env(spec["threads"], spec["root"])
    argv = list(spec["argv"])
    shared = _shared(spec)
    tmp = None
    if shared:
        cwd, out, log = spec["cwd"], Path(spec["cwd"], spec["out"]), str(Path(spec["cwd"], spec["log"]))
    else:
        tmp = Path(tempfile.mkdtemp(prefix="diffwalk-batch-"))
        cwd = str(tmp / "cwd")
        clip, out = _local_path(tmp, spec["clip"]), _local_path(tmp, spec["out"])
        clip.parent.mkdir(parents=True, exist_ok=True)
        clip.write_bytes(spec["clip_bytes"])
        for rel, data in (spec.get("files") or {}).items():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            (out / rel).write_bytes(data)
        out.parent.mkdir(parents=True, exist_ok=True)
        argv[0] = spec["clip"] if not os.path.isabs(spec["clip"]) else str(clip)
        argv[argv.index("--out") + 1] = spec["out"] if not os.path.isabs(spec["out"]) else str(out)
        log = str(tmp / "clip.log")
    if out.is_dir() and any(out.iterdir()):
        argv.append("--resume")
    t0 = time.perf_counter()
    p, f, offset = start_clip(argv, log, env, cwd=cwd)
    rc = p.wait()
    f.close()
    seconds = time.perf_counter() - t0
    with open(log, "rb") as fh:
        fh.seek(offset)
        text = fh.read().decode("utf-8", "replace")
    res = {"rc": rc, "seconds": seconds, "host": socket.gethostname(), "shared": shared, "tail": text[-TAIL:],
           "error": error_of(text, rc)}
    if not shared:
        res["log"] = text.encode()
        res["files"] = _files(out) if out.is_dir() else {}
        shutil.rmtree(tmp, ignore_errors=True)
    return res


# ------------------------------------------------------------------------------ the driver

def _spec(batch, job, ship: bool) -> dict:
    spec = {"name": job.name, "argv": list(job.argv), "clip": job.clip, "out": job.out, "log": job.log,
            "batch_dir": str(batch.out), "batch_id": batch.id, "cwd": os.getcwd(), "threads": 1,
            "root": _root(), "ship": ship}
    if ship:
        spec["clip_bytes"] = Path(job.clip).read_bytes()
        out = Path(job.out)
        spec["files"] = _files(out) if out.is_dir() else {}
    return spec


def _root() -> str:
    from .batch import package_root

    return package_root()


def _receive(job, res: dict) -> None:
    """write a shipped clip's files into its run directory (the finished-marker files last)
    and append its log"""
    out = Path(job.out)
    files = res.get("files") or {}
    for rel in sorted(files, key=lambda r: (Path(r).name in DONE_FILES and "/" not in r, r)):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / rel, files[rel])
    if res.get("log"):
        Path(job.log).parent.mkdir(parents=True, exist_ok=True)
        with open(job.log, "ab") as f:
            f.write(res["log"])


def _probe(address: str, timeout: float = 10.0) -> None:
    """a ``HOST:PORT`` address (or ``ray://HOST:PORT``) that takes no TCP connection is a
    :class:`UsageError` at once (``ray.init`` would retry it for minutes)"""
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        if address != "auto":
            raise UsageError(f"--ray {address}: expected auto or HOST:PORT (the head node's address)")
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise UsageError(f"--ray {address}: no Ray head node answers there ({e.strerror or e})") from None


def connect(address: str):
    """``ray``, connected to the cluster at ``address`` (a :class:`UsageError` where there is none)"""
    try:
        import ray
    except ImportError:
        raise UsageError("--ray needs the Python package 'ray' (pip install ray==2.60.0)") from None
    import logging

    _probe(address)
    try:
        ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False, configure_logging=True)
    except Exception as e:  # noqa: BLE001 - no cluster there, a bad address: bad input
        raise UsageError(f"--ray {address}: cannot connect to a Ray cluster ({error_line(e)})") from None
    return ray


def run_ray(ray, batch, jobs: list, cap: int | None, done) -> int:
    """run the jobs as Ray tasks on the cluster ``ray`` is connected to (:func:`connect`; at
    most ``cap`` in flight); ``done(job)`` after each; returns how many could run at once. Ray
    is shut down at the end."""
    from .batch import finish_job

    try:
        cpus = int(ray.cluster_resources().get("CPU", 1)) or 1
        cap = len(jobs) if cap is None else cap
        parallel = max(min(cpus, cap, len(jobs)), 1)
        ship = os.environ.get("DIFFWALK_RAY_SHIP", "") not in ("", "0")
        task = ray.remote(num_cpus=1, max_retries=1)(run_clip_task)
        pending, refs = list(jobs), {}
        try:
            while pending or refs:
                while pending and len(refs) < cap:
                    job = pending.pop(0)
                    job.status = "running"
                    refs[task.options(name=f"diffwalk-imitate-{job.name}").remote(_spec(batch, job, ship))] = (
                        job, time.perf_counter())
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
                for r in ready:
                    job, t0 = refs.pop(r)
                    try:
                        res = ray.get(r)
                    except Exception as e:  # noqa: BLE001 - the task or its node died
                        finish_job(job, 1, time.perf_counter() - t0, f"diffwalk imitate: error: the Ray task failed: "
                                                                     f"{error_line(e)}")
                    else:
                        _receive(job, res)
                        finish_job(job, res["rc"], res["seconds"], res["tail"], res["host"])
                    done(job)
        except BaseException:
            for r, (job, _t) in refs.items():
                ray.cancel(r, force=True)
                job.status = "interrupted"
            raise
        return parallel
    finally:
        ray.shutdown()
        sys.stderr.flush()
