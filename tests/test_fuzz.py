"""Fuzzing every reader of user files with hypothesis: BVH and DeepMimic motion files (and what
``diffwalk inspect`` makes of them), character files (YAML, DeepMimic, MJCF), gait problem files
and reference ``.npz`` files.

Inputs start from real, valid files (the repository's clip, shared clips cut to a few frames, the
built-in characters, the problem files) and are mutated: byte flips, truncation, deleted and
duplicated lines, numbers replaced by huge, NaN, infinite, negative or zero values, random
tokens, random unicode, deep nesting, and structural changes of the parsed file (a JSON, YAML or
XML value replaced, deleted or duplicated; an npz array replaced). Every case must

- succeed or raise one of the errors that ``diffwalk`` prints as one line with exit status 2
  (:func:`diffwalk.cli._user_error_types`), with a one-line message; anything else is a
  traceback for the user;
- finish within :data:`DEADLINE_S` (a timer interrupts a hang);
- keep the process' peak memory within :data:`MEMORY_GROWTH` of where the test started.

Two tiers: a smoke tier of :data:`SMOKE_EXAMPLES` cases per reader in the normal suite, and
``-m slow`` with :data:`SLOW_EXAMPLES` cases per reader (``derandomize``: the same cases every
run; ``FUZZ_EXAMPLES`` overrides the count). The CLI check runs a few fuzzed files through
``diffwalk`` itself.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffwalk.cli import _user_error_types

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
CLEAN = _user_error_types()
"""what the CLI turns into one line ``diffwalk CMD: error: ...`` and exit status 2"""
DEADLINE_S = 5.0
MEMORY_GROWTH = 1 << 30
SMOKE_EXAMPLES = 50
SLOW_EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", 10_000))
SEED_FRAMES = 4
"""frames kept of the seed clips (the hierarchy and a few frames: cheap cases)"""

COLLECT = os.environ.get("FUZZ_COLLECT")
"""a directory: failing cases are written there and counted instead of failing the test (a
survey of what a reader gets wrong, e.g. before fixing it)"""

STATS: dict[str, dict[str, int]] = {}


# ------------------------------------------------------------------------------ the checks

class Hang(Exception):
    """a case ran past the deadline"""


def _on_alarm(signum, frame):
    raise Hang(f"a case ran past {DEADLINE_S} s")


def _status(key: str) -> int:
    """VmHWM / VmRSS of this process [bytes]"""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _reset_peak() -> None:
    try:  # Linux: "5" resets the peak resident set size (VmHWM) to the current one
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


class Guard:
    """the deadline and the memory bound around every case of one test"""

    def __init__(self, reader: str):
        self.reader = reader
        self.stats = STATS.setdefault(reader, {"cases": 0, "ok": 0, "clean_errors": 0})
        _reset_peak()
        self.base = _status("VmRSS")

    def run(self, fn, *args):
        if not COLLECT:
            return self._run(fn, *args)
        try:
            self._run(fn, *args)
        except BaseException as e:  # noqa: BLE001 - a survey counts everything
            if isinstance(e, KeyboardInterrupt):
                raise
            import traceback

            tb = traceback.extract_tb(e.__traceback__)
            where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb)
                          if "diffwalk" in f.filename and "tests" not in f.filename), "?")
            sig = f"{type(e).__name__} at {where}"
            bad = self.stats.setdefault("failures", {})
            bad[sig] = bad.get(sig, 0) + 1
            if bad[sig] <= 3:
                d = Path(COLLECT) / self.reader
                d.mkdir(parents=True, exist_ok=True)
                src = args[0]
                shutil.copy(src, d / f"{len(bad)}-{bad[sig]}{src.suffix}")
                (d / f"{len(bad)}-{bad[sig]}.txt").write_text(f"{sig}: {str(e)[:2000]}\n")

    def _run(self, fn, *args):
        old = signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, DEADLINE_S)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    fn(*args)
                    self.stats["ok"] += 1
                except CLEAN as e:
                    msg = str(e)
                    assert msg.strip(), f"{type(e).__name__} with an empty message"
                    assert len(msg.splitlines()) == 1, f"a message of several lines: {msg!r}"
                    self.stats["clean_errors"] += 1
            for w in caught:  # counted for the report: warnings other than diffwalk's own print as Python's
                if not w.category.__module__.startswith("diffwalk"):
                    key = f"warning {w.category.__name__}: {str(w.message)[:60]}"
                    self.stats[key] = self.stats.get(key, 0) + 1
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
            self.stats["cases"] += 1
        elapsed = time.perf_counter() - t0
        assert elapsed < DEADLINE_S, f"took {elapsed:.1f} s"
        grown = _status("VmHWM") - self.base
        assert grown < MEMORY_GROWTH, f"peak memory grew by {grown / 2**20:.0f} MiB"


# ----------------------------------------------------------------------------- the seeds

def _cut_bvh(text: str, frames: int = SEED_FRAMES) -> str:
    """the hierarchy and the first ``frames`` frames of a BVH text"""
    head, _, motion = text.partition("MOTION")
    lines = [ln for ln in motion.splitlines() if ln.strip()]
    table = [ln for ln in lines if not re.match(r"\s*(Frames|Frame Time)", ln)][:frames]
    time_line = next(ln for ln in lines if ln.strip().startswith("Frame Time"))
    return f"{head}MOTION\nFrames: {len(table)}\n{time_line.strip()}\n" + "\n".join(table) + "\n"


def _cut_deepmimic(text: str, frames: int = SEED_FRAMES) -> str:
    d = json.loads(text)
    d["Frames"] = d["Frames"][:frames]
    return json.dumps(d, indent=1)


def _seeds_bvh() -> list[bytes]:
    files = [ROOT / "mocap" / "walk.bvh"] + sorted(SHARED.glob("mocap/*/*.bvh"))
    out = [(ROOT / "mocap" / "walk.bvh").read_bytes()]
    out += [_cut_bvh(f.read_text(encoding="latin-1")).encode("latin-1") for f in files]
    return out


def _seeds_deepmimic_motion() -> list[bytes]:
    files = sorted(SHARED.glob("mocap/deepmimic/humanoid3d_*.txt")) + sorted(
        SHARED.glob("mocap-skills/deepmimic/humanoid3d_*.txt"))
    files += sorted((ROOT / "mocap" / "deepmimic").glob("humanoid3d_*.txt"))
    return [_cut_deepmimic(f.read_text()).encode() for f in files if "Frames" in f.read_text()[:2000]]


def _builtin(name: str) -> Path:
    return ROOT / "diffwalk" / "character" / "builtin" / name


def _seeds_character_yaml() -> list[bytes]:
    return [_builtin("walker.yaml").read_bytes(), _builtin("ybot.yaml").read_bytes()]


def _seeds_deepmimic_character() -> list[bytes]:
    out = [_builtin("humanoid3d.txt").read_bytes()]
    shared = SHARED / "characters" / "deepmimic" / "humanoid3d.txt"
    if shared.is_file() and shared.read_bytes() != out[0]:
        out.append(shared.read_bytes())
    return out


def _seeds_mjcf() -> list[bytes]:
    from diffwalk.character import load_character
    from diffwalk.character.mjcf import export_mjcf

    out = [(ROOT / "tests" / "data" / "humanoid.xml").read_bytes()]
    for name, drives in (("walker", "position"), ("humanoid3d", "none")):
        out.append(export_mjcf(load_character(name), drives=drives).encode())
    return out


def _seeds_problem() -> list[bytes]:
    return [p.read_bytes() for p in sorted((ROOT / "problems").glob("gait_*.yaml"))]


def _seed_reference() -> dict[str, np.ndarray]:
    """the arrays of a real reference: DeepMimic's walk on humanoid3d, a few frames"""
    from diffwalk.character import load_character
    from diffwalk.motion import read
    from diffwalk.motion.native import native_reference

    clip = read(ROOT / "mocap" / "deepmimic" / "humanoid3d_walk.txt")
    ref = native_reference(clip.subclip(0, 6), load_character("humanoid3d"))
    buf = io.BytesIO()
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f".fuzz-seed-{os.getpid()}.npz"
    ref.save(path)
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    path.unlink()
    del buf
    return arrays


