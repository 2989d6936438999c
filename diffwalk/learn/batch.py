"""``diffwalk imitate CLIP_DIR_OR_GLOB... --out DIR``: one controller per clip, in parallel.

    diffwalk imitate clips/bandai_namco --out runs/bandai --quick               # every clip of a folder
    diffwalk imitate 'mocap/**/*.bvh' a.txt --out runs/many --workers 2         # globs (expanded here too)
    diffwalk imitate walk1.bvh walk2.bvh --out runs/w --ray auto                 # on a running Ray cluster
    diffwalk imitate walk1.bvh walk2.bvh --out runs/w --ray 10.0.0.5:6379        # on the cluster at that address
    diffwalk imitate walk1.bvh walk2.bvh --out runs/w --resume                   # continue an interrupted batch
    diffwalk imitate --out runs/w --resume                                       # the same (clips: DIR/batch.json)

The arguments are clip files, folders (their ``*.bvh`` and DeepMimic ``*.txt`` motion files,
sorted; not their subfolders) and globs (``*``, ``?``, ``[...]``, ``**``; quoted ones are
expanded here). A file named twice is trained once. Each clip trains in ``DIR/<name>`` exactly
as ``diffwalk imitate CLIP --out DIR/<name>`` with the batch's other options would (``--quick``,
``--character``, ``--method``, ``--set``, ``--seeds``, ...): ``<name>`` is the file's stem
(characters other than letters, digits, ``.``, ``_``, ``-`` as ``_``), prefixed by its folder's
name where two clips share a stem, then numbered if they still do. One clip given as a file
(without ``--workers`` / ``--ray``) is the ordinary single run.

Execution: every clip is a subprocess ``python -m diffwalk imitate CLIP --out DIR/<name>
--no-progress ...`` with its own log (``DIR/logs/<name>.log``, appended per attempt) and exit
status. ``--workers N`` (default: the clips or the CPU cores, whichever is fewer) run on this
machine; each gets ``cores // N`` threads (``env.sim_threads`` unless ``--set`` gives it, and
``OMP_NUM_THREADS`` etc.), so N workers use the cores once, not N times. ``--ray auto|ADDRESS``
runs one Ray task per clip (``num_cpus=1``, one thread; ``--workers`` then caps the clips in
flight) that starts the same subprocess on its node: see :mod:`diffwalk.learn.batch_ray` (a
shared filesystem, or the run files shipped as bytes). The numbers do not depend on the thread
count: a clip's policy and metrics are the single run's, bit for bit, on either backend.

A clip that fails (a bad file: exit 2; an exception in training: exit 1) does not stop the
others: it is listed in the summary with its error line, and the batch exits with 1 when a
training failed, else 2 when a clip was bad input, after every clip has ended.

Resume: ``--resume`` re-runs only the clips without a finished run (``metrics.json``; with
``--seeds``: ``seeds.json``), each with the single run's ``--resume`` where its directory
exists (it continues from its own checkpoint); finished clips are kept, and clips given now that
the batch lacks are added (each clip keeps its name and command line from ``batch.json``; the
single run's ``--resume`` takes its configuration from its own run). Every file the batch
writes is written atomically (:mod:`diffwalk.rundir`) but the logs (append-only, like
TensorBoard's: a kill may leave the last line torn), so a batch killed at any moment (its whole
process group, or the batch process alone: its subprocesses die with it, ``PR_SET_PDEATHSIG``)
loses nothing its clips had saved.

``DIR/batch.json`` holds the batch's state (clips, names, command lines, attempts, exit
statuses, errors, times); ``DIR/summary.csv``, ``summary.md``, ``summary.json`` and
``summary.png`` (:mod:`diffwalk.learn.batch_summary`) list per clip the test's pose error,
global root error, falls, environment steps, training and wall time and the status, and the
batch's wall time beside the sum of its clips' times.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import re
import secrets
import subprocess
import sys
import time
from pathlib import Path

from ..errors import UsageError
from ..rundir import error_line, jsonable, remove_stale_temps, write_json

CLIP_SUFFIXES = (".bvh", ".txt")
"""what a folder contributes: BVH files and DeepMimic motion files (a ``.txt`` with ``"Frames"``)"""
GLOB_SUFFIXES = CLIP_SUFFIXES + (".npz",)
"""what a glob contributes: clips and references (``.npz``)"""
RESERVED = {"logs"}
"""names of the batch's own entries in DIR, never a clip's sub-run"""
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")

# imitate's options as the batch passes them on to each clip: dest -> (flag, kind)
PASSED = {"character": ("--character", "value"), "strength": ("--strength", "value"),
          "method": ("--method", "value"), "quick": ("--quick", "flag"), "seed": ("--seed", "value"),
          "seeds": ("--seeds", "list"), "steps": ("--steps", "value"), "minutes": ("--minutes", "value"),
          "config": ("--config", "value"), "set": ("--set", "repeat"), "no_robustness": ("--no-robustness", "flag"),
          "video": ("--video", "value"), "camera": ("--camera", "value")}
OWN = {"clip", "out", "overwrite", "resume", "no_progress", "workers", "ray", "multi", "track"}
"""options the batch handles itself (``--overwrite`` and ``--resume`` per clip, ``--no-progress``
always for the clips; ``--multi`` and ``--track`` never reach a batch: they are one tracker's
run, ``diffwalk.learn.multi``)"""


def add_arguments(parser) -> None:
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="several clips: train N at a time on this machine (default: min(clips, CPU cores)); "
                             "with --ray: at most N clips in flight")
    parser.add_argument("--ray", default=None, metavar="auto|ADDRESS",
                        help="several clips: one Ray task per clip on the cluster at ADDRESS (host:port), or "
                             "auto (RAY_ADDRESS, or the cluster started on this machine); needs a shared "
                             "filesystem or ships the run files (see diffwalk.learn.batch_ray)")


# ------------------------------------------------------------------------------ the clips

def _looks_like_glob(s: str) -> bool:
    return glob.has_magic(s)


def _is_motion_txt(path: Path) -> bool:
    """a DeepMimic motion file (its ``"Frames"`` key near the start), not a character file or
    a licence"""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return False
    return b'"Frames"' in head


def _clip_like(path: Path, suffixes) -> bool:
    s = path.suffix.lower()
    if s not in suffixes or not path.is_file():
        return False
    return s != ".txt" or _is_motion_txt(path)


def expand_clips(items: list[str]) -> list[str]:
    """the clip files of ``items`` (files, folders, globs) in the order given, each folder's and
    glob's sorted, each file once (the first time); a missing file, an empty folder or a glob
    that matches no clip is a :class:`UsageError`"""
    out, seen = [], set()

    def add(p: str):
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            out.append(p)

    for item in items:
        p = Path(item)
        if p.is_file():
            add(item)
        elif p.is_dir():
            found = sorted(str(p / c.name) for c in p.iterdir() if _clip_like(p / c.name, CLIP_SUFFIXES))
            if not found:
                raise UsageError(f"{item}: a folder without clips (*.bvh, DeepMimic *.txt)")
            for f in found:
                add(f)
        elif _looks_like_glob(item):
            found = sorted(f for f in glob.glob(item, recursive=True) if _clip_like(Path(f), GLOB_SUFFIXES))
            if not found:
                raise UsageError(f"{item}: no clip matches (*.bvh, DeepMimic *.txt, *.npz)")
            for f in found:
                add(f)
        else:
            raise UsageError(f"{item}: no such file or directory")
    return out


def _safe(s: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]", "_", s).strip("._") or "clip"
    return s + "-clip" if s in RESERVED else s


def clip_names(clips: list[str]) -> list[str]:
    """a stable, unique sub-run name per clip (module docstring)"""
    names = [_safe(Path(c).stem) for c in clips]
    for stem in {n for n in names if names.count(n) > 1}:
        for i, c in enumerate(clips):
            if names[i] == stem:
                parent = Path(os.path.abspath(c)).parent.name
                names[i] = _safe(f"{parent}_{Path(c).stem}") if parent else stem
    taken: set[str] = set()
    unique = []
    for n in names:  # still shared: numbered in the order given
        cand, k = n, 2
        while cand in taken:
            cand, k = f"{n}-{k}", k + 1
        taken.add(cand)
        unique.append(cand)
    return unique


def is_batch(args) -> bool:
    """whether ``diffwalk imitate``'s arguments ask for a batch: not exactly one clip given as a
    file name, or ``--workers`` / ``--ray``"""
    clips = args.clip if isinstance(args.clip, list) else [args.clip]
    if getattr(args, "workers", None) is not None or getattr(args, "ray", None) is not None:
        return True
    if len(clips) != 1:
        return True
    c = str(clips[0])
    if getattr(args, "resume", False) and args.out is not None and (Path(args.out) / "batch.json").is_file():
        return True  # one clip of a batch given again to resume it
    return Path(c).is_dir() or (not Path(c).exists() and _looks_like_glob(c))


# ------------------------------------------------------------------------------ the jobs

@dataclasses.dataclass
class Job:
    name: str
    clip: str
    argv: list
    """the command after ``diffwalk imitate`` (the clip, --out, the options; without --resume)"""
    out: str
    log: str
    done_file: str
    attempts: int = 0
    wall_seconds: float = 0.0
    rc: int | None = None
    status: str = "pending"
    error: str | None = None
    host: str | None = None

    def state(self) -> dict:
        return dataclasses.asdict(self)


def options_argv(args) -> list[str]:
    """the batch's options as each clip's command line gets them"""
    argv = []
    for dest, (flag, kind) in PASSED.items():
        v = getattr(args, dest, None)
        if v is None or v is False or v == []:
            continue
        if kind == "flag":
            argv.append(flag)
        elif kind == "value":
            argv += [flag, str(v)]
        elif kind == "list":
            argv += [flag] + [str(x) for x in v]
        else:
            for x in v:
                argv += [flag, str(x)]
    return argv + ["--no-progress"]


def cpu_count() -> int:
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def threads_argv(args, threads: int) -> list[str]:
    """``--set env.sim_threads=T`` unless the options set it"""
    if any(str(kv).split("=", 1)[0].strip() == "env.sim_threads" for kv in (args.set or [])):
        return []
    return ["--set", f"env.sim_threads={threads}"]


def resume_argv(job: Job) -> list[str]:
    """the job's command now: ``--resume`` where its run directory exists (it continues there)"""
    out = Path(job.out)
    return job.argv + (["--resume"] if out.is_dir() and any(out.iterdir()) else [])


