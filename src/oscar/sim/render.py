"""Offscreen rendering of one env of a backend into an mp4 (`mujoco.Renderer`, imageio/ffmpeg).

`VideoRecorder` renders one env through a named camera; `render(overlay)` lets a caller add
visual-only geoms to the scene between `update_scene` and the render (`add_polyline`: a path
drawn as capsules). The frame helpers work on (H, W, 3) uint8 images: `caption` writes lines of
text in a corner (Pillow's ImageDraw), `side_by_side` puts frames next to each other, and
`write_mp4` streams frames from any iterable into an mp4, atomically.

On a machine without a GPU set `MUJOCO_GL=egl` (Mesa renders on the CPU); the Makefile does.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import mujoco
import numpy as np

from oscar.sim.backend import SimBackend

Overlay = Callable[[mujoco.MjvScene], None]
"""`overlay(scene)` adds user geoms to a scene after `update_scene`, before the render."""


class VideoRecorder:
    """Collects frames of env `env` of a backend and writes them as an mp4."""

    def __init__(
        self,
        backend: SimBackend,
        env: int = 0,
        camera: str = "front",
        width: int = 480,
        height: int = 360,
        fps: float = 50.0,
    ):
        """Args:
        backend: the simulator.
        env: which env to film.
        camera: a named camera of the scene.
        width, height: frame size in pixels (at most the scene's offscreen size).
        fps: playback frame rate; capture once per policy step at 50 Hz for real time.
        """
        self.backend, self.env, self.fps = backend, env, fps
        self._model = backend.env_model(env)
        try:
            self._camera = self._model.camera(camera).id
        except KeyError:
            names = [self._model.camera(i).name for i in range(self._model.ncam)]
            raise KeyError(f"no camera named {camera!r}; cameras: {names}") from None
        self._data = mujoco.MjData(self._model)
        self._renderer = mujoco.Renderer(self._model, height=height, width=width)
        self.frames: list[np.ndarray] = []

    def render(self, overlay: Overlay | None = None) -> np.ndarray:
        """Render the env's current state, with `overlay`'s geoms added to the scene; returns
        the (height, width, 3) uint8 frame (not kept)."""
        self.backend.env_data(self.env, self._data)
        self._renderer.update_scene(self._data, camera=self._camera)
        if overlay is not None:
            overlay(self._renderer.scene)
        return self._renderer.render().copy()

    def capture(self, overlay: Overlay | None = None) -> np.ndarray:
        """`render` the env's current state and keep the frame; returns it."""
        frame = self.render(overlay)
        self.frames.append(frame)
        return frame

    def save(self, path: str | os.PathLike) -> Path:
        """Write the frames as an H.264 mp4, atomically (a temporary file, then a rename)."""
        if not self.frames:
            raise RuntimeError("no frames captured; call capture() first")
        return write_mp4(path, self.frames, self.fps)

    def close(self) -> None:
        self._renderer.close()


# -- scene overlays -------------------------------------------------------------------------------
def add_polyline(
    scene: mujoco.MjvScene,
    vertices: np.ndarray,
    radius: float = 0.004,
    rgba: Sequence[float] = (0.15, 0.45, 1.0, 0.9),
) -> int:
    """Draw the polyline through `vertices` into a scene as visual-only capsules (user geoms),
    one per segment: pass a path sampled every policy step through `simplify_polyline` first
    (once: a square's side is then one capsule, and each costs render time on a CPU renderer).

    Args:
      scene: the scene, after `update_scene` (which clears the user geoms of the last frame).
      vertices: (J, 3) m, world frame, in order.
      radius: m capsule radius.
      rgba: colour.

    Returns:
      The capsules added, as many as the scene has room for (`scene.maxgeom`).
    """
    kept = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    color = np.asarray(rgba, dtype=np.float32)
    added = 0
    for a, b in zip(kept[:-1], kept[1:], strict=True):
        if scene.ngeom >= scene.maxgeom:
            break
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            geom,
            mujoco.mjtGeom.mjGEOM_CAPSULE,
            np.zeros(3),
            np.zeros(3),
            np.eye(3).reshape(-1),
            color,
        )
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
        scene.ngeom += 1
        added += 1
    return added


