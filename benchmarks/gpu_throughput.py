"""MuJoCo Warp backend: env steps per second of the trace env on a GPU, one `paper`-preset
training iteration, and how far the Warp views are from the CPU backend's.

GPU figures (CUDA only): policy steps/s of the trace env (`TaskEnv.step`: controller,
observations, rewards, resets, randomization) driven by random commands, with OSC (MuJoCo
Warp's own model) and with OSCAR (its learned model, untrained), at 1024, 4096 and 8192 envs;
and the time of one training iteration of the `paper` preset (OSCAR, 2048 envs) on the warp
backend, after one warm-up iteration.

Views (every device): the bare Panda at random float32 states, identical in both backends;
per view (J, M, gravity, bias, ee pose and twist), max over envs of max|warp - cpu| / max|cpu|.
On Warp's CPU device at 8 envs always, on the GPU at 1024 envs where there is one. Without CUDA
the script prints the CPU-device figure, says that the GPU figures need CUDA, and exits 0.

    python benchmarks/gpu_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np
import torch

from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER, build_panda
from oscar.sim import make_backend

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


def env_steps_per_s(controller: str, n: int, steps: int) -> float:
    """Policy steps/s of the trace env on the warp backend (random commands)."""
    from oscar.rl.config import preset
    from oscar.rl.phases import build_dynamics
    from oscar.tasks import EnvConfig, make_env

    if controller == "oscar":
        model, _ = build_dynamics(preset("paper", task="trace", controller="oscar"))
        dynamics = model.to("cuda")
    else:
        dynamics = "oracle"
    env = make_env(
        "trace", "train", EnvConfig(num_envs=n, controller=controller, backend="warp"), dynamics
    )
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


def paper_iteration_s() -> float:
    """Seconds of one `paper`-preset training iteration (OSCAR, trace) on the warp backend."""
    from oscar.rl.config import preset
    from oscar.rl.runner import build_run

    cfg = preset("paper", task="trace", controller="oscar")
    if not any(f.name == "backend" for f in dataclasses.fields(cfg)):
        raise RuntimeError("the training config has no backend field yet (--backend)")
    cfg = dataclasses.replace(cfg, backend="warp")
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
        from oscar.sim.mujoco_warp import wp  # Warp, quiet (the backend sets its log level)
    except ImportError:
        print("the warp backend is not installed: pip install 'oscar-mujoco[gpu]'")
        print("warp_vs_cpu_views_max_rel_err = nan")
        return
    cuda = wp.is_cuda_available() and torch.cuda.is_available()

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
        print("\nno CUDA device: the GPU figures (env steps/s, paper iteration) need CUDA")
    print(f"warp_trace_osc_env_steps_per_s_4096 = {rows.get(('osc', 4096), math.nan):.0f}")
    print(f"warp_trace_oscar_env_steps_per_s_4096 = {rows.get(('oscar', 4096), math.nan):.0f}")
    print(f"warp_paper_iteration_s = {iteration:.3f}")
    print(f"warp_vs_cpu_views_max_rel_err = {worst:.2e}")
    if failures:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
