"""Does subsampling the online dynamics step cost accuracy? OSCAR's residual at equal steps.

OSCAR trains its dynamics model with one learner step per PPO minibatch. On the original's PPO
at 256 envs (the quick preset's task phase when this study was made; on the `cpu` recipe it
holds 1024) a minibatch holds 2048 samples (256 envs x 32 steps / 4), and a step on all of them
costs about four PPO steps on this CPU. This study isolates the subsampling question from RL noise: the
same frozen base, the same payload data (the Panda with a 0.1-2 kg box at the flange under
random motion, from `oscar.experiments.studies.delan_panda`), the online learner's settings
(Adam 1e-4, unnormalized losses, the original's, the Panda's velocity limit), the same number
of steps, and minibatches of 2048 drawn in the same order; each step trains on the first
`max_samples` of its minibatch (the learner's own random subset). Held-out errors against
MuJoCo are reported along the way.

The base is fitted here on payload-free data for `--base-minutes` (as delan_panda does).

    python -m oscar.experiments.studies.dynamics_subsampling [--quick] [--steps 800]
"""

from __future__ import annotations

import argparse
import time

import torch

from oscar.dynamics.learner import DynamicsLearner, LearnerConfig, pretrain_learner_config
from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.experiments.studies.delan_panda import PANDA_LIMIT, collect, evaluate, train

MINIBATCH = 2048
KEYS = ("torque_nmse", "H_rel_err", "gravity_rms_nm", "coriolis_nmse", "forward_nmse")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and a shorter base")
    parser.add_argument("--steps", type=int, default=None, help="learner steps per variant")
    parser.add_argument("--base-minutes", type=float, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    steps = args.steps or (320 if args.quick else 960)  # 960: 60 quick iterations x 16
    base_minutes = args.base_minutes or (0.5 if args.quick else 2.0)
    envs, n_steps = (8, 1500) if args.quick else (16, 3000)

    print(f"data: {envs} x {n_steps} steps each of payload-free, payload train and held-out")
    base_data, _ = collect(envs, n_steps, args.seed, payload=False)
    train_set, _ = collect(envs, n_steps, args.seed + 1, payload=True)
    test_set, _ = collect(4, n_steps, args.seed + 101, payload=True)
    torch.manual_seed(args.seed)
    base = DynamicsModel(model_variant("base"))
    cfg = pretrain_learner_config(velocity_limit=PANDA_LIMIT)
    train(base, cfg, base_data, 60 * base_minutes, "ema", 512, args.seed)
    print(
        f"base trained {base_minutes} min; frozen base alone on held-out payload data: "
        + ", ".join(f"{k} {v:.4g}" for k, v in evaluate(base, test_set).items() if k in KEYS)
    )

    pool = torch.nonzero(train_set.valid).squeeze(-1)
    g = torch.Generator().manual_seed(args.seed)
    order = [pool[torch.randint(0, pool.numel(), (MINIBATCH,), generator=g)] for _ in range(steps)]
    checkpoints = sorted({steps // 4, steps // 2, steps})
    rows: dict[str, dict[int, dict[str, float]]] = {}
    seconds: dict[str, float] = {}
    for cap in (None, 1024, 512, 256):
        name = "all 2048" if cap is None else str(cap)
        torch.manual_seed(args.seed + 1)
        model = DynamicsModel(model_variant("oscar"))
        model.load_base(base.state_dict())
        learner = DynamicsLearner(model, LearnerConfig(max_samples=cap, velocity_limit=PANDA_LIMIT))
        rows[name], spent = {}, 0.0
        for i, idx in enumerate(order, 1):
            batch = train_set.batch(idx, "ema", history=True)
            tic = time.perf_counter()
            learner.update(batch)
            spent += time.perf_counter() - tic
            if i in checkpoints:
                rows[name][i] = evaluate(model, test_set)
        seconds[name] = spent / steps
        print(f"  {name:>8}: {1000 * seconds[name]:.1f} ms per step")

    print(f"\nheld-out payload errors vs MuJoCo after N learner steps (minibatch {MINIBATCH})")
    print(f"{'samples':>9} {'steps':>6} " + " ".join(f"{k:>15}" for k in KEYS))
    for name, by_step in rows.items():
        for i, r in by_step.items():
            print(f"{name:>9} {i:>6} " + " ".join(f"{r[k]:>15.4g}" for k in KEYS))
    full, last = rows["all 2048"][steps], steps
    for name in ("1024", "512", "256"):
        r = rows[name][last]
        print(f"torque_nmse_ratio_{name}_vs_all = {r['torque_nmse'] / full['torque_nmse']:.3f}")
        print(f"H_rel_err_ratio_{name}_vs_all = {r['H_rel_err'] / full['H_rel_err']:.3f}")
        print(f"step_time_ratio_{name}_vs_all = {seconds[name] / seconds['all 2048']:.3f}")


if __name__ == "__main__":
    main()
