"""``diffwalk render RUN [--exr] [--png] [--out DIR] [--camera follow|fixed] [--size 640x360]
[--fps FPS] [--frames A:B] [--what motion|reference|both]``

Per-frame images of a run's simulated motion (or its reference), ray cast in a Warp kernel:
EXR files with linear colour (R, G, B), depth in metres along the camera's viewing axis (Z)
and the part id per pixel (id: the body's index, -1 sky, -2 ground), and PNGs (the colour in
sRGB), for compositing and as synthetic training data. Any run directory with a motion works
(demo, imitate, train, play, trajopt: ``motion.bvh`` or ``replay.bvh`` and a record naming
the character). Writes ``RUN/render/`` (or ``--out``): ``frame_00000.exr``, ``frame_00000.png``,
... (``reference_00000.*`` for the reference) and, last, ``render.json`` (cameras, part ids,
channels, timings). Without ``--exr`` or ``--png`` both are written.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from ..errors import UsageError

MAX_SIDE = 16384


def add_arguments(parser) -> None:
    from .exr import COMPRESSIONS
    from .images import CAMERAS

    parser.description = __doc__.split("\n\n", 1)[1]
    parser.add_argument("run", metavar="RUN", help="a diffwalk run directory with a motion")
    parser.add_argument("--exr", action="store_true", help="write EXR frames (colour, Z depth, part id)")
    parser.add_argument("--png", action="store_true", help="write PNG frames (colour)")
    parser.add_argument("--out", default=None, help="output directory (default RUN/render)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing output directory")
    parser.add_argument("--camera", choices=CAMERAS, default="follow",
                        help="follow the character's root (default) or one fixed view over the whole path")
    parser.add_argument("--size", default="640x360", metavar="WxH", help="image size in pixels (default 640x360)")
    parser.add_argument("--fps", type=float, default=None, help="frames per second (default: the motion's)")
    parser.add_argument("--frames", default=None, metavar="A:B",
                        help="render only frames A to B-1 (frame numbers at --fps; A: or :B allowed)")
    parser.add_argument("--what", choices=("motion", "reference", "both"), default="motion",
                        help="the simulated motion (default), the run's reference, or both (two sets of files)")
    parser.add_argument("--character", default=None,
                        help="the character (default: the one the run records)")
    parser.add_argument("--compression", choices=COMPRESSIONS, default="zip", help="EXR compression (lossless)")
    parser.add_argument("--threads", type=int, default=None, help="writer threads (default: the CPU count)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m or not (0 < int(m.group(1)) <= MAX_SIDE and 0 < int(m.group(2)) <= MAX_SIDE):
        raise UsageError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x360 (1 to {MAX_SIDE} each)")
    return int(m.group(1)), int(m.group(2))


def parse_frames(text: str | None) -> tuple[int | None, int | None]:
    if text is None:
        return None, None
    m = re.fullmatch(r"\s*(\d*)\s*:\s*(\d*)\s*", text)
    if not m:
        raise UsageError(f"--frames {text!r}: expected A:B (frame numbers, A: or :B allowed), e.g. 0:100")
    a = int(m.group(1)) if m.group(1) else None
    b = int(m.group(2)) if m.group(2) else None
    if a is not None and b is not None and b <= a:
        raise UsageError(f"--frames {text!r}: B must be greater than A")
    return a, b


def _check_range(streams, fps: float, frames: tuple[int | None, int | None], text: str | None) -> None:
    from .images import frame_picks

    n = len(frame_picks(streams[0].frame_count, streams[0].fps, fps))
    a = frames[0] or 0
    if a >= n:
        raise UsageError(f"--frames {text}: {streams[0].source} has {n} frames at {fps:g} fps (0:{n})")


def run(args) -> int:
    from ..rundir import jsonable, make_run_dir, write_json
    from .images import render_streams
    from .rundata import load_streams

    t0 = time.perf_counter()
    size = parse_size(args.size)
    frames = parse_frames(args.frames)
    if args.fps is not None and not (args.fps > 0 and args.fps < 1e4):
        raise UsageError(f"--fps {args.fps:g}: expected a positive number of frames per second")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads {args.threads}: expected 1 or more")
    run_dir = Path(args.run)
    art, streams = load_streams(run_dir, args.what, args.character)
    fps = float(args.fps or streams[0].fps)
    _check_range(streams, fps, frames, args.frames)
    exr, png = (args.exr, args.png) if (args.exr or args.png) else (True, True)
    out = make_run_dir(Path(args.out) if args.out else run_dir / "render", "render", args.overwrite)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    info = render_streams(art, streams, out, size=size, camera=args.camera, fps=fps, frames=frames, exr=exr,
                          png=png, compression=args.compression, threads=args.threads,
                          progress=not args.no_progress)
    info = {"run": str(run_dir), **info}
    info["timings"]["total_s"] = time.perf_counter() - t0
    write_json(out / "render.json", jsonable(info))
    n = info["timings"]["frames"]
    kinds = " and ".join(k for k, on in (("EXR", exr), ("PNG", png)) if on)
    print(f"{out}: {n} frames ({kinds}, {size[0]}x{size[1]}, {args.camera} camera), render.json "
          f"({info['timings']['wall_s']:.1f} s, {info['timings']['frames_per_s'] or 0:.0f} frames/s)")
    sys.stdout.flush()
    return 0
