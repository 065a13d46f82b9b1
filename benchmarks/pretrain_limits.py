"""What limits the pretrained base's H error away from the tasks' states: coverage, samples,
steps or capacity (issue 26).

Records two sample sets on the pretraining arm (the `pretrain` task's scene: the bare arm, its
nominal joint parameters) and fits fresh DeLaN bases on them offline (`oscar.dynamics.fit`, the
quick preset's pretraining learner: per-joint normalized losses, lr 3e-3 on a cosine to 1 %,
512 samples a step, samples in a constraint masked):

- "pretrain": the motion of a pretraining run's own policy (`--policy`, by default the released
  `models/pretrain_arm`; its stochastic actions, as in its rollouts) on a pretraining
  distribution (`--distribution`, `arm`), through the OSC with that run's base;
- "joint": joint-space random motion that fills the joint ranges less 15 % (the torque of
  `oscar.experiments.studies.delan_panda.RandomMotion`: gravity compensation plus a
  mass-matrix-scaled PD toward targets drawn uniformly every 0.5-1 s, and smooth noise), with
  no controller in between.

Each sample holds the env's acceleration estimate (what pretraining trains on: the plain finite
difference of qd over the step, the step's mean acceleration), MuJoCo's own acceleration at the
step's end state (M^-1 (tau - qfrc_bias), the torque held over the step) and the step's start
state. A fit's TARGET: "estimate" (the env's sample: end state, the estimate), "true" (end
state, MuJoCo's acceleration) or "midpoint" (the mean of the start and end q and qd, the
estimate: the state the step's mean acceleration belongs to). Envs are split: three quarters train, a quarter held out.

Per fit it prints, against MuJoCo's M and g: H rel err (mean over states of ||H_hat - M||_F /
||M||_F) and gravity RMS (N m) on the fit's own training states ("train"), on the held-out envs
of the same motion ("held-out") and on joint states drawn uniformly with a 15 % margin
(`pretrain_quality.uniform_states`, the issue's key) and a 30 % one, at checkpoints over the
fit. Training H
error low and uniform high is coverage; both high, at a budget where the "joint" set reaches
a low uniform error, is the motion's excitation; both high everywhere is steps or capacity.
For each set also: how much of the torque the inertial term carries (per joint, RMS of M qdd
over RMS of tau: the part of the signal that identifies H), the acceleration estimate's
relative error and the fraction of samples masked.

    python benchmarks/pretrain_limits.py [--policy DIR] [--envs N] [--steps S]
        [--fit SET:WIDTHxDEPTH:STEPS[:TARGET] ...]
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from pretrain_quality import pretraining_arm, score_model, true_dynamics, uniform_states

from oscar.dynamics.acceleration import AccelerationEstimator
from oscar.dynamics.delan import DelanConfig
from oscar.dynamics.fit import FitConfig, fit
from oscar.dynamics.learner import LearnerConfig
from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.experiments.studies.delan_panda import DT, RandomMotion
from oscar.robot.panda import VELOCITY_LIMIT

MARGINS = (0.15, 0.3)
"""The uniform states' margins (fractions of each joint's range left out at each end): the
issue's 15 %, and 30 % (the ranges' middle 40 %: where a motion's states lie densest)."""
KEYS = ("q", "qd", "q0", "qd0", "qdd", "qdd_true", "tau", "H", "g", "clean")
TARGETS = ("estimate", "true", "midpoint")
"""What a fit trains on (module docstring)."""


@dataclass
class Samples:
    """E envs x S steps of samples, flattened env-major: q, qd (N, 7) rad, rad/s; qdd (the
    env's estimate) and qdd_true (MuJoCo's) (N, 7) rad/s^2; tau (N, 7) N m; H (N, 7, 7) kg m^2
    and g (N, 7) N m, MuJoCo's at q; clean (N,) bool (not diverged, no joint limit, no contact
    with the world); env (N,) long."""

    tensors: dict[str, torch.Tensor]
    env: torch.Tensor

    def subset(self, envs: torch.Tensor) -> dict[str, torch.Tensor]:
        """The clean samples of the envs `envs`."""
        keep = torch.isin(self.env, envs) & self.tensors["clean"]
        return {k: v[keep] for k, v in self.tensors.items()}


