"""Offscreen rendering of one env of a backend into an mp4 (`mujoco.Renderer`, imageio/ffmpeg).

On a machine without a GPU set `MUJOCO_GL=egl` (Mesa renders on the CPU); the Makefile does.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from oscar.sim.backend import SimBackend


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

    def capture(self) -> np.ndarray:
        """Render the env's current state; returns the (height, width, 3) uint8 frame."""
        self.backend.env_data(self.env, self._data)
        self._renderer.update_scene(self._data, camera=self._camera)
        frame = self._renderer.render().copy()
        self.frames.append(frame)
        return frame

    def save(self, path: str | os.PathLike) -> Path:
        """Write the frames as an H.264 mp4, atomically (a temporary file, then a rename)."""
        import imageio.v2 as imageio

        if not self.frames:
            raise RuntimeError("no frames captured; call capture() first")
        from oscar.files import atomic_write

        path = Path(path)
        atomic_write(path, lambda tmp: imageio.mimsave(tmp, self.frames, fps=self.fps,
                                                       macro_block_size=8), suffix=".mp4")  # fmt: skip
        return path

    def close(self) -> None:
        self._renderer.close()
