"""Replay video of recordings: the robot's boxes, footprints, support polygon, CoM, capture point, the push
arrow and the plant time, drawn headless (matplotlib Agg) in an orthographic view that follows the robot.
Several recordings play side by side on a common clock (each from its first robot frame); a recording that
ended (a fall ends a trial) holds its last frame. GIF through Pillow, MP4 (H.264) through imageio-ffmpeg; the
frames drawn show as a progress bar on stderr (tqdm, on a terminal only).
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch
from tqdm import tqdm

from interfaces.robot import CONTROL_DT
from orchestrator.recording.reader import Entity, RecordingError, read_recording, robot_frames

#: box corners (unit cube, +-1) and the faces as corner indices (counter-clockwise seen from outside)
CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
FACES = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
FACE_NORMALS = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], dtype=float)
LIGHT = np.array([0.4, -0.3, 0.87]) / np.linalg.norm([0.4, -0.3, 0.87])
VIEW_HALF_WIDTH = 0.6  # m of floor either side of the robot
FLOOR_BELOW = 0.25 # m of floor below the robot's feet in the picture
PUSH_SHOWN_S = 0.5  # s the push arrow stays in the picture after the push starts
FOLLOW_S = 0.5  # time constant of the camera following the trunk, s
SUPPORTED = (".gif", ".mp4")


@dataclass(frozen=True)
class Camera:
    """An orthographic camera looking from ``azimuth`` (deg, 0 = from +x) and ``elevation`` (deg) above."""

    azimuth: float = -60.0
    elevation: float = 18.0

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, toward the viewer) unit vectors in the world."""
        az, el = np.deg2rad(self.azimuth), np.deg2rad(self.elevation)
        back = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        right = np.cross([0.0, 0.0, 1.0], back)
        right /= np.linalg.norm(right)
        return right, np.cross(back, right), back


