"""Offscreen video of a backend env."""

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from oscar.robot.panda import DEFAULT_QPOS, build_panda
from oscar.sim.mujoco_cpu import MujocoCpuBackend
from oscar.sim.render import VideoRecorder


def test_video_shows_the_arm_moving(tmp_path):
    be = MujocoCpuBackend(build_panda(), 2, home_qpos=DEFAULT_QPOS["trace"])
    rec = VideoRecorder(be, env=1, width=160, height=120, fps=25)
    first = rec.capture()
    for _ in range(15):
        be.step(torch.zeros(2, 7, dtype=torch.float64))  # no compensation: it falls
        rec.capture()
    assert first.shape == (120, 160, 3) and first.std() > 5  # not a blank frame
    assert np.abs(rec.frames[-1].astype(int) - first.astype(int)).mean() > 1  # the arm moved
    path = rec.save(tmp_path / "clip.mp4")
    frames = iio.imread(path)
    assert frames.shape[0] == 16
    with pytest.raises(KeyError, match="no camera named 'top'"):
        VideoRecorder(be, camera="top")