def simplify_polyline(points: np.ndarray, tolerance: float) -> np.ndarray:
    """(J, 3) the vertices of a polyline through (K, 3) `points` (m) that keeps each point
    within `tolerance` (m) of its segment: from each vertex, the next is the farthest point
    whose skipped points all lie that close to the chord (greedy; the first and last points are
    kept, consecutive duplicates dropped)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 3:
        return points
    kept = [0]
    start = 0
    for end in range(2, len(points)):
        a, b = points[start], points[end]
        chord = b - a
        length = np.linalg.norm(chord)
        between = points[start + 1 : end] - a
        if length > 0:
            off = np.linalg.norm(np.cross(between, chord / length), axis=1)
            off = np.where(
                (between @ chord < 0) | (between @ chord > length**2),
                np.linalg.norm(between, axis=1),
                off,
            )
        else:
            off = np.linalg.norm(between, axis=1)
        if (off > tolerance).any():
            start = end - 1
            kept.append(start)
    kept.append(len(points) - 1)
    out = points[kept]
    step = np.linalg.norm(np.diff(out, axis=0), axis=1) > 0
    return out[np.concatenate([[True], step])]


# -- frames ---------------------------------------------------------------------------------------
def caption(
    frame: np.ndarray,
    lines: Sequence[str],
    size: int = 16,
    corner: str = "top-left",
    color: Sequence[int] = (255, 255, 255),
    background: Sequence[int] = (0, 0, 0, 150),
) -> np.ndarray:
    """A copy of an (H, W, 3) uint8 frame with `lines` of text in a corner, on a translucent
    box (Pillow's ImageDraw, its default font at `size` pixels).

    Args:
      frame: the image.
      lines: the text, one entry per line.
      size: font size in pixels.
      corner: "top-left", "top-right", "bottom-left" or "bottom-right".
      color: RGB of the text.
      background: RGBA of the box behind it.
    """
    from PIL import Image, ImageDraw, ImageFont

    corners = ("top-left", "top-right", "bottom-left", "bottom-right")
    if corner not in corners:
        raise ValueError(f"unknown corner {corner!r}; valid: {list(corners)}")
    image = Image.fromarray(np.ascontiguousarray(frame)).convert("RGBA")
    font = ImageFont.load_default(size=size)
    text = "\n".join(lines)
    layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    left, top, right, bottom = draw.multiline_textbbox((0, 0), text, font=font)
    pad = max(size // 3, 2)
    w, h = right - left + 2 * pad, bottom - top + 2 * pad
    x = pad if corner.endswith("left") else image.width - w - pad
    y = pad if corner.startswith("top") else image.height - h - pad
    draw.rectangle((x, y, x + w, y + h), fill=tuple(background))
    draw.multiline_text((x + pad - left, y + pad - top), text, font=font, fill=(*color, 255))
    return np.asarray(Image.alpha_composite(image, layer).convert("RGB"))


def side_by_side(frames: Sequence[np.ndarray]) -> np.ndarray:
    """The (H, W_1 + ... + W_k, 3) image of frames of one height, left to right."""
    heights = {f.shape[0] for f in frames}
    if len(heights) != 1:
        raise ValueError(f"frames side by side need one height, got {sorted(heights)}")
    return np.concatenate(list(frames), axis=1)


def write_mp4(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> Path:
    """Write (H, W, 3) uint8 frames as an H.264 mp4, atomically (a temporary file, then a
    rename). `frames` may be a generator: they are encoded as they come, not kept. A
    RuntimeError if there is none."""
    import imageio.v2 as imageio

    from oscar.files import atomic_write

    def write(tmp: str) -> None:
        count = 0
        with imageio.get_writer(tmp, fps=fps, macro_block_size=8) as writer:
            for frame in frames:
                writer.append_data(frame)
                count += 1
        if count == 0:
            raise RuntimeError(f"no frames to write to {path}")

    path = Path(path)
    atomic_write(path, write, suffix=".mp4")
    return path


__all__ = [
    "Overlay",
    "VideoRecorder",
    "add_polyline",
    "caption",
    "side_by_side",
    "simplify_polyline",
    "write_mp4",
]
