"""A video of the simulated character beside its reference (``preview.mp4`` or ``preview.gif``).

Every frame is drawn in 2-D with Pillow at twice the size and halved (antialiasing): the
character's capsules as thick lines with round caps, spheres as discs, boxes as the outline of
their projected corners, each with a darker rim, far shapes first, seen orthographically from
the preview's view (azimuth -75 degrees, elevation 10 degrees); the simulated character
orange, the reference grey and drawn ``reference_offset`` [m] away (behind it along the walk,
as in ``preview.png``), the ground with a mark every 0.5 m, the time. The legend, title and
camera line are drawn once with matplotlib and laid over every frame. A frame takes a few
milliseconds, so the video costs little beside a run.

Cameras: ``follow`` (the view moves with the simulated character's root) or ``fixed`` (one
view spanning the whole path of both characters: the travel is visible). MP4 through
the ffmpeg of imageio-ffmpeg (H.264, yuv420p; read back with imageio); GIF through imageio's Pillow plugin
(for places that take no video). Written to a temporary file in the same directory and
renamed into place.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..character import Articulation, forward_kinematics
from ..character.articulation import GEOM_BOX, GEOM_CAPSULE, GEOM_SPHERE, quat_to_matrix

CAMERAS = ("follow", "fixed")
FORMATS = ("mp4", "gif")
SIM_COLOR = (1.0, 0.50, 0.05)
REF_COLOR = (0.62, 0.62, 0.62)


class _View:
    """orthographic projection of world points onto the picture plane"""

    def __init__(self, azim_deg: float = -75.0, elev_deg: float = 10.0):
        a, e = math.radians(azim_deg), math.radians(elev_deg)
        self.to_camera = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        self.right = np.array([-math.sin(a), math.cos(a), 0.0])
        self.up = np.cross(self.to_camera, self.right)

    def __call__(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) -> screen (..., 2), depth (...) (larger: nearer the camera)"""
        return np.stack([p @ self.right, p @ self.up], axis=-1), p @ self.to_camera


def _shapes(art: Articulation):
    """per geom: (kind, body, local centre, local rotation, size)"""
    return [(int(art.geom_type[g]), int(art.geom_body[g]), np.asarray(art.geom_pos[g], dtype=float),
             quat_to_matrix(art.geom_quat[g]), np.asarray(art.geom_size[g], dtype=float))
            for g in range(art.geom_count)]


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def _hull(pts: np.ndarray) -> np.ndarray:
    """convex hull of 2-D points (monotone chain), counter-clockwise"""
    pts = [tuple(p) for p in pts[np.lexsort((pts[:, 1], pts[:, 0]))].tolist()]

    def half(seq):
        h = []
        for p in seq:
            while len(h) >= 2 and ((h[-1][0] - h[-2][0]) * (p[1] - h[-2][1])
                                   - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0])) <= 0:
                h.pop()
            h.append(p)
        return h
    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _rgb(c) -> tuple[int, int, int]:
    return tuple(int(round(255 * v)) for v in c)


def _draw_character(draw, shapes, view, pos, rot, to_px, px_per_m, color) -> None:
    """one character's shapes, far ones first, each with a darker rim"""
    fill, rim = _rgb(color), _rgb(tuple(0.55 * v for v in color))
    rim_px = max(1.0, 0.006 * px_per_m)
    items = []
    for kind, b, cl, Rl, sz in shapes:
        R = rot[b] @ Rl
        c = pos[b] + rot[b] @ cl
        if kind == GEOM_CAPSULE:
            a = R @ np.array([0.0, 0.0, sz[1]])
            p2, d = view(np.stack([c - a, c + a]))
            items.append((float(d.mean()), "cap", to_px(p2), sz[0] * px_per_m))
        elif kind == GEOM_SPHERE:
            p2, d = view(c[None])
            items.append((float(d[0]), "cap", to_px(np.repeat(p2, 2, axis=0)), sz[0] * px_per_m))
        elif kind == GEOM_BOX:
            p2, d = view(c + (_CORNERS * sz) @ R.T)
            items.append((float(d.mean()), "box", to_px(_hull(p2)), 0.0))
    for _, kind, pts, r in sorted(items, key=lambda it: it[0]):
        if kind == "box":
            poly = [tuple(p) for p in pts]
            draw.polygon(poly, fill=fill, outline=rim, width=int(round(rim_px)))
            continue
        (x0, y0), (x1, y1) = pts
        for colour, rr in ((rim, r + rim_px), (fill, r)):
            if np.hypot(x1 - x0, y1 - y0) > 0.5:
                draw.line([(x0, y0), (x1, y1)], fill=colour, width=max(1, int(round(2 * rr))))
            for x, y in ((x0, y0), (x1, y1)):
                draw.ellipse([x - rr, y - rr, x + rr, y + rr], fill=colour)


