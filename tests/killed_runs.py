"""Killed runs (issue 14): kill a diffwalk command with SIGKILL at random moments, check every
file it left, resume it, and compare the result with an uninterrupted run.

A :class:`Case` is a command line (after ``diffwalk``, without ``--out``), the run-directory
file that holds its final numbers and the keys of it that are wall-clock time (excluded from the
comparison). :func:`campaign` runs the case once uninterrupted (the reference, and the length
of the run), then per trial:

1. starts the command as a subprocess (its own process group) and, once the run directory
   exists, kills the group with SIGKILL at a moment drawn from a seeded generator: trial i of n
   at a uniform fraction in [i/n, (i+1)/n) of the uninterrupted run from its directory's
   appearance to its end, so the moments spread over the whole run. The run's length is
   measured in the process's CPU time (from /proc; wall-clock time where there is none): on a
   machine shared with other work, wall-clock moments measured from one run land elsewhere in a
   slower or faster one, CPU-time moments do not;
2. checks every file under the run directory by its type (:func:`check_file`): a temporary file
   of an atomic write (:func:`diffwalk.rundir.is_temp`) is allowed after a kill and counted,
   anything else must be complete; a TensorBoard event file may end in one torn record (what a
   kill during the writer's append leaves; TensorBoard's reader stops there) but every record
   before it must be whole and pass its CRCs;
3. runs the same command with ``--resume``; it must exit as the uninterrupted run did, leave no
   temporary file, every file complete, the same set of files, the same numbers in the metrics
   file (wall-clock keys excluded, every other number bit for bit unless the case gives a
   tolerance), the same contents of the case's ``same`` files, and the same TensorBoard scalars
   (each tag's steps and values; wall-clock tags excluded) as the uninterrupted run.

``python tests/killed_runs.py CASE... --trials 10`` runs a campaign from the command line and
prints (and with ``--json`` writes) its numbers; ``tests/test_killed_runs.py`` holds the tests.
A new command is one more entry of :data:`CASES`.
"""

from __future__ import annotations

import csv
import dataclasses
import fnmatch
import io
import json
import math
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass
class Case:
    name: str
    argv: list
    """the command after ``diffwalk``, without ``--out`` (added) and ``--resume``"""
    metrics: str
    """the run-directory file (JSON) with the final numbers"""
    ignore: tuple = ()
    """fnmatch patterns of wall-clock keys: of the flattened JSON keys (``a/b/c``, list items
    ``a/b[3]/c``), CSV columns and TensorBoard tags"""
    same: tuple = ()
    """further run-directory files whose contents must equal the uninterrupted run's"""
    tolerance: float = 0.0
    """largest accepted |difference| of a number (0: bit for bit)"""
    cpu_clock: bool = True
    """place the kill moments by the process's CPU time (else by wall-clock time: for a command
    whose work is in subprocesses, whose CPU time reaches the parent only when they end)"""
    timeout: float = 1200.0
    env: dict = dataclasses.field(default_factory=dict)
    root: Path = ROOT
    """the tree the command runs in (its working directory, first on PYTHONPATH): this checkout,
    or a frozen copy of it (``--root``) while others edit this one"""


# ------------------------------------------------------------------------------ file checks


def _json(path: Path):
    def bad(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=bad)


def _check_json(path: Path):
    _json(path)


def _check_text(path: Path):
    text = path.read_bytes().decode("utf-8")
    if not text or not text.endswith("\n"):
        raise ValueError("empty or not ending in a newline")


def _check_log(path: Path):
    """a batch's clip log (diffwalk.learn.batch): append-only, like TensorBoard's events; a kill
    may leave its last line torn, so only that it reads"""
    path.read_bytes()


def _check_csv(path: Path):
    _check_text(path)
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    if not rows or not rows[0]:
        raise ValueError("no header")
    short = [i for i, r in enumerate(rows) if len(r) != len(rows[0])]
    if short:
        raise ValueError(f"row {short[0]} has {len(rows[short[0]])} fields, the header {len(rows[0])}")


def _check_yaml(path: Path):
    import yaml

    _check_text(path)
    d = yaml.safe_load(path.read_text(encoding="utf-8"))
    if not isinstance(d, dict):
        raise ValueError(f"not a mapping ({type(d).__name__})")
    twin = path.with_suffix(".json")  # config.yaml beside config.json: a cut at a line end parses
    if twin.is_file() and _json(twin) != d:
        raise ValueError(f"differs from {twin.name}")


def _check_npz(path: Path):
    with np.load(path, allow_pickle=False) as z:
        if not z.files:
            raise ValueError("no arrays")
        for k in z.files:
            z[k]  # reads and CRC-checks each member


