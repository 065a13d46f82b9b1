"""How well the DeLaN base learns in the demo's pretraining, and where it is accurate after.

Runs the pretraining of `make demo` (`oscar.demos.pipeline.pretrain_run_config` at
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

It then scores the base (the quick preset's, or `--base RUN`) on where an arm can be, not
only where the pretraining took it (issue 26), against the pretraining arm's own `mj_fullM` and
gravity (the bare arm, its nominal joint parameters, q' = 0):

- uniform: joint states drawn uniformly over the Panda's joint ranges (`JOINT_LOWER/UPPER`),
  with a 15 % margin at each end and without (`UNIFORM_STATES` draws each, a fixed seed);
- expert: the joint states the tasks' scripted experts visit (8 envs, one episode each, every
  4th step: trace train circles and zero-shot squares, push, pour);
- per set: H rel err (mean over the states of ||H_hat - M||_F / ||M||_F), gravity RMS (N m,
  over states and joints), per joint the gravity RMS and the H row error (||row_i(H_hat - M)||
  / ||row_i(M)||, mean over states); for the 15 %-margin set the 7 x 7 entry errors
  (RMS of H_hat_ij - M_ij over the states, divided by the RMS of M's diagonal entries i, j).

    python benchmarks/pretrain_quality.py [--quick] [--full] [--base RUN] [--trace-run DIR]
    python benchmarks/pretrain_quality.py --no-demo --base models/pretrain
    python benchmarks/pretrain_quality.py --no-demo --full [--distribution NAME]
        [--iterations N] [--dynamics FIELD=VALUE ...]

`--quick` runs a quarter of the demo's iterations (a smoke check of the benchmark itself).
`--no-demo --base RUN` skips the demo's pretraining: it scores `--base` (a run or a released
model directory) alone. `--full` times the quick preset's pretraining (`pretrain_minutes`);
`--distribution NAME`, `--iterations N` and `--dynamics FIELD=VALUE ...` change its motion,
length and learner.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

from oscar.demos.pipeline import QuickConfig, pretrain_run_config
from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.rl.config import quick_pretrain_dynamics
from oscar.rl.phases import PRETRAIN_TASK, pretrained_base, run_config
from oscar.rl.runner import train
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER

CHECKPOINTS = (1, 5, 10, 20, 40, 60, 80)
UNIFORM_STATES = 2000
"""Joint states drawn for each uniform set."""
MARGINS = (0.15, 0.0)
"""The uniform sets' margins at each end of a joint's range, as fractions of the range."""
EXPERTS = {
    "trace_train": ("trace", "train"),
    "trace_zero_shot": ("trace", "zero_shot"),
    "push": ("push", "train"),
    "pour": ("pour", "train"),
}
"""The scripted experts' state sets: name -> (task, distribution)."""


def window_mean(records: list[dict], key: str, lo: int, hi: int) -> float:
    """Mean of `key` over records lo..hi-1 (those that have it)."""
    values = [r[key] for r in records[max(lo, 0) : hi] if key in r]
    return float(np.mean(values)) if values else float("nan")


def pretraining_arm() -> mujoco.MjModel:
    """The pretraining scene's model: the bare arm with its nominal joint parameters."""
    from oscar.tasks import EnvConfig, make_env

    env = make_env(PRETRAIN_TASK, "train", EnvConfig(num_envs=1, controller="osc", seed=0))
    return env.backend.env_model(0)