_SEEDS: dict[str, list] = {}


def seeds(kind: str) -> list:
    if kind not in _SEEDS:
        _SEEDS[kind] = {"bvh": _seeds_bvh, "deepmimic_motion": _seeds_deepmimic_motion,
                        "character_yaml": _seeds_character_yaml, "deepmimic_character": _seeds_deepmimic_character,
                        "mjcf": _seeds_mjcf, "problem": _seeds_problem,
                        "reference": lambda: [_seed_reference()]}[kind]()
    return _SEEDS[kind]


# ---------------------------------------------------------------------------- mutations

WEIRD_NUMBERS = ["0", "-0", "-1", "-1e308", "1e308", "1e309", "-1e309", "nan", "NaN", "-nan", "inf", "-inf",
                 "Infinity", ".nan", ".inf", "-.inf", "1e-320", "5e-324", "99999999999999999999999",
                 "123456789012", "4294967296", "2147483648", "1" + "0" * 400, "0x10", "1_000", "--1", "1e",
                 "+", "1.2.3", "١٢", "²", "0.0000001", "-0.0", "3", "1000000"]
TOKENS = {
    "bvh": ["{", "}", "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame",
            "Time:", "HIERARCHY", "Xposition", "Zrotation", "6", "3", "0", "\t", "\r", "\n", "\x00"],
    "json": ["{", "}", "[", "]", ",", ":", '"', "null", "true", "false", '"Frames"', '"Loop"', '"wrap"',
             '"Skeleton"', '"BodyDefs"', '"Joints"', "\\", "\\u0000", "NaN", "Infinity", "-Infinity"],
    "yaml": ["{", "}", "[", "]", ":", "- ", "&a", "*a", "!!python/object:os.system", "!!binary", "? ", "|",
             ">", "---", "...", "%YAML 1.1", "\t", "<<: *a", "null", "~", ".nan", "parts:", "name:",
             "joint:", "shape:", "\n  ", "\n- "],
    "xml": ["<", ">", "</", "/>", "<body>", "</body>", "<geom/>", "<joint/>", "<!DOCTYPE x>",
            '<!ENTITY a "b">', "&a;", "&amp;", "<![CDATA[x]]>", "<?xml version='1.0'?>", '"', "=",
            "<default class='x'>", "</default>", "<include file='x'/>", "\x00"],
}


