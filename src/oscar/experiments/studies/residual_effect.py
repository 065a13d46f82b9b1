"""Does a trained OSCAR residual help? Base alone vs base + residual on the policy's own samples.

Loads an `oscar train` run's checkpoint (policy, dynamics model, env state), rolls the
deterministic policy out in fresh envs of a distribution, and collects the `dynamics`
observation group of every step after a warm-up: (q, qd, qdd estimate, applied torque, valid,
history), the samples the learner trains on. On the valid ones it compares the frozen base
alone with base + residual (+ extrinsics):

- inverse: tau_hat = H qdd + c + g against the applied torque (what the OSC acts on);
- forward: qdd_hat = H^-1 (tau - c - g) against the acceleration estimate (also trained on).

Both as the loss the learner sums (sum over joints of squared errors, mean over samples) and per
joint as RMS.

    python -m oscar.experiments.studies.residual_effect RUN [--checkpoint model_59.pt]
        [--distribution train] [--quick]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.dynamics.sample import DynamicsSample
from oscar.rl.ppo import DYNAMICS_GROUP
from oscar.rl.runner import build_run
from oscar.rl.runs import latest_checkpoint, load_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="an `oscar train --controller oscar` run directory")
    parser.add_argument("--checkpoint", default=None, help="file in the run (default: latest)")
    parser.add_argument("--distribution", default="train")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument(
        "--steps", type=int, default=200, help="policy steps (the first 30 warm up)"
    )
    parser.add_argument("--quick", action="store_true", help="16 envs, 80 steps")
    args = parser.parse_args()
    torch.set_num_threads(1)
    envs, steps = (16, 80) if args.quick else (args.envs, args.steps)
    run = Path(args.run)
    cfg = load_config(run)
    if cfg.controller != "oscar":
        raise SystemExit(f"{run} is a {cfg.controller} run: it has no learned model")
    path = run / args.checkpoint if args.checkpoint else latest_checkpoint(run)
    torch.manual_seed(5)
    setup = build_run(cfg, num_envs=envs, distribution=args.distribution)
    env, model = setup.env, setup.model
    runner = setup.runner(cfg, log_dir=None)
    runner.load_weights(str(path))
    policy = runner.get_inference_policy()
    if model.residual is None:
        raise SystemExit(f"{run} trains no residual: nothing to compare with the base")
    base = DynamicsModel(model_variant("base"))
    base.load_base(model.state_dict())

    rows = []
    obs = env.get_observations()
    with torch.inference_mode():
        for t in range(steps):
            obs, *_ = env.step(policy(obs).clamp(-1.0, 1.0))
            if t >= 30:
                rows.append(obs[DYNAMICS_GROUP].clone())
    samples = DynamicsSample.from_flat(torch.cat(rows), env.cfg.history_length, model.n)
    keep = samples.clean  # no joint limit or arm-world contact in the step
    kept = samples[keep]
    q, qd, qdd, tau = (t.to(model.dtype) for t in (kept.q, kept.qd, kept.qdd, kept.tau))
    with torch.no_grad():
        z = model.encode(kept.history) if model.uses_extrinsics else None
        pred = {
            "base": (base.inverse(q, qd, qdd), base(q, qd, tau)),
            "base+residual": (model.inverse(q, qd, qdd, z), model(q, qd, tau, z)),
        }

    print(
        f"{run} {path.name}, {args.distribution}: {int(keep.sum())} valid samples of "
        f"{envs} envs x {steps - 30} steps"
    )
    print(f"{'model':>14} {'torque loss':>12} {'fwd loss':>10}  torque RMS per joint (N m)")
    losses = {}
    for name, (tau_hat, qdd_hat) in pred.items():
        inv = float((tau_hat - tau).pow(2).sum(-1).mean())
        fwd = float((qdd_hat - qdd).pow(2).sum(-1).mean())
        losses[name] = (inv, fwd)
        rms = (tau_hat - tau).pow(2).mean(0).sqrt()
        print(f"{name:>14} {inv:>12.2f} {fwd:>10.1f}  {rms.numpy().round(2)}")
    print(f"{'target std':>14} {'':>12} {'':>10}  {tau.std(0).numpy().round(2)}")
    print(f"torque_loss_base = {losses['base'][0]:.3f}")
    print(f"torque_loss_residual = {losses['base+residual'][0]:.3f}")
    print(f"forward_loss_base = {losses['base'][1]:.2f}")
    print(f"forward_loss_residual = {losses['base+residual'][1]:.2f}")


if __name__ == "__main__":
    main()