def _check_pt(path: Path):
    import torch

    torch.load(path, weights_only=True)


def _check_png(path: Path):
    from PIL import Image

    if not path.read_bytes().endswith(b"IEND\xaeB`\x82"):
        raise ValueError("no IEND chunk at the end")
    with Image.open(path) as im:
        im.load()


def _check_gif(path: Path):
    from PIL import Image, ImageSequence

    if not path.read_bytes().endswith(b";"):
        raise ValueError("no trailer")
    with Image.open(path) as im:
        for fr in ImageSequence.Iterator(im):
            fr.load()


def _check_glb(path: Path):
    b = path.read_bytes()
    if len(b) < 20 or b[:4] != b"glTF":
        raise ValueError("no glTF header")
    _, length = struct.unpack("<II", b[4:12])
    if length != len(b):
        raise ValueError(f"header says {length} bytes, the file has {len(b)}")
    n, kind = struct.unpack("<II", b[12:20])
    if kind != 0x4E4F534A:
        raise ValueError("first chunk is not JSON")
    json.loads(b[20:20 + n])


def _check_mp4(path: Path):
    b = path.read_bytes()
    pos, kinds = 0, []
    while pos < len(b):
        if len(b) - pos < 8:
            raise ValueError("torn box header")
        size, kind = struct.unpack(">I4s", b[pos:pos + 8])
        if size == 1:
            size = struct.unpack(">Q", b[pos + 8:pos + 16])[0]
        elif size == 0:
            size = len(b) - pos
        if size < 8 or pos + size > len(b):
            raise ValueError(f"box {kind!r} runs past the end")
        kinds.append(kind)
        pos += size
    if b"ftyp" not in kinds or b"moov" not in kinds:
        raise ValueError(f"boxes {kinds}: no ftyp or moov")


def _check_bvh(path: Path):
    from diffwalk.motion.bvh import read_bvh

    _check_text(path)
    if read_bvh(path).frame_count < 1:
        raise ValueError("no frames")


def _check_xml(path: Path):
    import xml.etree.ElementTree as ET

    ET.parse(path)


def scan_event_file(path: Path) -> tuple[int, bool]:
    """(whole records, torn tail) of a TFRecord file; a bad CRC raises ValueError"""
    from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c

    b = path.read_bytes()
    pos, whole = 0, 0
    while pos < len(b):
        if len(b) - pos < 12:
            return whole, True
        (n,), (lcrc,) = struct.unpack("<Q", b[pos:pos + 8]), struct.unpack("<I", b[pos + 8:pos + 12])
        if masked_crc32c(b[pos:pos + 8]) != lcrc:
            raise ValueError(f"record {whole}: bad length CRC at byte {pos}")
        end = pos + 12 + n + 4
        if end > len(b):
            return whole, True
        if masked_crc32c(b[pos + 12:pos + 12 + n]) != struct.unpack("<I", b[end - 4:end])[0]:
            raise ValueError(f"record {whole}: bad data CRC at byte {pos}")
        whole += 1
        pos = end
    return whole, False


def _check_events(path: Path):
    """every record whole and CRC-checked but a torn last one; TensorBoard's own reader reads
    every whole record"""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    whole, torn = scan_event_file(path)
    read = sum(1 for _ in EventFileLoader(str(path)).Load())
    if read != whole:
        raise ValueError(f"TensorBoard's reader read {read} of {whole} whole records")
    return "torn last record (tolerated)" if torn else None


# What "complete" means per kind: JSON parses (strictly: no NaN); CSV ends in a newline and every
# row has the header's fields; YAML parses to a mapping, ends in a newline and equals its .json
# twin where there is one (config.yaml); NPZ opens with allow_pickle=False and every member reads
# (zip CRCs); .pt loads with weights_only=True; PNG ends in its IEND chunk and decodes; GIF ends
# in its trailer and every frame decodes; GLB's header length is the file's and its JSON chunk
# parses; MP4's boxes tile the file and include ftyp and moov; BVH ends in a newline and
# diffwalk's reader (which checks the declared frame count) reads it; Markdown and text decode as
# UTF-8 and end in a newline. A CSV or Markdown file cut exactly at a line's end cannot be told
# from a shorter whole one: that is what the atomic writes are for, and the resumed run's final
# files are compared with the uninterrupted run's.
CHECKS = {".json": _check_json, ".csv": _check_csv, ".yaml": _check_yaml, ".yml": _check_yaml, ".npz": _check_npz,
          ".pt": _check_pt, ".png": _check_png, ".gif": _check_gif, ".glb": _check_glb, ".mp4": _check_mp4,
          ".bvh": _check_bvh, ".md": _check_text, ".txt": _check_text, ".html": _check_text, ".xml": _check_xml,
          ".log": _check_log}


