"""Where the time of one training iteration goes, against bare stepping of the arm alone.

Training runs of the quick preset at the same env count (256 by default): trace with OSC and
with OSCAR (its base untrained unless `--pretrained` names a pretraining run), push and pour
with OSC, and trace with OSC again with its update on every CPU (`trace osc*`,
`TrainConfig.update_threads` 0; the others update on the preset's one torch thread), each with a
run directory (TensorBoard, `metrics.json`, checkpoints) as `oscar train` writes it. One
iteration of each in turn, `rounds` times after a
warm-up each, so that load from other processes on this shared machine falls on all of them
alike, and between them a window of bare `Batch.step` of the arm-only scene (the pretraining
task's: the Panda on its stand, no payload, MuJoCo's default joint parameters, held at rest by
gravity compensation and a weak PD as in `benchmarks/sim_throughput.py`) at the same env count
and thread count. The columns split an iteration (medians over the rounds, seconds):

- physics: the `Batch.step` calls inside the env steps;
- env + ctrl: the rest of `TaskEnv.step` (controller, observations, rewards, resets);
- policy: the rest of the rollout (the actor and critic on the observations, the rollout
  storage, rsl_rl's episode bookkeeping);
- ppo: the returns and PPO's update, less the dynamics steps inside it;
- dynamics: OSCAR's dynamics-learner steps (one per PPO minibatch);
- log: rsl_rl's logging (TensorBoard, the console block, `metrics.json`);
- ckpt: one checkpoint's save divided by the save interval (rsl_rl saves every
  `save_interval` iterations);
- other: the iteration's time not in the columns above.

A second table gives each column's share of its run's iteration (percent), so the next
bottleneck is visible.

The time `learn` spends once per call (starting and closing the TensorBoard writer, the final
checkpoint) is left out: a run calls it once. Env steps/s is the iteration's samples over the
iteration's time. The ratio to the arm is the share of the bare arm's throughput the whole
training iteration reaches. OSCAR against OSC: the iteration's ratio, the env + ctrl column's
ratio (the learned model's H, c, g and the encoder's latent, once per step, against the true
model's), and the dynamics column against OSC's ppo column (the learner's steps, on their own
thread, against PPO's whole update); the Coriolis error is `benchmarks/learner_step.py`'s (the
Jacobian-vector-product path against the full dH/dq, float32).

Scene speedups: bare `Batch.step` of a task's scene as built now (its config's defaults)
against its legacy construction (`legacy_scene`, the scene before the cheaper pieces), the two
envs built with the same seed (the same per-env parameters), both fed the same states and
controls: those recorded from the legacy env under random OSC commands, written into each
batch before its step, alternating in chunks of 10 steps; the speedup is the median of the
chunks' time ratios.

    python benchmarks/train_throughput.py [--quick] [--envs 256] [--pretrained RUN]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from learner_step import coriolis_errors
from mujoco.batch import Batch

from oscar.rl.config import TrainConfig, preset
from oscar.rl.runner import OscarRunner, build_run
from oscar.robot.panda import DEFAULT_QPOS, PandaConfig
from oscar.sim.mujoco_cpu import PERSISTENT_MAX_ENVS
from oscar.tasks import EnvConfig, make_env, task_config
from oscar.tasks.pour.config import legacy_scene as pour_legacy_scene
from oscar.tasks.pretrain import pretrain_config
from oscar.tasks.trace.config import legacy_scene as trace_legacy_scene
from oscar.tasks.trace.scene import build_trace_scene

SUBSTEPS = 4
KP, KD = 2.0, 0.2  # N m/rad, N m s/rad: the arm's weak PD about its pose (sim_throughput's)
_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
COLUMNS = ("physics", "env", "policy", "ppo", "dynamics", "log", "ckpt", "other")
RUNS: dict[str, tuple[str, str, dict[str, Any]]] = {  # name: task, controller, overrides
    "trace osc": ("trace", "osc", {}),
    "trace oscar": ("trace", "oscar", {}),
    "push osc": ("push", "osc", {}),
    "pour osc": ("pour", "osc", {}),
    "trace osc*": ("trace", "osc", {"update_threads": 0}),
    "trace oscar2": ("trace", "oscar", {"dynamics_shards": 2}),
}
"""The timed runs; * marks the update on every CPU (`TrainConfig.update_threads` 0), 2 the
dynamics steps in 2 shards (`DynamicsTrainConfig.shards`)."""
LEGACY = {"trace": trace_legacy_scene, "pour": pour_legacy_scene}


def _timed(obj: Any, name: str, acc: dict[str, float], key: str) -> None:
    """Replace `obj.name` by a wrapper that adds its wall time to `acc[key]`."""
    fn = getattr(obj, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[key] += time.perf_counter() - start

    setattr(obj, name, timed)


class TimedRun:
    """A training run whose parts are timed (the module docstring's columns)."""

    def __init__(self, cfg: TrainConfig, log_dir: Path):
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the models
            self.runner: OscarRunner = build_run(cfg).runner(cfg, log_dir=str(log_dir))
        self.acc: dict[str, float] = defaultdict(float)
        runner, env, alg = self.runner, self.runner.env, self.runner.alg
        _timed(env.backend._batch, "step", self.acc, "physics")
        _timed(env, "step", self.acc, "env_step")
        _timed(alg, "compute_returns", self.acc, "returns")
        _timed(alg, "update", self.acc, "update")
        _timed(alg, "dynamics_step", self.acc, "dynamics")
        _timed(runner.logger, "log", self.acc, "log")
        _timed(runner.logger, "init_logging_writer", self.acc, "per_call")
        _timed(runner.logger, "stop_logging_writer", self.acc, "per_call")
        _timed(runner, "save", self.acc, "save")
        self.saves: list[float] = []
        self.records: list[dict[str, float]] = []
        self.started = False

    def iteration(self) -> dict[str, float]:
        """One training iteration (`learn(1)`); its columns in seconds."""
        self.acc.clear()
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl's console block
            self.runner.learn(1, init_at_random_ep_len=not self.started)
        wall = time.perf_counter() - start
        self.started = True
        a, record = self.acc, self.runner.records[-1]
        self.saves.append(a["save"])
        ckpt = statistics.median(self.saves) / self.cfg.ppo.save_interval
        row = {
            "physics": a["physics"],
            "env": a["env_step"] - a["physics"],
            "policy": record["collect_s"] - a["env_step"],
            "ppo": a["returns"] + a["update"] - a["dynamics"],
            "dynamics": a["dynamics"],
            "log": a["log"],
            "ckpt": ckpt,
        }
        row["iteration"] = wall - a["per_call"] - a["save"] + ckpt
        row["other"] = row["iteration"] - sum(row[k] for k in COLUMNS if k != "other")
        return row


class ArmBare:
    """Bare `Batch.step` of the arm-only scene, as the CPU backend builds its batch."""

    def __init__(self, num_envs: int):
        spec = build_trace_scene(pretrain_config(), PandaConfig()).spec
        model = spec.compile()
        self.num_envs = num_envs
        self.batch = Batch(model, num_envs, 0, persistent=num_envs <= PERSISTENT_MAX_ENVS)
        self.home = DEFAULT_QPOS["pretrain"]
        self.batch.bind("qpos")[:, :7] = self.home
        self.batch.bind("qfrc_bias")  # bound before the first call, so it is filled from it on
        self.batch.forward(stage=_VEL)

    def window(self, steps: int) -> float:
        """Policy steps per second over `steps` policy steps of every env."""
        b = self.batch
        ctrl, bias = b.bind("ctrl"), b.bind("qfrc_bias")
        qpos, qvel = b.bind("qpos"), b.bind("qvel")
        start = time.perf_counter()
        for _ in range(steps):
            ctrl[:] = bias[:, :7] + KP * (self.home - qpos[:, :7]) - KD * qvel[:, :7]
            b.step(nstep=SUBSTEPS, stage=_VEL)
        elapsed = time.perf_counter() - start
        drift = np.abs(qpos[:, :7] - self.home).max()
        if drift > 1e-3:
            raise RuntimeError(f"the bare arm drifted {drift:.3g} rad: not at rest")
        return self.num_envs * steps / elapsed


def scene_speedup(task: str, num_envs: int, steps: int, rounds: int) -> dict[str, float]:
    """Bare stepping of `task`'s scene as built now against its legacy construction, on the
    states and controls recorded from the legacy env (module docstring)."""
    new_cfg = task_config(task, "train")
    old_cfg = LEGACY[task](task_config(task, "train"))

    def env(cfg: Any) -> Any:
        return make_env(
            task,
            "train",
            EnvConfig(num_envs=num_envs, controller="osc", seed=0),
            dynamics="oracle",
            task_cfg=cfg,
        )

    old, new = env(old_cfg), env(new_cfg)
    batches = {"legacy": old.backend._batch, "new": new.backend._batch}
    for batch in batches.values():
        if batch.bind("qpos").shape != batches["legacy"].bind("qpos").shape:
            raise RuntimeError(f"the {task} scenes differ in their joints: cannot replay states")
    recorded: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    b = batches["legacy"]
    step = b.step

    def recording_step(*args: Any, **kwargs: Any) -> None:
        recorded.append((b.bind("qpos").copy(), b.bind("qvel").copy(), b.bind("ctrl").copy()))
        step(*args, **kwargs)

    b.step = recording_step
    generator = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        for _ in range(steps):
            old.step(2 * torch.rand(num_envs, old.num_actions, generator=generator) - 1)
    b.step = step

    seconds: dict[str, list[float]] = {name: [] for name in batches}
    contacts = dict.fromkeys(batches, 0)
    for _ in range(rounds):
        for chunk in range(0, len(recorded), 10):
            for name, batch in batches.items():
                qpos, qvel, ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
                ncon = batch.bind("ncon")
                elapsed = 0.0
                for qp, qv, c in recorded[chunk : chunk + 10]:
                    qpos[:], qvel[:], ctrl[:] = qp, qv, c
                    batch.forward(stage=_VEL)
                    start = time.perf_counter()
                    batch.step(nstep=SUBSTEPS, stage=_VEL)
                    elapsed += time.perf_counter() - start
                    contacts[name] += int(ncon.sum())
                seconds[name].append(elapsed)
    samples = num_envs * len(recorded) * rounds
    out = {f"{name}_steps_per_s": samples / sum(s) for name, s in seconds.items()}
    out.update({f"{name}_contacts": contacts[name] / samples for name in batches})
    # the median of the chunks' ratios: a burst of load from elsewhere skews one chunk, not all
    ratios = [old_s / new_s for old_s, new_s in zip(seconds["legacy"], seconds["new"], strict=True)]
    out["speedup"] = statistics.median(ratios)
    return out


def _load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 timed rounds instead of 7")
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument(
        "--pretrained", default=None, help="an `oscar pretrain` run for oscar's base"
    )
    args = parser.parse_args()
    n, rounds = args.envs, 3 if args.quick else 7
    load_before = _load()

    speedups = {
        task: scene_speedup(task, n, 30 if args.quick else 100, 2 if args.quick else 4)
        for task in LEGACY
    }

    with tempfile.TemporaryDirectory() as tmp:
        runs: dict[str, TimedRun] = {}
        for name, (task, controller, overrides) in RUNS.items():
            if controller == "oscar":
                overrides = {**overrides, "pretrained": args.pretrained}
            shards = overrides.pop("dynamics_shards", None)
            cfg = preset("quick", task=task, controller=controller, num_envs=n, seed=1, **overrides)
            if shards is not None:
                cfg.dynamics.shards = shards
            if cfg.torch_threads:
                torch.set_num_threads(cfg.torch_threads)  # as `oscar.rl.runner.train` does
            runs[name] = TimedRun(cfg, Path(tmp) / name.replace(" ", "_"))
        arm = ArmBare(n)
        arm_steps = max(20, 50_000 // n)
        for run in runs.values():  # warm-up
            run.iteration()
        arm.window(arm_steps)
        rows: dict[str, list[dict[str, float]]] = {name: [] for name in runs}
        arm_rates: list[float] = []
        for _ in range(rounds):
            for name, run in runs.items():
                rows[name].append(run.iteration())
                arm_rates.append(arm.window(arm_steps))
    load_after = _load()

    samples = {name: run.cfg.ppo.num_steps_per_env * n for name, run in runs.items()}
    med = {
        name: {k: statistics.median(r[k] for r in recs) for k in (*COLUMNS, "iteration")}
        for name, recs in rows.items()
    }
    arm_rate = statistics.median(arm_rates)
    print(
        f"quick preset, {n} envs, medians of {rounds} interleaved iterations, torch threads"
        f" {torch.get_num_threads()}, CPUs {os.cpu_count()}; {load_before} (start),"
        f" {load_after} (end)"
    )
    head = "".join(f"{c:>9}" for c in (*COLUMNS, "iter s"))
    print(f"{'run':>12}{head}{'steps/s':>10}{'vs arm':>8}")
    for name, m in med.items():
        rate = samples[name] / m["iteration"]
        cells = "".join(f"{m[c]:>9.3f}" for c in (*COLUMNS, "iteration"))
        print(f"{name:>12}{cells}{rate:>10,.0f}{rate / arm_rate:>8.3f}")
    print(f"{'arm bare':>12}{'':>{9 * (len(COLUMNS) + 1)}}{arm_rate:>10,.0f}{1.0:>8.3f}")
    print("share of the iteration, percent:")
    print(f"{'run':>12}" + "".join(f"{c:>9}" for c in COLUMNS))
    for name, m in med.items():
        print(f"{name:>12}" + "".join(f"{100 * m[c] / m['iteration']:>9.1f}" for c in COLUMNS))
    print(f"scene stepping, {n} envs, the same states and controls:")
    print(f"{'task':>12}{'legacy/s':>10}{'new/s':>10}{'speedup':>9}{'contacts old/new':>18}")
    for task, s in speedups.items():
        print(
            f"{task:>12}{s['legacy_steps_per_s']:>10,.0f}{s['new_steps_per_s']:>10,.0f}"
            f"{s['speedup']:>9.2f}{s['legacy_contacts']:>10.2f} / {s['new_contacts']:.2f}"
        )

    def rate(name: str) -> float:
        return samples[name] / med[name]["iteration"]

    headlines: dict[str, float] = {
        f"trace_osc_train_steps_per_s_{n}": rate("trace osc"),
        f"arm_bare_steps_per_s_{n}": arm_rate,
        "trace_osc_train_vs_arm_bare": rate("trace osc") / arm_rate,
        "trace_oscar_vs_osc_iteration_ratio": med["trace oscar"]["iteration"]
        / med["trace osc"]["iteration"],
        "oscar_env_ctrl_vs_osc_env_ctrl": med["trace oscar"]["env"] / med["trace osc"]["env"],
        "oscar_dynamics_vs_ppo_update": med["trace oscar"]["dynamics"] / med["trace osc"]["ppo"],
        "coriolis_jvp_max_rel_err": coriolis_errors()["tangent"],
        "oscar_2_shards_vs_oscar_iteration_ratio": med["trace oscar2"]["iteration"]
        / med["trace oscar"]["iteration"],
        "push_osc_train_vs_arm_bare": rate("push osc") / arm_rate,
        "pour_osc_train_vs_arm_bare": rate("pour osc") / arm_rate,
        "trace_scene_speedup": speedups["trace"]["speedup"],
        "pour_scene_speedup": speedups["pour"]["speedup"],
    }
    for key, value in headlines.items():
        if "steps_per_s" in key:
            print(f"{key} = {value:.0f}")
        else:
            print(f"{key} = {value:.3g}" if "err" in key else f"{key} = {value:.3f}")


if __name__ == "__main__":
    main()