def record_step(
    rec: dict[str, list],
    be,
    start: tuple[torch.Tensor, torch.Tensor],
    qdd: torch.Tensor,
    clean: torch.Tensor,
) -> None:
    """Append one step's sample of backend `be` (its state at the step's end; `start`, its q
    and qd at the step's start)."""
    tau = be.applied_torque.clone()
    mass = be.mass_matrix.clone()
    true = torch.linalg.solve(mass, (tau - be.bias).unsqueeze(-1)).squeeze(-1)
    for key, value in (
        ("q", be.q),
        ("qd", be.qd),
        ("q0", start[0]),
        ("qd0", start[1]),
        ("qdd", qdd),
        ("qdd_true", true),
        ("tau", tau),
        ("H", mass),
        ("g", be.gravity),
        ("clean", clean),
    ):
        rec[key].append(value.clone())


def stack(rec: dict[str, list], envs: int) -> Samples:
    steps = len(rec["q"])
    tensors = {k: torch.stack(v, 1).flatten(0, 1) for k, v in rec.items()}
    tensors = {k: v.float() if v.is_floating_point() else v for k, v in tensors.items()}
    return Samples(tensors, torch.arange(envs).repeat_interleave(steps))


def pretrain_samples(policy_dir: Path, distribution: str, envs: int, steps: int) -> Samples:
    """The stochastic policy of a pretraining run on `distribution`, its base in the OSC."""
    from oscar.rl.runner import build_run
    from oscar.rl.runs import latest_checkpoint, load_config

    cfg = load_config(policy_dir)
    torch.manual_seed(cfg.seed)
    setup = build_run(replace(cfg, pretrained=None), num_envs=envs, distribution=distribution)
    runner = setup.runner(cfg, log_dir=None)
    runner.load_weights(str(latest_checkpoint(policy_dir)), critic=False)
    actor = runner.get_inference_policy()
    env, rec = setup.env, {k: [] for k in KEYS}
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            start = (env.backend.q.clone(), env.backend.qd.clone())
            obs, _, dones, _ = env.step(actor(obs, stochastic_output=True).clamp(-1.0, 1.0))
            s = env.dynamics_sample
            # an env reset in the step holds its new episode's start, not the sample's state
            clean = s.valid & ~s.joint_limit & ~s.arm_world_contact & ~dones.bool()
            record_step(rec, env.backend, start, s.qdd, clean)
    return stack(rec, envs)


def joint_samples(envs: int, steps: int, seed: int = 0) -> Samples:
    """Joint-space random motion (`RandomMotion`) of the pretraining scene's arm."""
    from oscar.tasks import EnvConfig, make_env

    env = make_env("pretrain", "arm", EnvConfig(num_envs=envs, controller="osc", seed=seed))
    be, ids = env.backend, torch.arange(envs)
    motion = RandomMotion(envs, np.random.default_rng(seed))
    be.reset(ids, motion.poses(envs))
    est = AccelerationEstimator(envs, 7, dt=DT, smoothing=0.5)
    est.reset(None, be.qd.clone())
    rec, settled = {k: [] for k in KEYS}, torch.zeros(envs, dtype=torch.long)
    for _ in range(steps):
        start = (be.q.clone(), be.qd.clone())
        be.step(motion.torque(be), 4)
        if be.diverged.any():
            bad = torch.nonzero(be.diverged).squeeze(-1)
            est.reset(bad, be.qd[bad].clone())
            settled[bad] = 0
        qdd = est.update(be.qd)
        settled += 1
        clean = ~be.diverged & ~be.arm_limit_hit & ~be.arm_world_contact & (settled >= 2)
        record_step(rec, be, start, qdd, clean)
    return stack(rec, envs)


def signal(data: dict[str, torch.Tensor]) -> dict[str, float | np.ndarray]:
    """Over the clean samples: per joint, RMS of M qdd (MuJoCo's qdd) over RMS of tau (the part
    of the torque that identifies H); the acceleration estimate's RMS error over the RMS of
    MuJoCo's qdd."""
    inertial = (data["H"].double() @ data["qdd_true"].double().unsqueeze(-1)).squeeze(-1)
    share = inertial.pow(2).mean(0).sqrt() / data["tau"].double().pow(2).mean(0).sqrt()
    err = (data["qdd"] - data["qdd_true"]).double().pow(2).mean().sqrt()
    return {
        "inertial_share": share.numpy(),
        "estimate_rel_err": float(err / data["qdd_true"].double().pow(2).mean().sqrt()),
    }


def h_and_g(model: DynamicsModel, q: torch.Tensor, mass: np.ndarray, grav: np.ndarray) -> str:
    """The H error and gravity RMS of `score_model`, as one table cell."""
    sc = score_model(model, q, mass, grav)
    return f"{sc['H_rel_err']:.3f} {sc['gravity_rms_nm']:5.2f}"