def child_env(threads: int, root: str | None = None) -> dict:
    """a clip's environment: its threads pinned; ``root`` (the batch's diffwalk) first on
    PYTHONPATH where it exists"""
    env = dict(os.environ)
    for k in THREAD_VARS:
        env[k] = str(threads)
    env.setdefault("MPLBACKEND", "Agg")
    if root and Path(root).is_dir():
        env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def package_root() -> str:
    return str(Path(__file__).resolve().parents[2])


def _die_with_parent():
    """a ``preexec_fn``: the clip's process gets SIGKILL when the batch process dies (Linux;
    elsewhere None)"""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    libc, parent = ctypes.CDLL(None, use_errno=True), os.getpid()  # loaded before the fork

    def preexec():
        libc.prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL
        if os.getppid() != parent:  # the parent died before that
            os._exit(137)

    return preexec


def start_clip(argv: list[str], log_path: str, env: dict, cwd: str | None = None):
    """start ``python -m diffwalk imitate ARGV`` with its output appended to ``log_path``;
    (process, log file, the log's offset where this attempt starts)"""
    Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    log = open(log_path, "ab")
    offset = log.tell()
    log.write(f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} diffwalk imitate {' '.join(argv)}\n".encode())
    log.flush()
    p = subprocess.Popen([sys.executable, "-m", "diffwalk", "imitate", *argv], stdout=log, stderr=subprocess.STDOUT,
                         stdin=subprocess.DEVNULL, env=env, cwd=cwd, preexec_fn=_die_with_parent())
    return p, log, offset