def rotations(quats_xyzw: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices of (n, 4) unit quaternions x, y, z, w."""
    x, y, z, w = quats_xyzw.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


def _rgb(packed) -> np.ndarray:
    """Rerun's packed 0xRRGGBBAA colours as (n, 3) floats in 0..1."""
    c = np.asarray(packed, dtype=np.uint64)
    return np.stack([(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255], -1).astype(float) / 255.0


class Panel:
    """One recording, drawn on one axes."""

    def __init__(self, path: Path, camera: Camera) -> None:
        self.entities = read_recording(path)
        self.ticks, times, self.centres, self.quats = robot_frames(self.entities)
        self.t = times - times[0]
        robot = self.entities["world/robot"]
        self.half = np.asarray(robot.static["Boxes3D:half_sizes"], dtype=float)
        self.colours = _rgb(robot.static["Boxes3D:colors"])
        if self.half.shape[0] != self.centres.shape[1]:
            raise RecordingError(f"{path}: {self.half.shape[0]} box sizes for {self.centres.shape[1]} boxes")
        info = self.entities.get("info")
        text = info.static.get("TextDocument:text", [""])[0] if info else ""
        self.info = dict(re.findall(r"\*\*(\w+)\*\*: ([^\n]*)", text))
        self.title = self.info.get("mode", path.stem).replace("_", " ")
        self.right, self.up, self.back = camera.basis()
        trunk = self.centres[:, 0, :2]  # the first box is the trunk's body
        alpha = 1.0 - np.exp(-np.diff(self.t, prepend=0.0) / FOLLOW_S)
        self.target = np.empty_like(trunk)
        self.target[0] = trunk[0]
        for i in range(1, len(trunk)):
            self.target[i] = self.target[i - 1] + alpha[i] * (trunk[i] - self.target[i - 1])
        fell = [(tick, row) for tick, row in zip(self.entities.get("events", Entity()).ticks,
                                                   self.entities.get("events", Entity()).rows)
                if row and any(str(s).startswith("fell") for s in row.get("TextLog:text", []))]
        self.fall_tick = fell[0][0] if fell else None
        push = self.entities.get("world/push", Entity())
        self.pushes = [(tick, row) for tick, row in zip(push.ticks, push.rows) if row and "Arrows3D:vectors" in row]
        self.ax = None

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def setup(self, ax) -> None:
        self.ax = ax
        ax.set_xlim(-VIEW_HALF_WIDTH, VIEW_HALF_WIDTH)
        ax.set_ylim(-FLOOR_BELOW, 2 * VIEW_HALF_WIDTH * ax_aspect(ax) - FLOOR_BELOW)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(self.title, fontsize=12)
        self.grid = ax.add_collection(LineCollection([], colors="0.82", linewidths=0.6, zorder=1))
        self.prints = ax.add_collection(LineCollection([], colors="0.45", linewidths=1.0, zorder=2))
        self.planned = ax.add_collection(LineCollection([], colors="tab:purple", linewidths=1.2, linestyles="--",
                                                        zorder=2))
        self.support = ax.add_collection(LineCollection([], colors="tab:green", linewidths=1.8, zorder=3))
        (self.com,) = ax.plot([], [], "o", color="k", ms=5, zorder=6, label="CoM (floor)")
        (self.cp,) = ax.plot([], [], "o", color="tab:orange", ms=6, zorder=6, label="capture point")
        self.boxes = ax.add_collection(PolyCollection([], edgecolors="0.15", linewidths=0.4, zorder=5))
        self.arrow = ax.add_patch(FancyArrowPatch((0, 0), (0, 0), arrowstyle="-|>", mutation_scale=22, lw=3.0,
                                                  color="tab:red", zorder=6, visible=False))
        self.arrow_label = ax.text(0, 0, "", color="tab:red", fontsize=9, fontweight="bold", zorder=7)
        self.clock = ax.text(0.02, 0.02, "", transform=ax.transAxes, fontsize=10, family="monospace")
        self.status = ax.text(0.98, 0.95, "", transform=ax.transAxes, ha="right", va="top", fontsize=13,
                              fontweight="bold", color="tab:red")

    def _project(self, pts: np.ndarray, origin: np.ndarray) -> np.ndarray:
        d = np.asarray(pts, dtype=float) - origin
        return np.stack([d @ self.right, d @ self.up], -1)

    def draw(self, t: float) -> None:
        """The scene at ``t`` s after the recording's first frame (its last frame after its end)."""
        i = min(int(np.searchsorted(self.t, t, side="right")) - 1, len(self.t) - 1)
        i = max(i, 0)
        tick = int(self.ticks[i])
        origin = np.array([*self.target[i], 0.0])
        self._boxes(i, origin)
        g = np.arange(-1.0, 1.01, 0.1)
        gx, gy = np.round(origin[0], 1) + g, np.round(origin[1], 1) + g
        lines = [[(x, gy[0], 0.0), (x, gy[-1], 0.0)] for x in gx] + [[(gx[0], y, 0.0), (gx[-1], y, 0.0)] for y in gy]
        self.grid.set_segments([self._project(np.array(s), origin) for s in lines])
        self.prints.set_segments([self._project(np.array(s), origin) for s in self._value("world/footsteps/actual",
                                                                                           "LineStrips3D:strips", tick)])
        self.planned.set_segments([self._project(np.array(s), origin) for s in self._value(
            "world/footsteps/planned", "LineStrips3D:strips", tick)])
        self.support.set_segments([self._project(np.array(s), origin) for s in self._value(
            "world/support_polygon", "LineStrips3D:strips", tick)])
        for artist, path in ((self.com, "world/com_floor"), (self.cp, "world/capture_point")):
            p = self._value(path, "Points3D:positions", tick)
            artist.set_data(*(self._project(np.array(p), origin).T if p else ([], [])))
        shown = [row for start, row in self.pushes if start <= tick < start + round(PUSH_SHOWN_S / CONTROL_DT)]
        if shown:
            end = self.centres[i, 0]  # the arrow points at the trunk where it is now
            a = self._project(np.array([end - np.asarray(shown[-1]["Arrows3D:vectors"][0]), end]), origin)
            self.arrow.set_positions(tuple(a[0]), tuple(a[1]))
            self.arrow.set_visible(True)
            self.arrow_label.set_position(a[0] + [-0.02, 0.03])
            self.arrow_label.set_text("push " + shown[-1].get("Arrows3D:labels", [""])[0])
        else:
            self.arrow.set_visible(False)
            self.arrow_label.set_text("")
        self.clock.set_text(f"t = {self.t[i]:5.2f} s")
        ended = i == len(self.t) - 1 and t > self.t[-1]
        self.status.set_text("FELL" if self.fall_tick is not None and (tick >= self.fall_tick or ended) else "")

    def _value(self, path: str, component: str, tick: int) -> list:
        ent = self.entities.get(path)
        return (ent.at(tick, component) or []) if ent is not None else []

    def _boxes(self, i: int, origin: np.ndarray) -> None:
        R = rotations(self.quats[i])
        corners = self.centres[i][:, None, :] + np.einsum("bij,bkj->bki", R, CORNERS[None] * self.half[:, None, :])
        normals = np.einsum("bij,fj->bfi", R, FACE_NORMALS)  # (boxes, faces, 3)
        facing = normals @ self.back > 0.0
        shade = 0.55 + 0.45 * np.clip(normals @ LIGHT, 0.0, 1.0)
        b_idx, f_idx = np.nonzero(facing)
        quads = corners[b_idx[:, None], FACES[f_idx]]  # (n, 4, 3)
        depth = (quads.mean(axis=1) - origin) @ self.back
        order = np.argsort(depth)
        self.boxes.set_verts(self._project(quads[order], origin))
        self.boxes.set_facecolor(np.clip(self.colours[b_idx[order]] * shade[b_idx[order], f_idx[order], None], 0, 1))


def ax_aspect(ax) -> float:
    """Height over width of the axes on its figure."""
    box = ax.get_position()
    w, h = ax.figure.get_size_inches()
    return (box.height * h) / (box.width * w)


def render(recordings: list[Path], out: Path, fps: float = 25.0, width: int = 480, speed: float = 1.0,
           start: float = 0.0, end: float | None = None, camera: Camera = Camera()) -> dict:
    """Render ``recordings`` side by side to ``out`` (.gif or .mp4), ``width`` px per panel, at ``fps``
    frames per second of video and ``speed`` times real time, from ``start`` to ``end`` s of plant time after
    each recording's first frame (default: to the longest one's end); what was written (frames, size, times)."""
    if out.suffix.lower() not in SUPPORTED:
        raise RecordingError(f"{out}: the output must end in {' or '.join(SUPPORTED)}")
    panels = [Panel(p, camera) for p in recordings]
    dpi = 100
    width = 8 * max(8, round(width / 8))  # video codecs want sizes in multiples of 8 px
    height = 8 * round(width * 0.95 / 8)
    fig = Figure(figsize=(width * len(panels) / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.93, wspace=0.02)
    for panel, ax in zip(panels, axes):
        panel.setup(ax)
    from matplotlib.lines import Line2D

    proxies = [Line2D([], [], color="0.45", lw=1.0, label="footprints"),
               Line2D([], [], color="tab:purple", lw=1.2, ls="--", label="planned step"),
               Line2D([], [], color="tab:green", lw=1.8, label="support polygon")]
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + proxies, loc="lower right", fontsize=7, framealpha=0.85)
    duration = max(p.duration for p in panels)
    end = duration if end is None else min(end, duration)
    if not 0.0 <= start < end:
        raise RecordingError(f"--start {start} s is not before the end, {end:.2f} s")
    times = np.arange(start, end + 1e-9, speed / fps)
    size = canvas.get_width_height()
    out.parent.mkdir(parents=True, exist_ok=True)

    def frames():
        with tqdm(times, desc=f"rendering {out.name}", unit="frame", file=sys.stderr, dynamic_ncols=True,
                  disable=None) as bar:  # disable=None: shown on a terminal only
            for t in bar:
                for panel in panels:
                    panel.draw(t)
                canvas.draw()
                yield np.asarray(canvas.buffer_rgba())[:, :, :3].copy()

    if out.suffix.lower() == ".gif":
        _write_gif(out, frames(), fps)
    else:
        _write_mp4(out, frames(), fps, size)
    return {"out": str(out), "frames": len(times), "width": size[0], "height": size[1], "fps": fps,
            "video_s": round(len(times) / fps, 2), "plant_s": [round(start, 2), round(float(times[-1]), 2)],
            "recordings": [str(p) for p in recordings]}


def _write_gif(out: Path, frames, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
              for f in frames]
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0,
                   optimize=True, disposal=1)


def _write_mp4(out: Path, frames, fps: float, size: tuple[int, int]) -> None:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(str(out), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=8, quality=7, ffmpeg_log_level="error")
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
