"""Train path tracing with OSC through Gymnasium and skrl's PPO, then evaluate the policy.

    pip install -e '.[skrl]'     # Gymnasium and skrl; torch stays the one installed
    python examples/train_skrl_trace.py                     # 128 envs, 60 iterations, on the CPU
    python examples/train_skrl_trace.py --num-envs 256 --iterations 250  # the released runs' budget
    python examples/train_skrl_trace.py --backend warp --device cuda --num-envs 2048

It builds `gymnasium.make_vec("oscar/Trace-v0", controller="osc", ...)`
(`oscar.integrations.gymnasium`), trains skrl's PPO on it for `iterations` rollouts of
`rollouts` steps per env, then runs the policy's mean action for one episode per env on fresh
episodes (`reset(seed=seed + 1)`) and prints their tracking error and return. The default
budget (245,760 env steps) is where `oscar train --recipe original`'s OSC runs on trace start
to track, far from converged; the released runs' is 256 envs x 250 iterations. skrl writes its
TensorBoard events and final checkpoint under `--out` (with the env's reward terms, logged from
`info["log"]`).

Why skrl: it is torch-native, like the project (the env's tensors reach the networks without a
copy, on the CPU or the GPU), and its base install asks for no torch (torch is its `torch`
extra), so it leaves the installed build alone. Stable-Baselines3 takes NumPy arrays through a
VecEnv of its own made of single envs, a poor fit for one batched torch env.

Why skrl's Isaac Lab wrapper (`wrap_env(env, wrapper="isaaclab-single-agent")`) and no adapter of
our own: it takes exactly this env's contract, a torch Gymnasium vector env with the observation
groups `policy` (the actor's input) and `critic` (skrl's "states", the critic's privileged
input), resetting finished envs inside `step`. skrl's Gymnasium wrapper would instead turn the
actions into NumPy and flatten the two groups into one observation, handing the critic's
privileged terms to the policy. The wrapper imports nothing from Isaac Lab.

PPO's settings are `oscar.rl.config.PPOConfig`'s defaults, the original's, those of `oscar train
--recipe original` and of the released runs (rollout, epochs, minibatches, KL-adaptive learning
rate, discount, GAE, clip, ELU actor and critic MLPs, running normalization of both inputs), in
skrl's terms; `oscar train`'s quick preset trains on the `cpu` recipe instead. skrl's PPO is not rsl_rl's, and two
choices differ by necessity: a time-out ends the return there and is bootstrapped with the
value of the observation the env returns, the next episode's first (`time_limit_bootstrap`; the
env has no final observation, see `TaskVectorEnv`), where rsl_rl uses the value of the step's
own; and OSC reads MuJoCo's model, so there is no dynamics learner to train beside PPO (OSCAR's
is `oscar train --controller oscar`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import gymnasium
import torch
import tyro
from skrl.agents.torch.ppo import PPO, PPO_CFG
from skrl.envs.wrappers.torch import wrap_env
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.resources.preprocessors.torch import RunningStandardScaler
from skrl.resources.schedulers.torch import KLAdaptiveLR
from skrl.trainers.torch import SequentialTrainer
from skrl.utils import set_seed
from torch import nn

import oscar.integrations.gymnasium  # noqa: F401  (registers oscar/Trace-v0)
from oscar.rl.config import PPOConfig


@dataclass
class Options:
    """What to train, and how long."""

    num_envs: int = 128
    """Parallel envs N."""
    iterations: int = 60
    """PPO iterations: rollouts of `rollouts` steps per env, each followed by an update."""
    rollouts: int = PPOConfig.num_steps_per_env
    """Steps per env per iteration."""
    controller: str = "osc"
    """Controller (`oscar.controllers.controller_names()`; oscar needs a learned model)."""
    distribution: str = "train"
    """Trace distribution trained on; the evaluation uses the same."""
    seed: int = 0
    """Seed of the env, the networks and PPO; the evaluation's episodes are drawn from seed + 1."""
    backend: str = "cpu"
    """Simulator backend: cpu or warp."""
    device: str | None = None
    """The env's device, which the networks share (None: the backend's default)."""
    nthread: int = 0
    """Physics threads of the cpu backend, 0 for all CPUs."""
    out: str = "outputs/skrl_trace"
    """skrl's experiment directory: TensorBoard events and the final checkpoint."""


class Policy(GaussianMixin, Model):
    """Gaussian actor on the `policy` observations: an ELU MLP for the mean, a learned log std
    per action dimension (state-independent, as rsl_rl's)."""

    def __init__(self, env: Any, hidden: tuple[int, ...], init_std: float):
        Model.__init__(
            self,
            observation_space=env.observation_space,
            action_space=env.action_space,
            device=env.device,
        )
        GaussianMixin.__init__(self, clip_actions=False, clip_log_std=True, reduction="sum")
        self.net = mlp(self.num_observations, hidden, self.num_actions)
        self.log_std = nn.Parameter(torch.full((self.num_actions,), math.log(init_std)))

    def compute(self, inputs: dict[str, Any], role: str = "") -> tuple[torch.Tensor, dict]:
        return self.net(inputs["observations"]), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    """Critic on the `critic` observations (skrl's "states": the policy's plus the randomized
    parameters)."""

    def __init__(self, env: Any, hidden: tuple[int, ...]):
        Model.__init__(
            self,
            observation_space=env.observation_space,
            state_space=env.state_space,
            action_space=env.action_space,
            device=env.device,
        )
        DeterministicMixin.__init__(self, clip_actions=False)
        self.net = mlp(self.num_states, hidden, 1)

    def compute(self, inputs: dict[str, Any], role: str = "") -> tuple[torch.Tensor, dict]:
        return self.net(inputs["states"]), {}


def mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> nn.Sequential:
    """An MLP with ELU between its layers."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(inputs, width), nn.ELU()]
        inputs = width
    return nn.Sequential(*layers, nn.Linear(inputs, outputs))


def build(opts: Options) -> tuple[Any, PPO, SequentialTrainer]:
    """The Gymnasium vector env, skrl's PPO agent on it, and the trainer of `opts.iterations`.

    Returns:
      (env, agent, trainer): env is the `oscar.integrations.gymnasium.TaskVectorEnv`, the
      trainer steps it through skrl's wrapper.
    """
    set_seed(opts.seed)  # torch's and skrl's seeds; skrl's wrapper resets the env with it
    env = gymnasium.make_vec(
        "oscar/Trace-v0",
        num_envs=opts.num_envs,
        distribution=opts.distribution,
        controller=opts.controller,
        seed=opts.seed,
        backend=opts.backend,
        device=opts.device,
        nthread=opts.nthread,
    )
    wrapped = wrap_env(env, wrapper="isaaclab-single-agent", verbose=False)
    p = PPOConfig()
    models = {
        "policy": Policy(wrapped, p.actor_hidden_dims, p.init_std),
        "value": Value(wrapped, p.critic_hidden_dims),
    }
    timesteps = opts.iterations * opts.rollouts
    cfg = PPO_CFG(
        rollouts=opts.rollouts,
        learning_epochs=p.num_learning_epochs,
        mini_batches=p.num_mini_batches,
        discount_factor=p.gamma,
        gae_lambda=p.lam,
        learning_rate=p.learning_rate,
        learning_rate_scheduler=KLAdaptiveLR,
        learning_rate_scheduler_kwargs={"kl_threshold": p.desired_kl},
        observation_preprocessor=RunningStandardScaler,
        observation_preprocessor_kwargs={"size": wrapped.observation_space, "device": env.device},
        state_preprocessor=RunningStandardScaler,
        state_preprocessor_kwargs={"size": wrapped.state_space, "device": env.device},
        grad_norm_clip=p.max_grad_norm,
        ratio_clip=p.clip_param,
        value_clip=p.clip_param if p.use_clipped_value_loss else 0.0,
        entropy_loss_scale=p.entropy_coef,
        value_loss_scale=p.value_loss_coef,
        time_limit_bootstrap=True,
    )
    cfg.experiment.directory = opts.out
    cfg.experiment.experiment_name = f"trace_{opts.controller}_seed{opts.seed}"
    cfg.experiment.write_interval = opts.rollouts  # once per iteration
    cfg.experiment.checkpoint_interval = timesteps  # the final policy
    agent = PPO(
        models=models,
        memory=RandomMemory(memory_size=opts.rollouts, num_envs=env.num_envs, device=env.device),
        observation_space=wrapped.observation_space,
        state_space=wrapped.state_space,
        action_space=wrapped.action_space,
        device=env.device,
        cfg=cfg,
    )
    trainer = SequentialTrainer(
        env=wrapped,
        agents=agent,
        cfg={
            "timesteps": timesteps,
            "headless": True,
            "disable_progressbar": None,  # a progress bar on a terminal only
            "environment_info": "log",  # the env's info["log"] scalars to TensorBoard
            "close_environment_at_exit": False,
        },
    )
    return env, agent, trainer


def evaluate(env: Any, agent: PPO, seed: int) -> dict[str, torch.Tensor]:
    """One episode per env with the policy's mean action, from `env.reset(seed=seed)`.

    Returns:
      Each env's first episode: `episode_return`, `episode_length` and the task's metrics
      (`tracking_error_mm`, ...), (N,) each, from the steps' `info["final_info"]`.
    """
    agent.enable_training_mode(False, apply_to_models=True)
    obs, _ = env.reset(seed=seed)
    finished = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
    results: dict[str, torch.Tensor] = {}
    with torch.no_grad():
        while not finished.all():
            _, outputs = agent.act(obs["policy"], obs["critic"], timestep=0, timesteps=0)
            obs, _, _, _, info = env.step(outputs["mean_actions"])
            if "final_info" in info:
                first = info["_final_info"] & ~finished
                for key, value in info["final_info"].items():
                    if not key.startswith("_"):
                        results.setdefault(key, torch.zeros_like(value))[first] = value[first]
                finished |= info["_final_info"]
    return results


def main(argv: list[str] | None = None) -> dict[str, torch.Tensor]:
    """Train and evaluate as the command line says; print one line of each; return the
    evaluation's per-episode values (`evaluate`)."""
    opts = tyro.cli(Options, args=argv, description=__doc__.split("\n")[0])
    env, agent, trainer = build(opts)
    start = time.perf_counter()
    trainer.train()
    steps = opts.iterations * opts.rollouts * env.num_envs
    print(
        f"trained trace/{opts.controller} with skrl PPO: {opts.iterations} iterations, "
        f"{steps} env steps in {time.perf_counter() - start:.0f} s ({opts.out})"
    )
    results = evaluate(env, agent, opts.seed + 1)
    error, ret = results["tracking_error_mm"], results["episode_return"]
    print(
        f"evaluation, {env.num_envs} episodes ({opts.distribution}, seed {opts.seed + 1}): "
        f"tracking error {error.mean():.1f} +- {error.std():.1f} mm, "
        f"return {ret.mean():.1f} +- {ret.std():.1f}"
    )
    env.close()
    return {key: value.cpu() for key, value in results.items()}


if __name__ == "__main__":
    main()
