"""How well the DeLaN base learns in the demo's pretraining, and where it is accurate after.

Runs the pretraining of `make demo` (`oscar.experiments.quick.pretrain_run_config` at
`QuickConfig`'s size) and prints the base's errors against MuJoCo over its iterations, as the
run logs them (`OscarRunner._model_errors`: the envs' states at the end of each iteration's
rollout, the pretraining arm's own M and g):

- H rel err: ||H_hat(q) - M(q)||_F / ||M(q)||_F, mean over the envs;
- gravity err: mean_j |g_hat_j(q) - g_j(q)| (N m);
- masked: the fraction of the iteration's dynamics samples the learner left out (a joint at
  its limit, an arm body on the stand or table, an absurd velocity).

A snapshot of one iteration's states is noisy: the "final" figures are the means over the last 5
iterations and `first_10` the mean over the first 10.

With `--full` it also runs the quick preset's whole pretraining (`oscar pretrain --preset
quick`, or `--base RUN` to reuse one) and measures the base where a task policy takes the arm:
the deterministic policy of a trace run (`--trace-run`, by default the released
`models/trace_osc`) on the trace train distribution, and at each visited joint state q the
base's H(q) against the bare arm's M(q) (the pretraining scene's own model: the base models the
arm without payload, the residual the rest), mean over the states.

    python benchmarks/pretrain_quality.py [--quick] [--full] [--base RUN] [--trace-run DIR]

`--quick` runs a quarter of the demo's iterations (a smoke check of the benchmark itself).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from oscar.experiments.quick import QuickConfig, pretrain_run_config
from oscar.rl.phases import PRETRAIN_TASK, run_config
from oscar.rl.runner import train

CHECKPOINTS = (1, 5, 10, 20, 40, 60, 80)


def window_mean(records: list[dict], key: str, lo: int, hi: int) -> float:
    """Mean of `key` over records lo..hi-1 (those that have it)."""
    values = [r[key] for r in records[max(lo, 0) : hi] if key in r]
    return float(np.mean(values)) if values else float("nan")


def base_error_on_trace_states(base_run: Path, trace_run: Path, steps: int = 300,
                               num_envs: int = 4) -> dict[str, float]:  # fmt: skip
    """The base of `base_run` against the bare arm's M and g at the joint states the
    deterministic policy of `trace_run` visits on trace's train distribution."""
    from oscar.dynamics.learner import relative_frobenius
    from oscar.dynamics.model import DynamicsModel, model_variant
    from oscar.rl.evaluate import inference_policy
    from oscar.rl.phases import pretrained_base
    from oscar.rl.runner import build_run
    from oscar.rl.runs import latest_checkpoint, load_config
    from oscar.tasks import EnvConfig, make_env

    cfg = load_config(trace_run)
    torch.manual_seed(cfg.seed)
    setup = build_run(dataclasses.replace(cfg, pretrained=None), num_envs=num_envs,
                      distribution="train")  # fmt: skip
    policy = inference_policy(setup, cfg, latest_checkpoint(trace_run))
    env = setup.env
    qs = []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            obs, _, _, _ = env.step(policy(obs))
            qs.append(env.backend.q.clone())
    q = torch.cat(qs).double()
    model = DynamicsModel(model_variant("base"))
    model.load_base(pretrained_base(base_run))
    model.eval()
    arm = make_env(PRETRAIN_TASK, "train", EnvConfig(num_envs=1, controller="osc", seed=0))
    m = arm.backend.env_model(0)
    d = mujoco.MjData(m)
    mass = np.zeros((len(q), 7, 7))
    grav = np.zeros((len(q), 7))
    full = np.zeros((m.nv, m.nv))
    for i, qi in enumerate(q.numpy()):
        d.qpos[:7], d.qvel[:] = qi, 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        mass[i], grav[i] = full[:7, :7], d.qfrc_bias[:7]
    with torch.no_grad():
        h_hat = model.mass_matrix(q.to(model.dtype))
        g_hat = model.gravity(q.to(model.dtype))
    mass_t = torch.from_numpy(mass).to(h_hat.dtype)
    grav_t = torch.from_numpy(grav).to(g_hat.dtype)
    return {
        "H_rel_err": relative_frobenius(h_hat, mass_t),
        "gravity_err_nm": float((g_hat - grav_t).abs().mean()),
        "states": len(q),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a quarter of the iterations")
    parser.add_argument("--full", action="store_true", help="also the full quick pretraining, "
                        "measured on a trace policy's states")  # fmt: skip
    parser.add_argument("--base", type=Path, default=None, help="with --full: an existing "
                        "pretraining run instead of a new one")  # fmt: skip
    parser.add_argument("--trace-run", type=Path, default=Path("models/trace_osc"),
                        help="with --full: the trace policy whose states the base is measured on")  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="where the runs go (a "
                        "temporary folder if not given)")  # fmt: skip
    args = parser.parse_args()
    if args.full and not (args.trace_run / "config.json").is_file():
        parser.error(f"--trace-run {args.trace_run} is not a run or released model directory")
    if args.base is not None and not (args.base / "config.json").is_file():
        parser.error(f"--base {args.base} is not a run directory")
    torch.set_num_threads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="pretrain_quality_"))
    quick = QuickConfig()
    if args.quick:
        quick = dataclasses.replace(quick, pretrain_iterations=quick.pretrain_iterations // 4)
    load = os.getloadavg()[0]
    start = time.time()
    run = train(pretrain_run_config(quick, out / "demo_pretrain"))
    minutes = (time.time() - start) / 60
    records = json.loads((Path(run) / "metrics.json").read_text())
    n = len(records)
    print(f"demo pretraining: {quick.num_envs} envs x {n} iterations, {minutes:.1f} min, load "
          f"average {load:.2f} -> {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"{'iteration':>9} {'H rel err':>10} {'gravity err N m':>16} {'masked':>7}  (mean of "
          f"the 5 iterations up to it)")  # fmt: skip
    for it in [c for c in CHECKPOINTS if c <= n] + ([n] if n not in CHECKPOINTS else []):
        print(f"{it:>9} {window_mean(records, 'model/H_rel_err', it - 5, it):>10.3f} "
              f"{window_mean(records, 'model/gravity_err_nm', it - 5, it):>16.2f} "
              f"{window_mean(records, 'dynamics/masked', it - 5, it):>7.3f}")  # fmt: skip
    full = None
    if args.full:
        base = args.base
        if base is None:
            start_full = time.time()
            base = Path(train(run_config("quick", PRETRAIN_TASK, run_dir=str(out / "full"))))
            print(f"full quick pretraining: {(time.time() - start_full) / 60:.1f} min")
        full = base_error_on_trace_states(base, args.trace_run)
        print(f"base {base} on {full['states']} states of {args.trace_run}: H rel err "
              f"{full['H_rel_err']:.3f}, gravity err {full['gravity_err_nm']:.2f} N m")  # fmt: skip
    print(f"pretrain_H_rel_err_final = {window_mean(records, 'model/H_rel_err', n - 5, n):.3f}")
    print(f"pretrain_gravity_err_nm_final = "
          f"{window_mean(records, 'model/gravity_err_nm', n - 5, n):.2f}")  # fmt: skip
    print(f"pretrain_masked_fraction_first_10 = "
          f"{window_mean(records, 'dynamics/masked', 0, 10):.3f}")  # fmt: skip
    print(f"pretrain_minutes = {minutes:.2f}")
    if full is not None:
        print(f"base_H_rel_err_on_trace_states = {full['H_rel_err']:.3f}")


if __name__ == "__main__":
    main()