def _text_op(draw, data: bytes, kind: str) -> bytes:
    op = draw(st.sampled_from(["flip", "truncate", "delete_line", "duplicate_line", "number", "finite", "finite",
                               "token", "unicode", "nest", "swap_lines", "repeat"]))
    n = len(data)
    if op == "flip" and n:
        i = draw(st.integers(0, n - 1))
        return data[:i] + bytes([data[i] ^ draw(st.integers(1, 255))]) + data[i + 1:]
    if op == "truncate" and n:
        return data[:draw(st.integers(0, n - 1))]
    lines = data.split(b"\n")
    if op in ("delete_line", "duplicate_line", "swap_lines") and len(lines) > 1:
        i = draw(st.integers(0, len(lines) - 1))
        if op == "delete_line":
            del lines[i]
        elif op == "duplicate_line":
            lines[i:i] = [lines[i]] * draw(st.sampled_from([1, 2, 50]))
        else:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        return b"\n".join(lines)
    if op == "number":
        numbers = list(re.finditer(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?", data))
        if numbers:
            m = numbers[draw(st.integers(0, len(numbers) - 1))]
            new = draw(st.sampled_from(WEIRD_NUMBERS)).encode()
            return data[:m.start()] + new + data[m.end():]
    if op == "finite":  # a number that parses: the file stays readable, its values get odd
        numbers = list(re.finditer(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?", data))
        if numbers:
            m = numbers[draw(st.integers(0, len(numbers) - 1))]
            value = draw(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                                   st.sampled_from([0.0, -1.0, 1e-9, 1e9, 1e300, -1e300, 180.0, 360.0, 1e-300])))
            return data[:m.start()] + repr(value).encode() + data[m.end():]
    if op == "token":
        i = draw(st.integers(0, n))
        tok = draw(st.sampled_from(TOKENS[kind])).encode()
        return data[:i] + tok + data[i:]
    if op == "unicode":
        i = draw(st.integers(0, n))
        text = draw(st.text(min_size=1, max_size=20))
        return data[:i] + text.encode("utf-8", "surrogatepass") + data[i:]
    if op == "nest":
        i = draw(st.integers(0, n))
        depth = draw(st.sampled_from([100, 2000, 50_000]))
        opener, closer = {"bvh": (b"JOINT j{\nOFFSET 0 0 0\nCHANNELS 0\n", b"}\n"), "json": (b"[", b"]"),
                          "yaml": (b"[", b"]"), "xml": (b"<body>", b"</body>")}[kind]
        if kind == "bvh":  # numbered joints: names must be unique
            nest = b"".join(opener.replace(b"j{", b"j%d{" % k) for k in range(depth)) + closer * depth
        else:
            nest = opener * depth + closer * draw(st.sampled_from([0, depth]))
        return data[:i] + nest + data[i:]
    if op == "repeat" and n:
        i = draw(st.integers(0, n - 1))
        j = min(n, i + draw(st.integers(1, 200)))
        return data[:j] + data[i:j] * draw(st.sampled_from([2, 10, 1000])) + data[j:]
    return data


def _weird_value(draw):
    return draw(st.one_of(
        st.sampled_from([0, -1, 1, 1e308, -1e308, float("nan"), float("inf"), -float("inf"), 10**30, -(10**30),
                         True, False, None, "", "x", "nan", [], {}, [0], [[]], {"a": 1}, 1e-320, 2**63]),
        st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=10),
        st.lists(st.floats(allow_nan=True), max_size=5),
        st.lists(st.integers(-3, 3), min_size=0, max_size=50)))


def _nodes(tree, path=()):
    """every (container, key) position of a JSON-like tree"""
    out = []
    if isinstance(tree, dict):
        for k in list(tree):
            out.append((tree, k))
            out += _nodes(tree[k])
    elif isinstance(tree, list):
        for i in range(len(tree)):
            out.append((tree, i))
            out += _nodes(tree[i])
    return out


def _tree_op(draw, tree):
    """one structural change of a parsed JSON or YAML document, in place (the tree returned)"""
    nodes = _nodes(tree)
    if not nodes:
        return _weird_value(draw)
    parent, key = nodes[draw(st.integers(0, len(nodes) - 1))]
    op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "duplicate", "wrap", "rename"]))
    if op == "replace":
        parent[key] = _weird_value(draw)
    elif op == "delete":
        del parent[key]
    elif op == "duplicate" and isinstance(parent, list):
        parent.insert(key, parent[key])
    elif op == "wrap":
        parent[key] = [parent[key]] if draw(st.booleans()) else {"x": parent[key]}
    elif op == "rename" and isinstance(parent, dict):
        parent[draw(st.text(max_size=8))] = parent.pop(key)
    return tree