def is_event_file(path: Path) -> bool:
    return path.name.startswith("events.out.tfevents.")


def check_file(path: Path) -> tuple[bool, str | None]:
    """(complete, note): whether the file loads completely by its type; note: why not, or a
    tolerated imperfection (a torn last TensorBoard record)"""
    try:
        if is_event_file(path):
            return True, _check_events(path)
        check = CHECKS.get(path.suffix.lower())
        if check is None:
            return False, "no check for this kind of file (add one to killed_runs.CHECKS)"
        check(path)
        return True, None
    except Exception as e:  # noqa: BLE001 - any failure to load is a corrupt file
        return False, f"{type(e).__name__}: {str(e).strip().splitlines()[0][:160] if str(e).strip() else ''}"


def check_run_dir(out: Path) -> dict:
    """every file under ``out``: {"temps": [...], "corrupt": {file: why}, "notes": {file: note},
    "files": [...]} (paths relative to ``out``)"""
    from diffwalk.rundir import is_temp

    res = {"temps": [], "corrupt": {}, "notes": {}, "files": []}
    if not out.exists():
        return res
    for p in sorted(out.rglob("*")):
        if not p.is_file():
            continue
        rel = str(p.relative_to(out))
        if is_temp(p):
            res["temps"].append(rel)
            continue
        res["files"].append(rel)
        ok, note = check_file(p)
        if not ok:
            res["corrupt"][rel] = note
        elif note:
            res["notes"][rel] = note
    return res


def file_set(files: list[str]) -> set[str]:
    """the run's files with TensorBoard's event files (named by time, host and pid) as one
    ``<dir>/events.*`` each"""
    return {str(Path(f).parent / "events.*") if is_event_file(Path(f)) else f for f in files}


# ------------------------------------------------------------------------------ comparisons


def flatten(x, prefix: str = "") -> dict:
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out.update(flatten(v, f"{prefix}/{k}" if prefix else str(k)))
        return out
    if isinstance(x, list):
        out = {f"{prefix}#len": len(x)}
        for i, v in enumerate(x):
            out.update(flatten(v, f"{prefix}[{i}]"))
        return out
    return {prefix: x}


def _ignored(key: str, patterns) -> bool:
    return any(fnmatch.fnmatchcase(key, p) for p in patterns)


def _num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def compare_values(a: dict, b: dict, ignore=(), tolerance: float = 0.0, where: str = "", dirs=None) -> list[dict]:
    """differences of two flattened mappings (keys matching ``ignore`` left out): a number
    differs by more than ``tolerance``, or anything else is unequal; ``dirs``: the two run
    directories, which string values may name (each read as ``<RUN>``)"""
    diffs = []
    for k in sorted(set(a) | set(b)):
        if _ignored(k, ignore):
            continue
        u, v = a.get(k, "<missing>"), b.get(k, "<missing>")
        if dirs is not None and isinstance(u, str) and isinstance(v, str):
            u, v = u.replace(str(dirs[0]), "<RUN>"), v.replace(str(dirs[1]), "<RUN>")
        if _num(u) and _num(v):
            d = abs(float(u) - float(v)) if math.isfinite(float(u)) and math.isfinite(float(v)) else (
                0.0 if (float(u) == float(v) or (math.isnan(float(u)) and math.isnan(float(v)))) else math.inf)
            if d > tolerance:
                diffs.append({"key": where + k, "uninterrupted": u, "resumed": v, "abs": d})
        elif u != v:
            diffs.append({"key": where + k, "uninterrupted": u, "resumed": v, "abs": math.inf})
    return diffs


def _tensors(x, prefix=""):
    import torch

    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out.update(_tensors(v, f"{prefix}/{k}"))
        return out
    if isinstance(x, (list, tuple)):
        out = {}
        for i, v in enumerate(x):
            out.update(_tensors(v, f"{prefix}[{i}]"))
        return out
    if torch.is_tensor(x):
        return {prefix: x.detach().cpu().numpy()}
    return {prefix: x}


