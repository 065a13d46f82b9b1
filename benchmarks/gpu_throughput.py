"""MuJoCo Warp backend: env steps per second of the trace env on a GPU, one `paper`-preset
training iteration, and how far the Warp views are from the CPU backend's.

Everything runs through the training path: the `paper` preset's trace run with
`backend="warp"` and the device, built by `oscar.rl.runner.build_run` (the env, its controller,
and for OSCAR the learned model, all on the device) as `oscar train --preset paper --backend
warp` builds it.

GPU figures (CUDA only): policy steps/s of that env (`TaskEnv.step`: controller, observations,
rewards, resets, randomization) driven by random commands made on the device, with OSC (MuJoCo
Warp's own model) and with OSCAR (its learned model, untrained), at 1024, 4096 and 8192 envs;
and the time of one training iteration of the `paper` preset (OSCAR, 2048 envs: rollout, PPO
and dynamics updates), after one warm-up iteration.

Views (every device): the bare Panda at random float32 states, identical in both backends;
per view (J, M, gravity, bias, ee pose and twist), max over envs of max|warp - cpu| / max|cpu|.
On Warp's CPU device at 8 envs always, on the GPU at 1024 envs where there is one. Without CUDA
the script prints the CPU-device figures (the views, and the trace env's steps/s at 8 envs on
Warp's CPU device, which checks the path), says that the GPU figures need CUDA, and exits 0.

    python benchmarks/gpu_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np
import torch

from oscar.rl.config import TrainConfig, preset
from oscar.rl.runner import build_run
from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER, build_panda
from oscar.sim import cuda_available, make_backend

VIEWS = ("jacobian", "mass_matrix", "gravity", "bias", "ee_pos", "ee_quat", "ee_vel")
HOME = DEFAULT_QPOS["trace"]


def views_rel_err(device: str, n: int, seed: int = 0) -> dict[str, float]:
    """Per view, max over envs of max|warp - cpu| / max|cpu| on identical random states."""
    spec = build_panda()
    warp = make_backend("warp", spec, n, device=device, home_qpos=HOME)
    cpu = make_backend("cpu", spec, n, home_qpos=HOME)
    rng = np.random.default_rng(seed)
    q = np.clip(HOME + rng.uniform(-1, 1, (n, 7)), JOINT_LOWER, JOINT_UPPER)
    qd = rng.normal(scale=0.5, size=(n, 7))
    q, qd = (torch.from_numpy(x.astype(np.float32).astype(np.float64)) for x in (q, qd))
    for be in (warp, cpu):
        be.reset(torch.arange(n), q, qd)
    errors = {}
    for name in VIEWS:
        a = getattr(warp, name).cpu().flatten(1)
        b = getattr(cpu, name).flatten(1)
        errors[name] = ((a - b).abs().amax(1) / b.abs().amax(1)).max().item()
    return errors


def synchronize() -> None:
    if torch.cuda.is_available():
        torch.cuda.synchronize()


def warp_config(controller: str, n: int, device: str, **overrides) -> TrainConfig:
    """The `paper` preset's trace run of `controller` at n envs on the warp backend."""
    return preset(
        "paper",
        task="trace",
        controller=controller,
        num_envs=n,
        backend="warp",
        device=device,
        **overrides,
    )


def env_steps_per_s(controller: str, n: int, steps: int, device: str = "cuda") -> float:
    """Policy steps/s of the trace env of a training run (`build_run`: the env, and for oscar its
    learned model, on the run's device), driven by random commands made on the device."""
    env = build_run(warp_config(controller, n, device)).env
    actions = 2 * torch.rand(steps + 3, n, env.num_actions, device=env.device) - 1
    with torch.inference_mode():
        for k in range(3):  # graph capture, warm-up
            env.step(actions[k])
        synchronize()
        start = time.perf_counter()
        for k in range(steps):
            env.step(actions[3 + k])
        synchronize()
    return n * steps / (time.perf_counter() - start)


def paper_iteration_s(device: str = "cuda") -> float:
    """Seconds of one `paper`-preset training iteration (OSCAR, trace, 2048 envs) on the warp
    backend: rsl_rl's `learn` of the run's runner, after one warm-up iteration."""
    cfg = warp_config("oscar", preset("paper").num_envs, device)
    runner = build_run(cfg).runner(cfg, log_dir=None)
    runner.learn(1)  # warm-up: graph capture, allocations
    synchronize()
    start = time.perf_counter()
    runner.learn(1)
    synchronize()
    return time.perf_counter() - start


def attempt(what: str, measure: Callable[[], float], failures: list[str]) -> float:
    """The measurement, or NaN with the reason printed (a GPU figure that could not be taken)."""
    try:
        return measure()
    except Exception as err:  # reported, and the script then exits non-zero
        failures.append(f"{what}: {type(err).__name__}: {err}")
        return math.nan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer timed steps")
    args = parser.parse_args()
    try:
        import oscar.sim.mujoco_warp  # noqa: F401  (Warp, quiet: the backend sets its log level)
    except ImportError:
        print("the warp backend is not installed: pip install 'oscar-mujoco[gpu]'")
        print("warp_vs_cpu_views_max_rel_err = nan")
        return
    cuda = cuda_available()

    errors = {"cpu": views_rel_err("cpu", 8)}
    if cuda:
        errors["cuda"] = views_rel_err("cuda", 1024)
    print(f"{'device':>6} " + " ".join(f"{name:>11}" for name in VIEWS))
    for device, errs in errors.items():
        print(f"{device:>6} " + " ".join(f"{errs[name]:>11.2e}" for name in VIEWS))
    worst = max(max(errs.values()) for errs in errors.values())

    failures: list[str] = []
    rows = {}
    iteration = math.nan
    if cuda:
        steps = 20 if args.quick else 100
        for controller in ("osc", "oscar"):
            for n in (1024, 4096, 8192):
                rows[controller, n] = attempt(
                    f"{controller} at {n} envs",
                    lambda c=controller, n=n: env_steps_per_s(c, n, steps),
                    failures,
                )
        iteration = attempt("paper iteration", paper_iteration_s, failures)
        print(f"\ntrace env on {torch.cuda.get_device_name()}, {steps} timed policy steps")
        print(f"{'controller':>10} {'envs':>6} {'env steps/s':>12}")
        for (controller, n), sps in rows.items():
            print(f"{controller:>10} {n:>6} {sps:>12,.0f}")
        print(f"paper-preset iteration (oscar, 2048 envs): {iteration:.2f} s")
        for failure in failures:
            print(f"not measured: {failure}")
    else:
        print("\ntrace env on Warp's CPU device, 5 timed policy steps")
        print(f"{'controller':>10} {'envs':>6} {'env steps/s':>12}")
        for controller in ("osc", "oscar"):
            sps = attempt(
                f"{controller} on the CPU device",
                lambda c=controller: env_steps_per_s(c, 8, 5, "cpu"),
                failures,
            )
            print(f"{controller:>10} {8:>6} {sps:>12,.1f}")
        for failure in failures:
            print(f"failed: {failure}")
        print("no CUDA device: the GPU figures (env steps/s, paper iteration) need CUDA")
    print(f"warp_trace_osc_env_steps_per_s_4096 = {rows.get(('osc', 4096), math.nan):.0f}")
    print(f"warp_trace_oscar_env_steps_per_s_4096 = {rows.get(('oscar', 4096), math.nan):.0f}")
    print(f"warp_paper_iteration_s = {iteration:.3f}")
    print(f"warp_vs_cpu_views_max_rel_err = {worst:.2e}")
    if failures:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