def _font(size: int, mono: bool = False):
    from PIL import ImageFont

    try:
        import matplotlib

        name = "DejaVuSansMono.ttf" if mono else "DejaVuSans.ttf"
        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), size)
    except Exception:  # noqa: BLE001 - any font will do
        return ImageFont.load_default()


def _overlay(size, labels, title: str, camera: str) -> np.ndarray:
    """the legend, title and camera line as an RGBA image (matplotlib, once)"""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    w_px, h_px = size
    dpi = 100.0
    over = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi)
    FigureCanvasAgg(over)
    over.patch.set_alpha(0.0)
    ax = over.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    handles = [Line2D([], [], color=c, linewidth=6) for _, c in labels]
    ax.legend(handles, [t for t, _ in labels], loc="upper right", fontsize=9 * w_px / 800, frameon=False)
    if title:
        ax.text(0.015, 0.90, title, transform=ax.transAxes, fontsize=8 * w_px / 800, va="top", color="0.35")
    ax.text(0.015, 0.03, f"camera: {camera}", transform=ax.transAxes, fontsize=7 * w_px / 800, va="bottom",
            color="0.5")
    over.canvas.draw()
    return np.asarray(over.canvas.buffer_rgba()).copy()


def render_video(art: Articulation, q_sim: np.ndarray, q_ref: np.ndarray | None, path: str | os.PathLike, *,
                 hz: float, fps: float = 30.0, seconds: float | None = None, camera: str = "follow",
                 fmt: str | None = None, size: tuple[int, int] = (800, 448),
                 reference_offset=(-0.75, 0.0, 0.0), title: str = "") -> dict:
    """Render ``q_sim`` (nf, nq) at ``hz`` (and ``q_ref`` beside it) over the first ``seconds``
    at ``fps`` to ``path`` (format from ``fmt`` or the suffix: mp4 or gif; mp4 sizes are
    multiples of 16). Returns ``{"path", "frames", "fps", "size", "camera", "seconds"}``."""
    from PIL import Image, ImageDraw

    path = Path(path)
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in FORMATS:
        raise ValueError(f"{path}: video format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if camera not in CAMERAS:
        raise ValueError(f"video camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
    w_px, h_px = (int(v) for v in size)
    if fmt == "mp4" and (w_px % 16 or h_px % 16):
        raise ValueError(f"{path}: an mp4's width and height must be multiples of 16, got {w_px} x {h_px}")
    q_sim = np.atleast_2d(np.asarray(q_sim, dtype=float))
    duration = (len(q_sim) - 1) / hz if seconds is None else min(seconds, (len(q_sim) - 1) / hz)
    n = int(math.floor(duration * fps + 1e-9)) + 1
    picks = np.minimum(np.round(np.arange(n) * hz / fps).astype(int), len(q_sim) - 1)
    chars = [("simulated", q_sim[picks], SIM_COLOR, np.zeros(3))]
    if q_ref is not None:
        chars.insert(0, ("reference", np.atleast_2d(np.asarray(q_ref, dtype=float))[picks], REF_COLOR,
                         np.asarray(reference_offset, dtype=float)))
    view = _View()
    shapes = _shapes(art)
    frames = {}
    for name, q, _, off in chars:
        pos, rot = forward_kinematics(art, q)
        frames[name] = (pos + off, rot)
    # the window: follow the root (4 m wide), or fixed over every root position
    roots = np.concatenate([frames[c][0][:, 0] for c, *_ in chars])
    rs, _ = view(roots)
    ground_y = float(view(np.zeros(3))[0][1])
    if camera == "fixed":
        x0, x1 = float(rs[:, 0].min()) - 1.0, float(rs[:, 0].max()) + 1.0
        width = max(x1 - x0, 4.0)
        centre = np.full(n, 0.5 * (x0 + x1))
    else:
        width = 4.0
        centre = view(frames["simulated"][0][:, 0])[0][:, 0]
    height = width * h_px / w_px
    y_lo = ground_y - 0.12 * height
    ss = 2  # drawn at twice the size, then halved
    W, H = ss * w_px, ss * h_px
    px_per_m = W / width
    # ground marks every 0.5 m along the walk (x), over the whole path
    xs = np.concatenate([frames[c][0][:, 0, 0] for c, *_ in chars])
    marks = np.arange(math.floor(xs.min()) - 3.0, math.ceil(xs.max()) + 3.0, 0.5)
    mark_a = view(np.stack([marks, np.full_like(marks, -1.0), np.zeros_like(marks)], 1))[0]
    mark_b = view(np.stack([marks, np.full_like(marks, 1.0), np.zeros_like(marks)], 1))[0]
    labels = [("simulated", SIM_COLOR)]
    if q_ref is not None:
        off = np.asarray(reference_offset, dtype=float)
        labels.append((f"reference (drawn {float(np.linalg.norm(off)):.2f} m "
                       f"{'behind' if off[0] < 0 and not off[1:].any() else 'away'})", REF_COLOR))
    overlay = Image.fromarray(_overlay((w_px, h_px), labels, title, camera), "RGBA")
    font = _font(max(8, int(round(11 * 1.33 * w_px / 800))), mono=True)
    from ._atomic import atomic_path

    with atomic_path(path) as tmp:
        if fmt == "mp4":
            import imageio_ffmpeg

            writer = imageio_ffmpeg.write_frames(str(tmp), (w_px, h_px), fps=fps, codec="libx264", quality=7,
                                                 pix_fmt_out="yuv420p", macro_block_size=16,
                                                 ffmpeg_log_level="error",
                                                 output_params=["-preset", "veryfast", "-f", "mp4"])
            writer.send(None)
            gif_frames = None
        else:
            writer, gif_frames = None, []
        try:
            for i in range(n):
                left = centre[i] - 0.5 * width

                def to_px(p2, left=left):
                    p2 = np.atleast_2d(p2)
                    return np.stack([(p2[:, 0] - left) * px_per_m, H - (p2[:, 1] - y_lo) * px_per_m], 1)

                img = Image.new("RGB", (W, H), (255, 255, 255))
                draw = ImageDraw.Draw(img)
                for a, b in zip(to_px(mark_a), to_px(mark_b)):
                    if -W < a[0] < 2 * W:
                        draw.line([tuple(a), tuple(b)], fill=(209, 209, 209), width=ss)
                gy = H - (ground_y - y_lo) * px_per_m
                draw.line([(0, gy), (W, gy)], fill=(179, 179, 179), width=ss)
                for name, _, color, _ in chars:
                    _draw_character(draw, shapes, view, frames[name][0][i], frames[name][1][i], to_px, px_per_m,
                                    color)
                img = img.reduce(ss).convert("RGBA")
                img.alpha_composite(overlay)
                ImageDraw.Draw(img).text((int(0.015 * w_px), int(0.02 * h_px)), f"t = {picks[i] / hz:5.2f} s",
                                         fill=(0, 0, 0, 255), font=font)
                frame = np.asarray(img.convert("RGB"))
                if writer is not None:
                    writer.send(np.ascontiguousarray(frame))
                else:
                    gif_frames.append(frame)
        finally:
            if writer is not None:
                writer.close()
        if gif_frames is not None:
            import imageio.v3 as iio3

            iio3.imwrite(str(tmp), np.stack(gif_frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return {"path": str(path), "frames": int(n), "fps": float(fps), "size": [int(w_px), int(h_px)],
            "camera": camera, "seconds": float(duration)}