def _xml_op(draw, root: ET.Element) -> ET.Element:
    elems = list(root.iter())
    e = elems[draw(st.integers(0, len(elems) - 1))]
    op = draw(st.sampled_from(["attr", "attr", "attr", "delete_attr", "delete", "duplicate", "tag"]))
    if op in ("attr", "delete_attr") and e.attrib:
        k = draw(st.sampled_from(sorted(e.attrib)))
        if op == "delete_attr":
            del e.attrib[k]
        else:
            words = draw(st.lists(st.sampled_from(WEIRD_NUMBERS + ["1", "0.1", "true", "false", "x", "",
                                                                   "ball", "free", "slide", "mesh", "main"]),
                                  min_size=0, max_size=7))
            e.attrib[k] = " ".join(words)
    elif op in ("delete", "duplicate"):
        parents = {c: p for p in root.iter() for c in p}
        if e in parents:
            p = parents[e]
            if op == "delete":
                p.remove(e)
            else:
                import copy

                p.insert(list(p).index(e), copy.deepcopy(e))
    elif op == "tag":
        e.tag = draw(st.sampled_from(["body", "geom", "joint", "freejoint", "inertial", "default", "site",
                                      "motor", "position", "tendon", "equality", "mesh", "x"]))
    return root


@st.composite
def text_cases(draw, kind: str, fmt: str):
    """a seed of ``kind`` (bytes), mutated as text (``fmt``: bvh, json, yaml, xml) or as a tree"""
    data = draw(st.sampled_from(seeds(kind)))
    if fmt != "bvh" and draw(st.integers(0, 2)) == 0:  # structural
        try:
            if fmt == "json":
                tree = json.loads(data)
                for _ in range(draw(st.integers(1, 3))):
                    tree = _tree_op(draw, tree)
                data = json.dumps(tree, allow_nan=True).encode()
            elif fmt == "yaml":
                tree = yaml.safe_load(data)
                for _ in range(draw(st.integers(1, 3))):
                    tree = _tree_op(draw, tree)
                data = yaml.safe_dump(tree).encode()
            else:
                root = ET.fromstring(data)
                for _ in range(draw(st.integers(1, 3))):
                    root = _xml_op(draw, root)
                data = ET.tostring(root)
        except (ValueError, yaml.YAMLError, ET.ParseError, RecursionError):
            pass
    for _ in range(draw(st.integers(1, 3))):
        data = _text_op(draw, data, fmt)
    return data