def _arrays_equal(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and bool(
            np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    return a == b


def compare_file(name: str, a: Path, b: Path, ignore=(), tolerance: float = 0.0, dirs=None) -> list[dict]:
    """differences between two versions of a run-directory file, by its type (``dirs``: of
    :func:`compare_values`)"""
    suf = a.suffix.lower()
    if not a.is_file() or not b.is_file():
        return [{"key": name, "uninterrupted": a.is_file(), "resumed": b.is_file(), "abs": math.inf}]
    if suf == ".json":
        return compare_values(flatten(_json(a)), flatten(_json(b)), ignore, tolerance, f"{name}:", dirs)
    if suf == ".csv":
        ra = list(csv.DictReader(io.StringIO(a.read_text(encoding="utf-8"))))
        rb = list(csv.DictReader(io.StringIO(b.read_text(encoding="utf-8"))))
        fa = {f"[{i}]/{k}": _maybe_float(v) for i, r in enumerate(ra) for k, v in r.items() if not _ignored(k, ignore)}
        fb = {f"[{i}]/{k}": _maybe_float(v) for i, r in enumerate(rb) for k, v in r.items() if not _ignored(k, ignore)}
        fa["#rows"], fb["#rows"] = len(ra), len(rb)
        return compare_values(fa, fb, (), tolerance, f"{name}:")
    if suf in (".npz", ".pt"):
        if suf == ".npz":
            with np.load(a, allow_pickle=False) as za, np.load(b, allow_pickle=False) as zb:
                ta, tb = {k: za[k] for k in za.files}, {k: zb[k] for k in zb.files}
        else:
            import torch

            ta, tb = _tensors(torch.load(a, weights_only=True)), _tensors(torch.load(b, weights_only=True))
        diffs = []
        for k in sorted(set(ta) | set(tb)):
            if _ignored(k, ignore):
                continue
            ja, jb = _json_member(ta.get(k)), _json_member(tb.get(k))
            if ja is not None and jb is not None:  # metadata as JSON text (Reference.info): its wall-clock keys ignored
                diffs += compare_values(flatten(ja), flatten(jb), ignore, tolerance, f"{name}:{k}:", dirs)
                continue
            if k not in ta or k not in tb or not _arrays_equal(ta[k], tb[k]):
                u, v = ta.get(k), tb.get(k)
                d = math.inf
                if (isinstance(u, np.ndarray) and isinstance(v, np.ndarray) and u.shape == v.shape
                        and u.dtype.kind == "f"):
                    d = float(np.nanmax(np.abs(u - v))) if u.size else 0.0
                if d > tolerance:
                    diffs.append({"key": f"{name}:{k}", "uninterrupted": "array", "resumed": "array", "abs": d})
        return diffs
    if a.read_bytes() != b.read_bytes():
        return [{"key": name, "uninterrupted": "bytes", "resumed": "bytes", "abs": math.inf}]
    return []


def _json_member(a):
    """a 0-d string array holding a JSON object, parsed; else None"""
    if isinstance(a, np.ndarray) and a.ndim == 0 and a.dtype.kind == "U":
        try:
            v = json.loads(str(a))
        except ValueError:
            return None
        return v if isinstance(v, (dict, list)) else None
    return None


def _maybe_float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def tensorboard_scalars(out: Path) -> dict:
    """{"<dir>:<tag>": [(step, value), ...]} of every directory of event files under ``out``,
    as TensorBoard shows them (its EventAccumulator: purges and out-of-order steps applied)"""
    from tensorboard.backend.event_processing.event_accumulator import SCALARS, EventAccumulator

    res = {}
    for d in sorted({p.parent for p in out.rglob("events.out.tfevents.*")}):
        acc = EventAccumulator(str(d), size_guidance={SCALARS: 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            res[f"{d.relative_to(out)}:{tag}"] = [(e.step, e.value) for e in acc.Scalars(tag)]
    return res


def compare_tensorboard(a: Path, b: Path, ignore=(), tolerance: float = 0.0) -> list[dict]:
    sa, sb = tensorboard_scalars(a), tensorboard_scalars(b)
    diffs = []
    for k in sorted(set(sa) | set(sb)):
        if _ignored(k.split(":", 1)[1], ignore):
            continue
        u, v = sa.get(k, []), sb.get(k, [])
        steps_u, steps_v = [s for s, _ in u], [s for s, _ in v]
        if steps_u != steps_v:
            i = next((j for j, (x, y) in enumerate(zip(steps_u, steps_v)) if x != y), min(len(steps_u), len(steps_v)))
            diffs.append({"key": f"tensorboard {k}: steps", "uninterrupted": steps_u[max(i - 2, 0):i + 3],
                          "resumed": steps_v[max(i - 2, 0):i + 3], "abs": math.inf})
            continue
        d = max((abs(x - y) for (_, x), (_, y) in zip(u, v)), default=0.0)
        if d > tolerance:
            diffs.append({"key": f"tensorboard {k}", "uninterrupted": "values", "resumed": "values", "abs": d})
    return diffs


# ------------------------------------------------------------------------------ running


def command(case: Case, out: Path, resume: bool = False) -> list[str]:
    return [sys.executable, "-m", "diffwalk", *case.argv, "--out", str(out)] + (["--resume"] if resume else [])


def _environ(case: Case) -> dict:
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(case.root)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.update(case.env)
    return env


def _start(case: Case, argv: list[str], log: Path):
    f = open(log, "wb")
    p = subprocess.Popen(argv, cwd=case.root, env=_environ(case), stdout=f, stderr=subprocess.STDOUT,
                         stdin=subprocess.DEVNULL, start_new_session=True)
    return p, f


def _tail(log: Path, n: int = 1500) -> str:
    try:
        return log.read_bytes()[-n:].decode("utf-8", "replace")
    except OSError:
        return ""


def cpu_seconds(pid: int) -> float | None:
    """the CPU time [s] a process used so far (user and system, with its waited-for children),
    from /proc; None where there is none (not Linux, or the process has gone)"""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")  # utime stime cutime cstime


def run_to_end(case: Case, out: Path, log: Path, resume: bool = False) -> dict:
    """run the command to its end; {"rc", "seconds", "dir_seconds" (when the run directory
    appeared), "cpu", "dir_cpu" (the process's CPU time [s] at its end and then; None without
    /proc)}"""
    p, f = _start(case, command(case, out, resume), log)
    t0 = time.perf_counter()
    dir_t = dir_cpu = cpu = None
    try:
        while p.poll() is None:
            c = cpu_seconds(p.pid)
            cpu = c if c is not None else cpu
            if dir_t is None and out.exists():
                dir_t, dir_cpu = time.perf_counter() - t0, cpu
            if time.perf_counter() - t0 > case.timeout:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
                raise TimeoutError(f"{case.name}: ran past {case.timeout} s; {_tail(log)}")
            time.sleep(0.01)
    finally:
        f.close()
    return {"rc": p.returncode, "seconds": time.perf_counter() - t0, "dir_seconds": dir_t, "cpu": cpu,
            "dir_cpu": dir_cpu}


def run_and_kill(case: Case, out: Path, log: Path, delay: float, cpu_target: float | None = None) -> dict:
    """start the command, wait until its run directory exists, then SIGKILL its process group
    once it has used ``cpu_target`` seconds of CPU (when given and /proc has it: a measure of its
    progress that the machine's other load does not stretch), else ``delay`` seconds after the
    directory appeared; {"killed": whether it was still running, "at": seconds after the
    directory appeared, "cpu": its CPU time then, "rc"}"""
    p, f = _start(case, command(case, out), log)
    t0 = time.perf_counter()
    cpu = None
    try:
        while p.poll() is None and not out.exists():
            if time.perf_counter() - t0 > case.timeout:
                break
            time.sleep(0.002)
        t_dir = time.perf_counter()
        while p.poll() is None:
            c = cpu_seconds(p.pid)
            cpu = c if c is not None else cpu
            if cpu_target is not None and c is not None:
                if c >= cpu_target:
                    break
            elif time.perf_counter() - t_dir >= delay:
                break
            time.sleep(0.002)
        killed = p.poll() is None
        if killed:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    finally:
        f.close()
    return {"killed": killed, "at": time.perf_counter() - t_dir, "cpu": cpu, "rc": p.returncode}


def campaign(case: Case, workdir: Path, trials: int, seed: int = 0, log=print, reference: dict | None = None,
             fractions: list[float] | None = None, warmup: bool = False) -> dict:
    """the campaign of one case (module docstring); its numbers and each trial's record.
    ``fractions``: the kill moments as fractions of the run instead of the seeded draw;
    ``warmup``: one run first, not used, so that the uninterrupted run's length (the span of
    the moments) is not a first run's (Warp's kernel cache, the file cache)"""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ref_out = workdir / "uninterrupted"
    if warmup and reference is None:
        shutil.rmtree(workdir / "warmup", ignore_errors=True)
        w = run_to_end(case, workdir / "warmup", workdir / "warmup.log")
        log(f"{case.name}: warm-up run: exit {w['rc']} in {w['seconds']:.1f} s")
        shutil.rmtree(workdir / "warmup", ignore_errors=True)
    if reference is None:
        if ref_out.exists():
            shutil.rmtree(ref_out)
        reference = run_to_end(case, ref_out, workdir / "uninterrupted.log")
        log(f"{case.name}: uninterrupted run: exit {reference['rc']} in {reference['seconds']:.1f} s "
            f"({reference['cpu']} CPU-s), its directory from {reference['dir_seconds']:.1f} s ({reference['dir_cpu']} CPU-s)")
    ref_check = check_run_dir(ref_out)
    if ref_check["corrupt"] or ref_check["temps"] or not (ref_out / case.metrics).is_file():
        raise AssertionError(f"{case.name}: the uninterrupted run is not complete: {ref_check}; "
                             f"{_tail(workdir / 'uninterrupted.log')}")
    ref_files = file_set(ref_check["files"])
    # the moments: over the run once its directory exists, in CPU time where /proc has it (else
    # wall-clock time); a little less than all of it: a kill after the end tests nothing new
    span = 0.95 * max(reference["seconds"] - (reference["dir_seconds"] or 0.0), 0.5)
    use_cpu = case.cpu_clock and reference.get("cpu") is not None and reference.get("dir_cpu") is not None
    cpu_span = 0.95 * max(reference["cpu"] - reference["dir_cpu"], 0.5) if use_cpu else None
    rng = np.random.default_rng(seed)
    records = []
    for i in range(trials):
        u = rng.uniform()
        frac = float(fractions[i] if fractions else (i + u) / trials)
        delay = frac * span
        out = workdir / f"trial-{i}"
        if out.exists():
            shutil.rmtree(out)
        k = run_and_kill(case, out, workdir / f"trial-{i}.log", delay,
                         reference["dir_cpu"] + frac * cpu_span if use_cpu else None)
        after_kill = check_run_dir(out)
        rec = {"trial": i, "fraction": round(frac, 3), "killed_after_s": round(k["at"], 2),
               "killed_at_cpu_s": None if k["cpu"] is None else round(k["cpu"], 2), "killed": k["killed"],
               "dir_existed": out.exists(), "temps_after_kill": after_kill["temps"],
               "corrupt_after_kill": after_kill["corrupt"], "notes_after_kill": after_kill["notes"],
               "files_after_kill": len(after_kill["files"])}
        r = run_to_end(case, out, workdir / f"trial-{i}-resume.log", resume=True)
        after = check_run_dir(out)
        rec.update({"resume_rc": r["rc"], "resume_seconds": round(r["seconds"], 2),
                    "temps_after_resume": after["temps"],
                    "corrupt_after_resume": after["corrupt"],
                    "missing_after_resume": sorted(ref_files - file_set(after["files"])),
                    "extra_after_resume": sorted(file_set(after["files"]) - ref_files)})
        diffs = []
        if r["rc"] == reference["rc"] and (out / case.metrics).is_file():
            for name in (case.metrics, *case.same):
                diffs += compare_file(name, ref_out / name, out / name, case.ignore, case.tolerance, (ref_out, out))
            diffs += compare_tensorboard(ref_out, out, case.ignore, case.tolerance)
        rec["differences"] = diffs
        why = []
        if r["rc"] != reference["rc"]:
            tail = _tail(workdir / f"trial-{i}-resume.log", 600)
            why.append(f"exit {r['rc']} (uninterrupted: {reference['rc']}): {tail}")
        for key in ("temps_after_resume", "corrupt_after_resume", "missing_after_resume", "extra_after_resume"):
            if rec[key]:
                why.append(f"{key}: {rec[key]}")
        if diffs:
            why.append(f"{len(diffs)} differences, e.g. {diffs[:3]}")
        rec["failed_resume"] = why
        records.append(rec)
        when = "killed" if k["killed"] else "had ended"
        at = (f"{k['cpu']:.1f} CPU-s of {reference['cpu']:.1f}" if use_cpu and k["cpu"] is not None
              else f"{k['at']:.1f} s of {span:.1f}")
        log(f"{case.name} trial {i}: kill at {100 * frac:.0f}% ({at}, {k['at']:.1f} s after the directory; {when}), "
            f"{len(after_kill['files'])} files, {len(after_kill['temps'])} temporary, "
            f"{len(after_kill['corrupt'])} corrupt{' ' + str(after_kill['corrupt']) if after_kill['corrupt'] else ''}"
            f"{' ' + str(after_kill['notes']) if after_kill['notes'] else ''}; resume: exit {r['rc']} in "
            f"{r['seconds']:.1f} s, {'ok' if not why else 'FAILED: ' + '; '.join(why)[:800]}")
    return {"case": case.name, "command": " ".join(["diffwalk", *case.argv, "--out", "DIR"]), "seed": seed,
            "root": str(case.root),
            "uninterrupted": reference, "trials": len(records),
            "killed": sum(r["killed"] for r in records),
            "corrupt_files": sum(len(r["corrupt_after_kill"]) for r in records),
            "temporary_files_after_kill": sum(len(r["temps_after_kill"]) for r in records),
            "torn_tensorboard_records": sum(len(r["notes_after_kill"]) for r in records),
            "failed_resumes": sum(bool(r["failed_resume"]) for r in records),
            "trials_with_differences": sum(bool(r["differences"]) for r in records),
            "largest_difference": max((d["abs"] for r in records for d in r["differences"]), default=0.0),
            "records": records}


# ------------------------------------------------------------------------------ the cases

WALL_IMITATE = ("*wall_seconds", "*env_steps_per_second", "*robustness_seconds", "robustness/seconds/*",
                "seconds", "cpu_seconds")
"""imitate's wall-clock numbers: metrics.json's ``time/wall_seconds``, ``time/run_wall_seconds``,
``time/env_steps_per_second``, ``time/robustness_seconds``, ``robustness/seconds/...`` (also in
evaluation.json), history.csv's and TensorBoard's ``time/wall_seconds`` and
``time/env_steps_per_second``, and the retargeter's ``seconds`` and ``cpu_seconds`` in
reference.npz's info"""

WALL_TRAJOPT = ("*seconds", "*seconds/*", "*seconds_in_evaluations", "*function_evaluation_share")
"""trajopt's wall-clock numbers in report.json (and in the solver report that reference.npz's
info repeats): ``solve/seconds``, ``cpu_seconds``, ``setup_seconds``,
``seconds_in_evaluations``, ``function_evaluation_seconds/...``, ``function_evaluation_share``,
``phases[i]/seconds``, ``replay/seconds``, ``total_seconds``"""

IMITATE_TINY = ["--set", "gradient.worlds=4", "--set", "gradient.horizon=2", "--set", "gradient.eval_every=5",
                "--set", "gradient.eval_seconds=0.5", "--set", "gradient.checkpoint_every=2", "--set", "eval.seconds=1",
                "--set", "policy.hidden=[32]", "--set", "eval.starts=2", "--no-progress", "--no-robustness"]


def imitate_case(quick: bool = True) -> Case:
    """``diffwalk imitate mocap/walk.bvh --quick`` made short (about a minute on one core, with
    the robustness tests: every output of a run); ``quick=False``: the tiny run of the default
    suite (about 15 s, no robustness tests)"""
    if quick:
        argv = ["imitate", "mocap/walk.bvh", "--quick", "--steps", "960", "--set", "eval.seconds=2",
                "--set", "eval.starts=4", "--set", "gradient.checkpoint_every=2", "--set", "gradient.eval_every=5",
                "--set", "gradient.eval_seconds=1", "--set", "gradient.max_minutes=60", "--no-progress"]
        same = ("policy.pt", "policy_last.pt", "history.csv", "motion.bvh", "evaluation.json", "reference.npz")
    else:
        argv = ["imitate", "mocap/walk.bvh", "--steps", "48", "--set", "gradient.max_minutes=60", *IMITATE_TINY]
        same = ("policy.pt", "policy_last.pt", "history.csv", "motion.bvh")
    return Case("imitate" if quick else "imitate-tiny", argv, "metrics.json", WALL_IMITATE, same)


def imitate_batch_case() -> Case:
    """``diffwalk imitate CLIP CLIP --workers 2`` (diffwalk.learn.batch): two tiny clips (the
    suite's tiny run) in one batch; its summary.json, each clip's metrics.json and policies
    compared (wall-clock keys, the attempts and sessions of a resumed batch ignored)"""
    argv = ["imitate", "mocap/walk.bvh", "mocap/deepmimic/humanoid3d_walk.txt", "--workers", "2", "--steps", "48",
            "--video", "none", "--set", "gradient.max_minutes=60", *IMITATE_TINY]
    same = tuple(f"{n}/{f}" for n in ("walk", "humanoid3d_walk")
                 for f in ("metrics.json", "policy.pt", "policy_last.pt", "history.csv", "motion.bvh"))
    ignore = WALL_IMITATE + ("*train_seconds", "*attempts", "sessions", "wall_over_ideal")
    return Case("imitate-batch", argv, "summary.json", ignore, same, cpu_clock=False)


SHOOTING_PROBLEM = """\
# killed-run campaign: a short tracking problem (the walker, 12 physics steps in 2 segments)
method: multiple_shooting
character: walker
strength: human
reference: {clip: %(clip)s}
horizon: {seconds: 0.16}
segments: 2
objective: {track: 1.0, effort: 0.001}
solver: {max_seconds: 3000, window: 0, max_iter: %(iters)d, inner_iter: 20, outer_iter: 6}
"""

STANDING_PROBLEM = """\
# killed-run test: the walker standing, 12 physics steps in 2 segments, no clip
method: multiple_shooting
character: walker
strength: human
horizon: {seconds: 0.16}
segments: 2
start: {source: standing, free: false}
objective: {final_pose: 1.0, effort: 0.01, smooth: 0.01}
constraints:
  - {quantity: com_height, at: end, min: 0.5}
solver: {max_seconds: 3000, window: 0, max_iter: %(iters)d, inner_iter: 20, outer_iter: 6}
"""

COLLOCATION_PROBLEM = """\
# killed-run campaign: the walker standing still, 2 trapezoidal intervals (a short solve: the
# writing of the outputs is about a quarter of the run)
speed: 0.0
half_period: 0.3
mesh: {intervals: 2, method: trapezoidal}
solver: {max_iter: 300}
cost: {smoothness: 0.01}
"""


def trajopt_case(kind: str, workdir: Path, iters: int = 120) -> Case:
    """``diffwalk trajopt PROBLEM.yaml`` on a small problem written into ``workdir``: ``shooting``
    (tracking walk.bvh; it ends by its evaluation budget, never by its wall-clock one),
    ``standing`` (shooting without a clip: shorter) or ``collocation``"""
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / f"{kind}.yaml"
    text = {"shooting": SHOOTING_PROBLEM % {"clip": ROOT / "mocap" / "walk.bvh", "iters": iters},
            "standing": STANDING_PROBLEM % {"iters": iters}, "collocation": COLLOCATION_PROBLEM}[kind]
    path.write_text(text)
    same = ("controls.npz", "motion.bvh", "reference.npz") if kind != "collocation" else (
        "solution.npz", "gait.bvh", "replay.bvh", "reference.npz")
    return Case(f"trajopt-{kind}", ["trajopt", str(path)], "report.json", WALL_TRAJOPT, same)


WALL_TRAIN = ("*wall_seconds", "*env_steps_per_second", "*test_seconds")
"""train's wall-clock numbers: metrics.json's ``time/wall_seconds``, ``time/run_wall_seconds``,
``time/test_seconds``, history.csv's and TensorBoard's ``time/wall_seconds`` and
``time/env_steps_per_second``"""


def train_case() -> Case:
    """``diffwalk train problems/steer_all.yaml --quick`` made short (a minute or two: training,
    validations, checkpoints, the test over command schedules, every output)"""
    argv = ["train", "problems/steer_all.yaml", "--quick", "--steps", "192", "--set", "gradient.worlds=4",
            "--set", "gradient.horizon=4", "--set", "gradient.checkpoint_every=2", "--set", "evaluation.eval_every=5",
            "--set", "evaluation.test_schedules=2", "--set", "evaluation.test_seconds=3",
            "--set", "evaluation.validation_seconds=1", "--set", "evaluation.stand_seconds=2", "--no-progress"]
    same = ("policy.pt", "policy_last.pt", "history.csv", "motion.bvh", "test_gradient.json")
    return Case("train", argv, "metrics.json", WALL_TRAIN, same)


CASES = {
    "train": lambda work: train_case(),
    "imitate": lambda work: imitate_case(True),
    "imitate-tiny": lambda work: imitate_case(False),
    "imitate-batch": lambda work: imitate_batch_case(),
    "trajopt-shooting": lambda work: trajopt_case("shooting", work / "problems"),
    "trajopt-standing": lambda work: trajopt_case("standing", work / "problems", iters=40),
    "trajopt-collocation": lambda work: trajopt_case("collocation", work / "problems"),
}
"""name -> (work directory -> Case)"""


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="+", choices=sorted(CASES))
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--warmup", action="store_true", help="one unused run first (see campaign)")
    ap.add_argument("--workdir", default=None, help="default: a new temporary directory")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--root", default=None,
                    help="run the commands in this copy of the tree (its diffwalk/, mocap/, problems/), e.g. a frozen "
                         "copy while the checkout changes (default: this checkout)")
    a = ap.parse_args(argv)
    import tempfile

    work = Path(a.workdir or tempfile.mkdtemp(prefix="killed-runs-"))
    results = []
    for name in a.cases:
        case = CASES[name](work)
        if a.root:
            case.root = Path(a.root).resolve()
        r = campaign(case, work / name, a.trials, a.seed, log=lambda s: print(s, flush=True), warmup=a.warmup)
        results.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "records"}), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1, default=str) + "\n")
    return 0 if all(r["corrupt_files"] == 0 and r["failed_resumes"] == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