def true_dynamics(model: mujoco.MjModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's arm mass matrix (B, 7, 7) kg m^2 (`mj_fullM`) and gravity torques (B, 7) N m
    (`qfrc_bias` at q' = 0) at the joint states q (B, 7) rad of `model`'s arm."""
    d = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    mass, grav = np.zeros((len(q), 7, 7)), np.zeros((len(q), 7))
    for i, qi in enumerate(q):
        d.qpos[:7], d.qvel[:] = qi, 0.0
        mujoco.mj_forward(model, d)
        mujoco.mj_fullM(model, d, full)
        mass[i], grav[i] = full[:7, :7], d.qfrc_bias[:7]
    return mass, grav


def uniform_states(n: int, margin: float, seed: int = 0) -> np.ndarray:
    """(n, 7) rad joint states drawn uniformly over the Panda's joint ranges less `margin` (a
    fraction of each range) at each end."""
    span = JOINT_UPPER - JOINT_LOWER
    lo, hi = JOINT_LOWER + margin * span, JOINT_UPPER - margin * span
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, 7))


def expert_states(task: str, distribution: str, num_envs: int = 8, every: int = 4) -> np.ndarray:
    """(S, 7) rad the joint states a task's scripted expert visits: `num_envs` envs, one episode
    each, every `every`-th step."""
    from oscar.tasks import EnvConfig, make_env, run_episodes
    from oscar.tasks.pour import pour_expert
    from oscar.tasks.push import PushExpert
    from oscar.tasks.trace import trace_expert

    env = make_env(task, distribution, EnvConfig(num_envs=num_envs, controller="osc", seed=0))
    policy = {"trace": trace_expert, "pour": pour_expert}.get(task) or PushExpert(env)
    qs: list[np.ndarray] = []

    def record(step: int, dones: torch.Tensor, finished: torch.Tensor) -> None:
        if step % every == 0:
            qs.append(env.backend.q[finished == 0].cpu().numpy())

    run_episodes(env, policy, on_step=record)
    return np.concatenate(qs)


def score(
    h_hat: np.ndarray, g_hat: np.ndarray, mass: np.ndarray, grav: np.ndarray
) -> dict[str, Any]:
    """A base's H_hat (B, 7, 7) and g_hat (B, 7) against the true M and g at the same B states
    (module docstring): "H_rel_err", "gravity_rms_nm" and "gravity_mae_nm"
    (the mean absolute error, floats), "H_row_rel_err" and
    "gravity_rms_nm_joint" (7 each), "H_entry_rel_err" (7 x 7)."""
    err_h, err_g = h_hat - mass, g_hat - grav
    diag_rms = np.sqrt((np.diagonal(mass, axis1=1, axis2=2) ** 2).mean(0))
    return {
        "H_rel_err": float(
            (np.linalg.norm(err_h, axis=(1, 2)) / np.linalg.norm(mass, axis=(1, 2))).mean()
        ),
        "gravity_rms_nm": float(np.sqrt((err_g**2).mean())),
        "gravity_mae_nm": float(np.abs(err_g).mean()),
        "H_row_rel_err": (np.linalg.norm(err_h, axis=2) / np.linalg.norm(mass, axis=2)).mean(0),
        "gravity_rms_nm_joint": np.sqrt((err_g**2).mean(0)),
        "H_entry_rel_err": np.sqrt((err_h**2).mean(0)) / np.sqrt(np.outer(diag_rms, diag_rms)),
        "states": len(mass),
    }


def load_base(run: Path) -> DynamicsModel:
    """The DeLaN base of a pretraining run or released base directory, in eval mode."""
    model = DynamicsModel(model_variant("base"))
    model.load_base(pretrained_base(run))
    return model.eval()


def score_model(
    model: DynamicsModel, q: torch.Tensor, mass: np.ndarray, grav: np.ndarray
) -> dict[str, Any]:
    """`score` of the base `model` at the joint states q (B, 7) rad against the true M and g
    at them (`true_dynamics`)."""
    q = q.to(model.dtype)
    with torch.no_grad():
        h_hat, g_hat = model.mass_matrix(q), model.gravity(q)
    return score(h_hat.double().numpy(), g_hat.double().numpy(), mass, grav)


def score_states(model: DynamicsModel, arm: mujoco.MjModel, q: np.ndarray) -> dict[str, Any]:
    """`score_model` at the joint states q (B, 7) rad against `arm`'s M and g."""
    return score_model(model, torch.from_numpy(q), *true_dynamics(arm, q))


def state_sets() -> dict[str, np.ndarray]:
    """The joint-state sets a base is scored on: "uniform_15" (15 % margin), "uniform_0" and
    the experts' (`EXPERTS`)."""
    sets = {f"uniform_{round(100 * m)}": uniform_states(UNIFORM_STATES, m) for m in MARGINS}
    return sets | {name: expert_states(*spec) for name, spec in EXPERTS.items()}


def headline(scores: dict[str, dict[str, Any]]) -> dict[str, float]:
    """The issue's keys from the per-set scores: the 15 %-margin uniform set's H error and
    gravity RMS, and the mean over the experts' sets of their H errors."""
    return {
        "uniform_H_rel_err_mean": scores["uniform_15"]["H_rel_err"],
        "uniform_gravity_rms_nm": scores["uniform_15"]["gravity_rms_nm"],
        "uniform_nomargin_H_rel_err_mean": scores["uniform_0"]["H_rel_err"],
        "uniform_nomargin_gravity_rms_nm": scores["uniform_0"]["gravity_rms_nm"],
        "expert_states_H_rel_err_mean": float(np.mean([scores[n]["H_rel_err"] for n in EXPERTS])),
    }


def print_scores(base: Path, scores: dict[str, dict[str, Any]]) -> None:
    """The per-set table, per joint and (15 % margin) per entry of H."""
    print(f"base {base} against the bare arm's M and g")
    print(
        f"{'states':>16} {'n':>5} {'H rel err':>10} {'g RMS N m':>10}  H row err by joint | "
        f"g RMS by joint (N m)"
    )
    for name, sc in scores.items():
        rows = " ".join(f"{x:.2f}" for x in sc["H_row_rel_err"])
        grav = " ".join(f"{x:.2f}" for x in sc["gravity_rms_nm_joint"])
        print(
            f"{name:>16} {sc['states']:>5} {sc['H_rel_err']:>10.3f} "
            f"{sc['gravity_rms_nm']:>10.2f}  {rows} | {grav}"
        )
    print("H entry errors on uniform_15 (RMS error / RMS diagonal):")
    for row in scores["uniform_15"]["H_entry_rel_err"]:
        print("   " + " ".join(f"{x:5.2f}" for x in row))


def base_error_on_trace_states(
    base_run: Path, trace_run: Path, steps: int = 300, num_envs: int = 4
) -> dict[str, float]:
    """The base of `base_run` against the bare arm's M and g at the joint states the
    deterministic policy of `trace_run` visits on trace's train distribution."""
    from oscar.rl.evaluate import inference_policy
    from oscar.rl.runner import build_run
    from oscar.rl.runs import latest_checkpoint, load_config

    cfg = load_config(trace_run)
    torch.manual_seed(cfg.seed)
    setup = build_run(
        dataclasses.replace(cfg, pretrained=None), num_envs=num_envs, distribution="train"
    )
    policy = inference_policy(setup, cfg, latest_checkpoint(trace_run))
    env = setup.env
    qs = []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            obs, _, _, _ = env.step(policy(obs))
            qs.append(env.backend.q.clone())
    q = torch.cat(qs).double().numpy()
    sc = score_states(load_base(base_run), pretraining_arm(), q)
    return {"H_rel_err": sc["H_rel_err"], "gravity_err_nm": sc["gravity_mae_nm"], "states": len(q)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a quarter of the iterations")
    parser.add_argument(
        "--full", action="store_true", help="also the full quick pretraining, timed and scored"
    )
    parser.add_argument(
        "--distribution",
        default=None,
        help="with --full: the pretraining distribution (the quick preset's if not given)",
    )
    parser.add_argument(
        "--dynamics",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="with --full: the quick preset's pretraining learner with these "
        "DynamicsTrainConfig fields changed (e.g. steps_per_minibatch=8)",
    )
    parser.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="with --full: the pretraining's iterations (the quick preset's if not given)",
    )
    parser.add_argument(
        "--base",
        type=Path,
        default=None,
        help="score this pretraining run or released base instead of a new full pretraining",
    )
    parser.add_argument("--no-demo", action="store_true", help="skip the demo's pretraining")
    parser.add_argument(
        "--trace-run",
        type=Path,
        default=Path("models/trace_osc"),
        help="the trace policy whose states the base is also scored on",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="where the runs go (a temporary folder if not given)"
    )
    args = parser.parse_args()
    if (args.full or args.base) and not (args.trace_run / "config.json").is_file():
        parser.error(f"--trace-run {args.trace_run} is not a run or released model directory")
    if args.base is not None and not (args.base / "config.json").is_file():
        parser.error(f"--base {args.base} is not a run directory")
    if args.full and args.base is not None:
        parser.error("--full pretrains a new base; --base scores an existing one: give one")
    if args.distribution is not None:
        from oscar.tasks.pretrain import PRETRAIN_DISTRIBUTIONS

        if not args.full or args.distribution not in PRETRAIN_DISTRIBUTIONS:
            parser.error(f"--distribution goes with --full, one of {list(PRETRAIN_DISTRIBUTIONS)}")
    dynamics = quick_pretrain_dynamics()
    for item in args.dynamics:
        name, _, value = item.partition("=")
        fields = {f.name: f for f in dataclasses.fields(dynamics)}
        if not args.full or name not in fields:
            parser.error(f"--dynamics {item}: goes with --full, a field of {sorted(fields)}")
        dynamics = dataclasses.replace(dynamics, **{name: json.loads(value)})
    torch.set_num_threads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="pretrain_quality_"))
    keys: dict[str, float] = {}
    if not args.no_demo:
        keys |= demo_pretraining(args.quick, out)
    base = args.base
    if args.full:
        overrides: dict[str, Any] = {"dynamics": dynamics}
        if args.distribution is not None:
            overrides["distribution"] = args.distribution
        if args.iterations is not None:
            overrides["iterations"] = args.iterations
        load = os.getloadavg()[0]
        start = time.time()
        base = Path(
            train(run_config("quick", PRETRAIN_TASK, run_dir=str(out / "full"), **overrides))
        )
        keys["pretrain_minutes"] = (time.time() - start) / 60
        print(
            f"full quick pretraining: {keys['pretrain_minutes']:.1f} min, load average "
            f"{load:.2f} -> {os.getloadavg()[0]:.2f}"
        )
    if base is not None:
        arm, model = pretraining_arm(), load_base(base)
        scores = {name: score_states(model, arm, q) for name, q in state_sets().items()}
        print_scores(base, scores)
        keys |= headline(scores)
        keys |= {f"expert_{n}_H_rel_err": scores[n]["H_rel_err"] for n in EXPERTS}
        trace = base_error_on_trace_states(base, args.trace_run)
        print(
            f"base {base} on {trace['states']} states of {args.trace_run}: H rel err "
            f"{trace['H_rel_err']:.3f}, gravity err {trace['gravity_err_nm']:.2f} N m"
        )
        keys["base_H_rel_err_on_trace_states"] = trace["H_rel_err"]
    for key, value in keys.items():
        print(f"{key} = {value:.3f}")