def _random_array(draw):
    dtype = draw(st.sampled_from(["float64", "float32", "int64", "bool", "U5", "complex128", "uint8"]))
    shape = tuple(draw(st.lists(st.integers(0, 6), max_size=3)))
    a = np.zeros(shape, dtype=dtype)
    if a.size and dtype.startswith("float"):
        with np.errstate(over="ignore"):  # 1e300 into float32: inf
            a.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1.0]))
    return a


@st.composite
def npz_cases(draw):
    arrays = {k: v.copy() for k, v in draw(st.sampled_from(seeds("reference"))).items()}
    pickled = False
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(sorted(arrays) + ["extra"]))
        op = draw(st.sampled_from(["replace", "delete", "value", "scalar", "pickle", "reshape"]))
        if op == "delete" and key in arrays:
            del arrays[key]
        elif op == "replace":
            arrays[key] = _random_array(draw)
        elif op == "value" and key in arrays and arrays[key].size and arrays[key].dtype.kind in "fiub":
            a = arrays[key].astype(float) if arrays[key].dtype.kind == "f" else arrays[key].copy()
            v = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1.0, 0.0, 2**40]))
            try:
                a.flat[draw(st.integers(0, a.size - 1))] = v
            except (OverflowError, ValueError):
                pass
            arrays[key] = a
        elif op == "scalar":
            arrays[key] = np.array(draw(st.sampled_from([np.nan, -1, 0, 10**6, 2, "x", True, "{"])))
        elif op == "pickle":
            arrays[key] = np.array([{"a": 1}, None], dtype=object)
            pickled = True
        elif op == "reshape" and key in arrays and arrays[key].ndim >= 1:
            arrays[key] = arrays[key].reshape(-1)
    buf = io.BytesIO()
    np.savez(buf, allow_pickle=pickled, **arrays) if pickled else np.savez(buf, **arrays)
    data = buf.getvalue()
    if draw(st.integers(0, 2)) == 0:  # bytes: the zip's and the .npy headers
        for _ in range(draw(st.integers(1, 3))):
            op = draw(st.sampled_from(["flip", "truncate", "header"]))
            if not data:
                break
            if op == "flip":
                i = draw(st.integers(0, len(data) - 1))
                data = data[:i] + bytes([data[i] ^ draw(st.integers(1, 255))]) + data[i + 1:]
            elif op == "truncate":
                data = data[:draw(st.integers(0, len(data) - 1))]
            else:  # a digit of a shape or the header length: arrays far larger than the file
                spots = [m.start() for m in re.finditer(rb"\(\d", data)]
                if spots:
                    i = draw(st.sampled_from(spots)) + 1
                    data = data[:i] + draw(st.sampled_from([b"9999999", b"99", b"-1", b"0"])) + data[i:]
    return data


# ------------------------------------------------------------------------------ readers

def read_clip(path: Path) -> None:
    """what ``diffwalk inspect`` does: read the clip and describe it"""
    from diffwalk.motion.cli_inspect import describe
    from diffwalk.motion.load import file_format, read

    clip = read(path)
    describe(clip, file_format(path), "auto", "auto")


def read_character(path: Path) -> None:
    from diffwalk.character import load_character

    load_character(path)


def read_problem(path: Path) -> None:
    from diffwalk.trajopt.problem import load_problem

    load_problem(path)


def read_reference(path: Path) -> None:
    from diffwalk.motion.reference import Reference

    Reference.load(path)