def error_of(text: str, rc: int) -> str | None:
    """a failed attempt's error line from its log (``diffwalk imitate: error: ...``, else the
    last line), or None when it succeeded"""
    if rc == 0:
        return None
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("=== ")]
    for ln in reversed(lines):
        if ln.startswith("diffwalk") and "error:" in ln:
            return ln[:300]
    if rc < 0:
        return f"killed by signal {-rc}"
    return (lines[-1][:300] if lines else f"exit status {rc}")


def status_of(rc: int | None) -> str:
    return {None: "pending", 0: "finished", 2: "bad input"}.get(rc, "failed")


# ------------------------------------------------------------------------------ the batch

class Batch:
    """the batch directory's state (``batch.json``), written atomically at every change"""

    def __init__(self, out: Path, jobs: list[Job], backend: str, parallel: int, sessions: list | None = None,
                 batch_id: str | None = None):
        self.out, self.jobs, self.backend, self.parallel = out, jobs, backend, parallel
        self.sessions = list(sessions or []) + [{"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "backend": backend,
                                                  "parallel": parallel, "wall_seconds": 0.0}]
        self.id = batch_id or secrets.token_hex(8)
        self.t0 = time.perf_counter()

    def save(self) -> None:
        self.sessions[-1]["wall_seconds"] = time.perf_counter() - self.t0
        state = {"id": self.id, "version": 1, "clips": [j.state() for j in self.jobs], "sessions": self.sessions}
        write_json(self.out / "batch.json", jsonable(state))

    def total_wall_seconds(self) -> float:
        return sum(s["wall_seconds"] for s in self.sessions[:-1]) + time.perf_counter() - self.t0