def demo_pretraining(quick_run: bool, out: Path) -> dict[str, float]:
    """The demo's pretraining, its curve printed; its key figures."""
    quick = QuickConfig()
    if quick_run:
        quick = dataclasses.replace(quick, pretrain_iterations=quick.pretrain_iterations // 4)
    load = os.getloadavg()[0]
    start = time.time()
    run = train(pretrain_run_config(quick, out / "demo_pretrain"))
    minutes = (time.time() - start) / 60
    records = json.loads((Path(run) / "metrics.json").read_text())
    n = len(records)
    print(
        f"demo pretraining: {quick.num_envs} envs x {n} iterations, {minutes:.1f} min, load "
        f"average {load:.2f} -> {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'iteration':>9} {'H rel err':>10} {'gravity err N m':>16} {'masked':>7}  (mean of "
        f"the 5 iterations up to it)"
    )
    for it in [c for c in CHECKPOINTS if c <= n] + ([n] if n not in CHECKPOINTS else []):
        print(
            f"{it:>9} {window_mean(records, 'model/H_rel_err', it - 5, it):>10.3f} "
            f"{window_mean(records, 'model/gravity_err_nm', it - 5, it):>16.2f} "
            f"{window_mean(records, 'dynamics/masked', it - 5, it):>7.3f}"
        )
    return {
        "pretrain_H_rel_err_final": window_mean(records, "model/H_rel_err", n - 5, n),
        "pretrain_gravity_err_nm_final": window_mean(records, "model/gravity_err_nm", n - 5, n),
        "pretrain_masked_fraction_first_10": window_mean(records, "dynamics/masked", 0, 10),
        "demo_pretrain_minutes": minutes,
    }


if __name__ == "__main__":
    main()