def run_fit(
    spec: str, sets: dict[str, Samples], uniform: dict[str, tuple], checkpoints: int
) -> None:
    """One fit `SET:WIDTHxDEPTH:STEPS[:TARGET]`, its errors printed at `checkpoints` points."""
    name, size, steps_s, *rest = spec.split(":")
    width, depth = (int(x) for x in size.split("x"))
    steps, target = int(steps_s), (rest[0] if rest else "estimate")
    data = sets[name]
    envs = int(data.env.max()) + 1
    train_envs, held_envs = torch.arange(envs * 3 // 4), torch.arange(envs * 3 // 4, envs)
    train, held = data.subset(train_envs), data.subset(held_envs)
    q, qd = train["q"], train["qd"]
    if target == "midpoint":
        q, qd = (q + train["q0"]) / 2, (qd + train["qd0"]) / 2
    qdd = train["qdd_true"] if target == "true" else train["qdd"]
    dataset = {"q": q, "qd": qd, "qdd": qdd, "tau": train["tau"]}
    evals = {}
    for label, part in (("train", train), ("held-out", held)):
        pick = torch.randperm(len(part["q"]), generator=torch.Generator().manual_seed(0))[:2000]
        evals[label] = (
            part["q"][pick],
            part["H"][pick].double().numpy(),
            part["g"][pick].double().numpy(),
        )
    evals |= uniform
    torch.manual_seed(0)
    model = DynamicsModel(model_variant("base", base=DelanConfig(hidden=width, depth=depth)))
    learner = LearnerConfig(
        lr=3e-3, normalize_joints=True, velocity_limit=tuple((10.0 * VELOCITY_LIMIT).tolist())
    )
    print(
        f"fit {spec}: {len(dataset['q'])} training samples of {len(train_envs)} envs, "
        f"{sum(p.numel() for p in model.parameters())} parameters"
    )
    print(f"{'step':>6} {'s':>5}  " + "  ".join(f"{k:>10} H, g" for k in evals))
    marks = {math.ceil(steps * (i + 1) / checkpoints) for i in range(checkpoints)}
    start = time.time()

    def report(step: int, elapsed: float, losses: dict[str, float]) -> None:
        if step in marks:
            model.eval()
            row = "  ".join(f"{h_and_g(model, *evals[k]):>15}" for k in evals)
            model.train()
            print(f"{step:>6} {time.time() - start:5.0f}  {row}", flush=True)

    fit(
        model,
        dataset,
        FitConfig(steps=steps, batch_size=512, final_lr_fraction=0.01),
        learner,
        callback=report,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", type=Path, default=Path("models/pretrain_arm"))
    parser.add_argument("--distribution", default="arm")
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--steps", type=int, default=400, help="policy steps per env")
    parser.add_argument("--checkpoints", type=int, default=4)
    parser.add_argument(
        "--fit",
        nargs="*",
        default=["pretrain:128x3:4000", "joint:128x3:4000"],
        help="SET:WIDTHxDEPTH:STEPS[:TARGET] (SET: pretrain, joint; TARGET: one of "
        f"{list(TARGETS)})",
    )
    args = parser.parse_args()
    for spec in args.fit:
        parts = spec.split(":")
        if (
            len(parts) not in (3, 4)
            or parts[0] not in ("pretrain", "joint")
            or (len(parts) == 4 and parts[3] not in TARGETS)
        ):
            parser.error(
                f"--fit {spec}: SET:WIDTHxDEPTH:STEPS[:TARGET], SET one of pretrain, "
                f"joint, TARGET one of {list(TARGETS)}"
            )
    torch.set_num_threads(1)
    print(f"load average {os.getloadavg()[0]:.2f}")
    needed = {spec.split(":")[0] for spec in args.fit}
    sets: dict[str, Samples] = {}
    for name in sorted(needed):
        start = time.time()
        sets[name] = (
            pretrain_samples(args.policy, args.distribution, args.envs, args.steps)
            if name == "pretrain"
            else joint_samples(args.envs, args.steps)
        )
        t = sets[name].tensors
        clean = t["clean"]
        sig = signal({k: v[clean] for k, v in t.items()})
        share = " ".join(f"{x:.2f}" for x in sig["inertial_share"])
        print(
            f"set {name}: {len(clean)} samples, {1 - float(clean.float().mean()):.3f} masked, "
            f"RMS(M qdd) / RMS(tau) by joint {share}, qdd estimate's relative RMS error "
            f"{sig['estimate_rel_err']:.2f}, {time.time() - start:.0f} s"
        )
    arm, uniform = pretraining_arm(), {}
    for margin in MARGINS:
        q = uniform_states(2000, margin)
        uniform[f"uniform_{round(100 * margin)}"] = (torch.from_numpy(q), *true_dynamics(arm, q))
    for spec in args.fit:
        run_fit(spec, sets, uniform, args.checkpoints)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