def _load_state(out: Path) -> dict | None:
    p = out / "batch.json"
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"{p}: not a diffwalk batch state ({error_line(e)})") from None
    if not isinstance(d, dict) or not isinstance(d.get("clips"), list):
        raise UsageError(f"{p}: not a diffwalk batch state (expected a mapping with 'clips')")
    return d


def _saved_jobs(prev: dict | None) -> list[Job]:
    return [Job(**{k: c[k] for k in Job.__dataclass_fields__ if k in c}) for c in (prev or {}).get("clips", [])]


def _jobs(args, out: Path, paths: list[str], prev: dict | None, threads: int) -> list[Job]:
    """the saved batch's jobs (``--resume``; each keeps its name and command line), then one
    per clip of ``paths`` that is not among them"""
    jobs = _saved_jobs(prev)
    have = {os.path.realpath(j.clip) for j in jobs}
    paths = [c for c in paths if os.path.realpath(c) not in have]
    taken = {j.name for j in jobs}
    opts = options_argv(args) + threads_argv(args, threads) + (["--overwrite"] if args.overwrite else [])
    for path, name in zip(paths, clip_names(paths)):
        while name in taken:
            name = f"{name}-new"
        taken.add(name)
        sub = out / name
        done = "seeds.json" if args.seeds else "metrics.json"
        jobs.append(Job(name=name, clip=path, argv=[path, "--out", str(sub), *opts], out=str(sub),
                        log=str(out / "logs" / f"{name}.log"), done_file=str(sub / done)))
    return jobs


def _batch_dir(args) -> tuple[Path, dict | None]:
    if args.out is None:
        raise UsageError("several clips need --out DIR (the batch: one run per clip in DIR/<clip>, a summary in DIR)")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a directory")
    if args.resume:
        if not out.is_dir():
            if not args.clip:
                raise UsageError(f"{out}: no such batch directory to resume")
            return out, None
        prev = _load_state(out)
        if prev is None and (out / "config.json").is_file():
            raise UsageError(f"{out}: a single run's directory, not a batch (resume it with one clip)")
        remove_stale_temps(out)  # nothing runs there now: the temporaries are a killed batch's
        return out, prev
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        raise UsageError(f"{out}: directory exists and is not empty (use --resume to continue, --overwrite)")
    return out, None


