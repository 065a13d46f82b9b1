"""Demo: the Panda holds its pose under gravity compensation while its joints are kicked.

Each env carries a 1 kg box under the flange and its own randomized joint friction, damping,
armature and link inertia (the `train` distribution). The controller is

    tau = g(q) + M(q) (w^2 (q0 - q) - 2 w qd),

with MuJoCo's gravity torques g(q) of the arm plus payload and its joint-space mass matrix M(q):
a critically damped joint impedance of bandwidth w around the start pose q0, decoupled by M (a
diagonal joint PD is not: the Panda's wrist inertias are strongly coupled), computed once per
20 ms policy step and held over 4 physics substeps of 5 ms (w dt must stay well below 1 for a
held torque to be stable). Every second a random torque pulse kicks the joints (0.1 s long,
sized to give each joint an angular acceleration of up to `kick_accel`); the table shows the end
effector pushed away and coming back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from oscar.robot.panda import DEFAULT_QPOS, TORQUE_LIMIT, build_panda
from oscar.robot.payloads import attach_weight
from oscar.sim.randomization import apply_joint_randomization, joint_randomization
from oscar.sim.registry import make_backend


@dataclass
class HoldPoseDemoConfig:
    """The simulator demos: the arm holding its pose while kicked, then scripted path tracing
    (videos and tables in --out)."""

    num_envs: int = 4
    """Number of envs simulated together."""
    seconds: float = 4.5
    """Simulated duration (s)."""
    kick_every: float = 1.0
    """Seconds between joint kicks (the first comes at half this)."""
    kick_accel: float = 8.0
    """Largest joint acceleration (rad/s^2) a kick gives; its torque is that times the joint's
    inertia, random in sign and size per joint."""
    bandwidth: float = 10.0
    """Natural frequency w (rad/s) of the holding PD on every joint."""
    out: Path = Path("outputs/demo")
    """Folder for `hold_pose.mp4`."""
    video: bool = True
    """Record env 0."""
    seed: int = 0
    """Seed of the randomization and the kicks."""


def run_hold_pose(cfg: HoldPoseDemoConfig) -> dict[str, float]:
    """Run the demo, print its table; returns the headline numbers."""
    spec = build_panda()
    attach_weight(spec, "box", (0.0275, 0.0275, 0.02), mass=1.0)
    q0 = DEFAULT_QPOS["trace"]
    be = make_backend("cpu", spec, cfg.num_envs, ee_site="weight_site", home_qpos=q0)
    gen = torch.Generator().manual_seed(cfg.seed)
    ids = torch.arange(cfg.num_envs)
    apply_joint_randomization(be, ids, joint_randomization("train"), gen)
    be.commit_model(ids)
    start = torch.from_numpy(np.broadcast_to(q0, (cfg.num_envs, 7)).copy())
    be.reset(ids, start)
    ee0 = be.ee_pos.clone()

    limit = torch.from_numpy(TORQUE_LIMIT)
    inertia = torch.diagonal(be.mass_matrix, dim1=1, dim2=2).clone()  # (N, 7) kg m^2
    recorder = None
    if cfg.video:
        from oscar.sim.render import VideoRecorder

        recorder = VideoRecorder(be, env=0)
    substeps, dt = 4, 4 * be.timestep
    steps = int(round(cfg.seconds / dt))
    kick = torch.zeros(cfg.num_envs, 7, dtype=torch.float64)
    print(
        f"{'t [s]':>6} {'kick [N m]':>10} {'ee dev mean [mm]':>16} {'ee dev max [mm]':>15} "
        f"{'joint err max [deg]':>19}"
    )
    worst, final, diverged, wall = 0.0, 0.0, 0, time.perf_counter()
    for k in range(steps):
        t = k * dt
        phase = (t + cfg.kick_every / 2) % cfg.kick_every
        if phase < dt / 2:
            u = 2 * torch.rand(cfg.num_envs, 7, generator=gen, dtype=torch.float64) - 1
            kick = cfg.kick_accel * inertia * u
        elif phase > 0.1:
            kick = torch.zeros_like(kick)
        accel = cfg.bandwidth**2 * (start - be.q) - 2.0 * cfg.bandwidth * be.qd  # (N, 7) rad/s^2
        tau = be.gravity + torch.einsum("nij,nj->ni", be.mass_matrix, accel) + kick
        be.step(torch.clamp(tau, -limit, limit), substeps)
        diverged += int(be.diverged.sum())
        dev = (be.ee_pos - ee0).norm(dim=1) * 1000
        worst = max(worst, dev.max().item())
        final = dev.max().item()
        if recorder is not None:
            recorder.capture()
        if k % int(round(0.25 / dt)) == 0:
            err = np.degrees((be.q - start).abs().max().item())
            print(
                f"{t + dt:6.2f} {kick.abs().max().item():10.2f} {dev.mean().item():16.3f} "
                f"{dev.max().item():15.3f} {err:19.3f}"
            )
    wall = time.perf_counter() - wall
    result = {
        "max_ee_deviation_mm": worst,
        "final_ee_deviation_mm": final,
        "diverged": float(diverged),
    }
    if recorder is not None:
        path = recorder.save(cfg.out / "hold_pose.mp4")
        recorder.close()
        print(f"video: {path}")
    print(f"simulated {cfg.seconds:.1f} s x {cfg.num_envs} envs in {wall:.1f} s wall")
    for key, value in result.items():
        print(f"{key} = {value:.3f}")
    return result