READERS = {
    # name: (strategy, file name, reader)
    "bvh": (lambda: text_cases("bvh", "bvh"), "clip.bvh", read_clip),
    "deepmimic_motion": (lambda: text_cases("deepmimic_motion", "json"), "humanoid3d_clip.txt", read_clip),
    "character_yaml": (lambda: text_cases("character_yaml", "yaml"), "character.yaml", read_character),
    "deepmimic_character": (lambda: text_cases("deepmimic_character", "json"), "humanoid3d.txt", read_character),
    "mjcf": (lambda: text_cases("mjcf", "xml"), "character.xml", read_character),
    "problem": (lambda: text_cases("problem", "yaml"), "problem.yaml", read_problem),
    "reference": (npz_cases, "reference.npz", read_reference),
}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    # a DeepMimic character reads the controller beside it
    shutil.copy(_builtin("humanoid3d_ctrl.txt"), d / "humanoid3d_ctrl.txt")
    return d


def _fuzz(name: str, workdir: Path, examples: int) -> None:
    strategy, filename, reader = READERS[name]
    path = workdir / filename
    guard = Guard(name)

    @settings(max_examples=examples, deadline=None, database=None, derandomize=True, print_blob=True,
              suppress_health_check=list(HealthCheck))
    @given(strategy())
    def case(data):
        path.write_bytes(data)
        guard.run(reader, path)

    case()


@pytest.mark.parametrize("name", sorted(READERS))
def test_fuzz_smoke(name, workdir):
    _fuzz(name, workdir, SMOKE_EXAMPLES)


@pytest.mark.slow
@pytest.mark.timeout(7200)
@pytest.mark.parametrize("name", sorted(READERS))
def test_fuzz_slow(name, workdir):
    t0 = time.perf_counter()
    _fuzz(name, workdir, SLOW_EXAMPLES)
    s = STATS[name]
    extra = {k: v for k, v in s.items() if k not in ("cases", "ok", "clean_errors")}
    print(f"\nfuzz {name}: {s['cases']} cases ({s['ok']} read, {s['clean_errors']} clean errors) in "
          f"{time.perf_counter() - t0:.0f} s; {extra}")


@pytest.mark.parametrize("data", [b"speed: 1.2\ncharacter: walk\xe9r\n", b"cost: " + b"[" * 3000 + b"]" * 3000,
                                  b"half_period: [null, 1]\n", b"half_period: ['0/45', 1]\n",
                                  b"speed: 1" + b"0" * 400 + b"\n"],
                         ids=["latin-1", "deep", "null-in-list", "text-in-list", "huge-int"])
def test_problem_loader_refuses_what_it_once_crashed_on(data, workdir):
    from diffwalk.trajopt.problem import ProblemError, load_problem

    path = workdir / "gap.yaml"
    path.write_bytes(data)
    t0 = time.perf_counter()
    with pytest.raises(ProblemError):
        load_problem(path)
    assert time.perf_counter() - t0 < DEADLINE_S


# ------------------------------------------------------------------------- through the CLI

CLI = {
    # reader: the command that reads such a file (each exits before any heavy work on a bad one)
    "bvh": ["inspect"], "deepmimic_motion": ["inspect"], "character_yaml": ["character"], "mjcf": ["character"],
    "reference": ["imitate", "--no-progress", "--no-robustness"],
}


def _first_clean_error(name: str, workdir: Path) -> Path:
    """the first fuzzed file of ``name`` (in hypothesis' fixed order) that its reader refuses
    with a clean error"""
    strategy, filename, reader = READERS[name]
    path = workdir / "cli" / name / filename
    path.parent.mkdir(parents=True, exist_ok=True)
    found = []

    @settings(max_examples=200, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(strategy())
    def case(data):
        if found:
            return
        path.write_bytes(data)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                reader(path)
        except CLEAN:
            found.append(data)

    case()
    assert found, f"no fuzzed {name} file gave an error"
    path.write_bytes(found[0])
    return path


def test_fuzzed_files_through_the_cli_exit_2_with_one_line(workdir):
    for name in sorted(CLI):
        path = _first_clean_error(name, workdir)
        cmd = [sys.executable, "-m", "diffwalk", CLI[name][0], str(path), *CLI[name][1:]]
        if CLI[name][0] == "imitate":
            cmd += ["--out", str(workdir / "cli" / "run")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=workdir)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2, (name, r.returncode, r.stderr[-2000:])
        assert len(lines) == 1 and lines[0].startswith(f"diffwalk {CLI[name][0]}: error: "), (name, r.stderr[-2000:])
        assert not (workdir / "cli" / "run").exists()  # a bad reference fails before a run directory exists