def run_batch(args) -> int:
    """``diffwalk imitate`` with several clips (module docstring); the exit status"""
    from .batch_summary import write_summary

    clips = args.clip if isinstance(args.clip, list) else [args.clip]
    if not clips and not args.resume:
        raise UsageError("give a clip: a file, a folder or a glob (several: one run per clip in --out DIR)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: expected a positive number")
    out, prev = _batch_dir(args)
    if not clips and prev is None:
        raise UsageError("give the clips (files, folders, globs), or --resume --out DIR of a batch")
    paths = expand_clips([str(c) for c in clips]) if clips else []  # bad input fails before anything is written
    n = len({os.path.realpath(c) for c in paths} | {os.path.realpath(c["clip"]) for c in (prev or {}).get("clips", [])})
    cpus = cpu_count()
    if args.ray is not None:
        workers, threads = args.workers, 1
    else:
        workers = args.workers or max(min(n, cpus), 1)
        threads = max(cpus // workers, 1)
    jobs = _jobs(args, out, paths, prev, threads)
    if args.ray is not None:
        from .batch_ray import connect

        ray = connect(args.ray)  # no cluster there: nothing written yet
    out.mkdir(parents=True, exist_ok=True)
    todo = []
    for j in jobs:
        if args.resume and Path(j.done_file).is_file():
            j.status, j.rc = "finished", 0
        else:
            j.status, j.rc, j.error = "pending", None, None
            todo.append(j)
    backend = (f"ray {args.ray}" if args.ray is not None else
               f"local, {workers} worker{'s' if workers != 1 else ''} x {threads} thread{'s' if threads != 1 else ''}")
    batch = Batch(out, jobs, backend, workers or 0, sessions=(prev or {}).get("sessions") if args.resume else None,
                  batch_id=(prev or {}).get("id") if args.resume else None)
    batch.save()
    kept = len(jobs) - len(todo)
    say = _Progress(len(jobs), kept, args.no_progress)
    say.line(f"{len(jobs)} clips ({kept} finished earlier), {backend}; logs in {out / 'logs'}")

    def done(job: Job):
        batch.save()
        say.done(job, _clip_line(job))
        write_summary(batch)

    try:
        if args.ray is not None:
            from .batch_ray import run_ray

            batch.parallel = run_ray(ray, batch, todo, workers, done)
        else:
            run_local(todo, workers, threads, done)
    finally:
        batch.save()
        say.close()
    summary = write_summary(batch)
    say.line(f"{out}: {summary['finished']}/{len(jobs)} clips finished; wall {summary['total_wall_seconds']:.0f} s, "
             f"clips' sum {summary['sum_clip_wall_seconds']:.0f} s; summary in {out / 'summary.md'}")
    bad = [j for j in jobs if j.rc != 0]
    if bad:
        kinds = sorted({j.status for j in bad})
        print(f"diffwalk imitate: error: {len(bad)} of {len(jobs)} clips {' or '.join(kinds)}: "
              f"{', '.join(j.clip for j in bad)} (errors in {out / 'summary.md'})", file=sys.stderr)
    if any(j.rc not in (0, 2) for j in jobs):
        return 1
    return 2 if bad else 0


def _clip_line(job: Job) -> str:
    if job.status != "finished":
        return f"{job.name}: {job.status} (exit {job.rc}): {job.error} [{job.log}]"
    try:
        m = json.loads(Path(job.out, "metrics.json").read_text())
    except (OSError, ValueError):
        return f"{job.name}: finished in {job.wall_seconds:.0f} s"
    falls = m["test/starts"] - m["test/starts_without_fall"]
    return (f"{job.name}: pose error {m['test/pose_error_m']:.4f} m, root error {m['test/root_error_mean_m']:.3f} m, "
            f"{falls}/{m['test/starts']} falls, {m['time/env_steps']:,} steps, {job.wall_seconds:.0f} s")


class _Progress:
    """a tqdm bar over the clips and one line per finished clip"""

    def __init__(self, total: int, initial: int, disabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=initial, unit="clip", desc="clips", file=sys.stderr,
                        disable=disabled, dynamic_ncols=True)

    def line(self, s: str) -> None:
        if self.bar.disable:
            print(s, file=sys.stderr, flush=True)
        else:
            self.bar.write(s, file=sys.stderr)

    def done(self, job: Job, s: str) -> None:
        self.line(s)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def finish_job(job: Job, rc: int, seconds: float, text: str, host: str | None = None) -> None:
    job.rc, job.status = rc, status_of(rc)
    if rc == 0 and not Path(job.done_file).is_file():
        job.rc, job.status = 1, "failed"
        job.error = f"exit status 0 but no {Path(job.done_file).name}"
    else:
        job.error = error_of(text, rc)
    job.attempts += 1
    job.wall_seconds += seconds
    job.host = host


def _read_from(path: str, offset: int) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


def run_local(jobs: list[Job], workers: int, threads: int, done) -> None:
    """run the jobs as subprocesses, ``workers`` at a time; ``done(job)`` after each"""
    import socket

    env, pending, running = child_env(threads, package_root()), list(jobs), {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                job = pending.pop(0)
                job.status = "running"
                p, log, offset = start_clip(resume_argv(job), job.log, env)
                running[p] = (job, log, offset, time.perf_counter())
            for p in [p for p in running if p.poll() is not None]:
                job, log, offset, t0 = running.pop(p)
                log.close()
                finish_job(job, p.returncode, time.perf_counter() - t0, _read_from(job.log, offset),
                           socket.gethostname())
                done(job)
            time.sleep(0.05)
    except BaseException:
        for p, (job, log, _o, _t) in running.items():  # Ctrl-C reached them too; anything else: stop them
            if p.poll() is None:
                p.terminate()
        for p, (job, log, _o, _t) in running.items():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            log.close()
            job.status = "interrupted"
        raise
