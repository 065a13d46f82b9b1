"""Typed training configuration and its one conversion to rsl_rl's dict.

Defaults are the original OSCAR's PPO (`docs/oscar-original.md` section 5). Presets are
functions returning fresh configs: `quick` (small sizes for a CPU, the `cpu` recipe's PPO in the
task phase, the original's in pretraining) and `paper` (2048 envs and the original's PPO and
epoch counts, for a GPU: the warp backend where CUDA is available).

Action bounds: the policy is rsl_rl's Gaussian with a learned state-independent std (initial 1,
as the original's sigma); the env clips commands to [-1, 1] (the controllers map [-1, 1] onto
their physical ranges). The original squashes samples with tanh; rsl_rl 5.5 has no squashed
Gaussian, and clipping in the env with the unsquashed log-probability is the standard rsl_rl /
Isaac Lab arrangement: it keeps PPO's ratio exact for the sampled pre-clip action, and the
deterministic policy is the clipped mean.
"""

from __future__ import annotations

import copy
import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from oscar.dataclass_dicts import from_dict
from oscar.errors import UserError
from oscar.ranges import Valid, check, from_type, integer, layers, number
from oscar.rl.loggers import rsl_rl_logger


@dataclass
class PPOConfig:
    """PPO and network hyperparameters."""

    num_steps_per_env: int = 32
    """Rollout horizon per env per iteration (original 32)."""
    num_learning_epochs: int = 4
    """Passes over the rollout per iteration (original mini-epochs 4)."""
    num_mini_batches: int = 4
    """Minibatches per pass (original: 16384 of 65536 samples = 4)."""
    learning_rate: float = 3e-4
    """Initial Adam learning rate (original 3e-4)."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """KL-adaptive learning rate (original) or fixed."""
    desired_kl: float = 0.016
    """KL target of the adaptive schedule (original 0.016)."""
    gamma: float = 0.99
    """Discount (original 0.99)."""
    lam: float = 0.95
    """GAE lambda (original 0.95)."""
    clip_param: float = 0.2
    """PPO ratio clip (original 0.2)."""
    value_loss_coef: float = 1.0
    """Value loss weight (original critic_coef 2 times 0.5)."""
    entropy_coef: float = 0.0
    """Entropy bonus (original 0)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip of actor and critic (original 1.0)."""
    use_clipped_value_loss: bool = False
    """Clip the value loss (original clip_value False)."""
    actor_hidden_dims: tuple[int, ...] = (256, 128, 64)
    """Actor MLP (original 256-128-64, separate from the critic)."""
    critic_hidden_dims: tuple[int, ...] = (256, 128, 64)
    """Critic MLP."""
    activation: str = "elu"
    """Hidden activation (original ELU)."""
    init_std: float = 1.0
    """Initial action std (original sigma 1)."""
    obs_normalization: bool = True
    """Running mean/std normalization of the observations, inside the models (original)."""
    save_interval: int = 50
    """Iterations between checkpoints (original 50)."""


@dataclass
class DynamicsTrainConfig:
    """The learned dynamics model of OSCAR runs and how it is trained online."""

    residual: Literal["multiplicative", "additive", "none"] = "multiplicative"
    """Residual on top of the base: the paper's multiplicative one, the additive ablation, or
    none (the base alone)."""
    extrinsics: bool = True
    """Condition the residual on the latent extrinsics of the history window."""
    freeze_base: bool = True
    """Freeze the (pretrained) base during task training (the paper). With residual="none" and
    freeze_base=False the base itself is finetuned (an ablation)."""
    lr: float = 1e-4
    """Adam learning rate of the dynamics learner (original 1e-4)."""
    normalize_joints: bool = False
    """Per-joint loss normalization: each joint's squared errors divided by the running
    variance of its target (`LearnerConfig.normalize_joints`); off: the original's unnormalized
    losses (their effect on the torques the OSC acts on: docs/results/notes.md, "Normalized
    dynamics losses")."""
    max_samples: int | None = None
    """Train each dynamics step on at most this many samples of the PPO minibatch (None: all)."""
    steps_per_minibatch: int = 1
    """Dynamics-learner steps on each PPO minibatch (the original: 1). Each step draws its own
    `max_samples` subset. Configs saved before this field load with 1."""
    lr_decay: bool = False
    """Decay the dynamics learning rate on a cosine from `lr` to `final_lr_fraction` times it
    over the run's dynamics steps (iterations x epochs x minibatches x steps_per_minibatch);
    False: constant (the original). Configs saved before this field load with False."""
    final_lr_fraction: float = 0.01
    """The decayed learning rate's end, as a fraction of `lr` (with `lr_decay`)."""
    shards: int = 1
    """Threads of each dynamics step (`LearnerConfig.shards`): its samples split into this many
    shards whose gradients are computed side by side and summed in a fixed order (the same step
    up to float32 rounding); the shards' Python work shares one interpreter lock with PPO's
    thread (`benchmarks/train_throughput.py` times it: the run "trace oscar2"). Configs saved
    before this field load with 1."""
    velocity_mask_scale: float = 10.0
    """Samples with a joint faster than this times the Panda's velocity limit are masked. The
    original masks at the limit itself (1.0) because PhysX clamps joint velocities there, so
    faster samples are clamping artifacts; MuJoCo does not clamp, so faster samples are valid
    physics and only absurd ones are dropped (docs/results/notes.md, "Normalized dynamics
    losses", gives the share kept at 1.0)."""
    sample_state: Literal["end", "midpoint"] | None = None
    """The joint state the env's dynamics samples hold (`oscar.tasks.EnvConfig.sample_state`):
    "end", the step's end, or "midpoint", the means of its start and end q and qd, the state
    the step's finite-difference acceleration belongs to; None: the distribution's
    (`oscar.tasks.default_sample_state`: the pretraining task's arm distribution "midpoint",
    every other "end"). Configs saved before this field load with None."""


@dataclass
class TrainConfig:
    """One training run: task, controller, sizes, PPO, dynamics, bookkeeping."""

    task: str = "trace"
    """Task name (`oscar.tasks.task_names()`)."""
    distribution: str = "train"
    """Task distribution to train on."""
    controller: str = "osc"
    """Controller name (`oscar.controllers.controller_names()`)."""
    num_envs: int = 256
    """Parallel envs."""
    backend: str = "cpu"
    """Simulator backend (`oscar.sim.backend_names()`): cpu (threaded C MuJoCo) or warp (MuJoCo
    Warp, for GPUs; the `gpu` extra). The env, controller, dynamics model and PPO all run on its
    device. Configs saved before this field load with "cpu"."""
    device: str | None = None
    """The run's device: "cpu", "cuda" or "cuda:<index>" (`oscar.sim.backend_device`); None for
    the backend's default (cpu: the CPU; warp: the GPU where CUDA is available, else Warp's CPU
    device). Configs saved before this field load with None."""
    iterations: int = 100
    """Total PPO iterations of the run (a resumed run continues up to this total)."""
    seed: int = 1
    """Seed of torch, the env and PPO."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    dynamics: DynamicsTrainConfig = field(default_factory=DynamicsTrainConfig)
    """Learned-dynamics settings (oscar only)."""
    pretrained: str | None = None
    """Run directory of an `oscar pretrain` run whose base model oscar starts from (None: a
    randomly initialized base, the "no pretraining" ablation)."""
    phase: Literal["pretrain", "train", "finetune"] = "train"
    """Which of the paper's phases this run is."""
    init_from: str | None = None
    """Checkpoint a finetune run starts from (its policy, normalizers and dynamics model)."""
    run_dir: str | None = None
    """Where the run writes; runs/<task>_<controller>_<seed>_<time> if None."""
    torch_threads: int = 1
    """Torch threads outside env steps (PPO and dynamics updates); 0: torch's default (all
    cores). 1 by default on the CPU: beside the simulator's threads or other processes, torch's
    OpenMP workers spin-wait on each other (docs/results/notes.md, "Torch threads on a shared
    CPU"). Env steps always run torch single-threaded."""
    update_threads: int | None = None
    """Torch threads of the update phase alone (PPO's and the dynamics steps, while the
    simulator is idle: `OscarPPO.update_threads`); 0: every CPU this process may run on; None:
    `torch_threads` (docs/results/notes.md, "Torch threads on a shared CPU"). A run is
    bit-reproducible for a given thread count. Configs saved before this field load with
    None."""
    dynamics_thread: bool = True
    """Run OSCAR's dynamics steps on a thread of their own, beside PPO's steps on the same
    minibatches (`OscarPPO.dynamics_thread`): the same results bit for bit, on two cores
    instead of one (docs/results/notes.md, "The dynamics step on its own thread"). Only speed
    depends on it: configs saved before this field load with True."""
    video_every: int = 0
    """Record a short video of env 0 every this many iterations (0: never)."""
    logger: Literal["tensorboard", "wandb", "none"] = "tensorboard"
    """Where the run's scalars go besides metrics.json (`oscar.rl.loggers`): TensorBoard event
    files in the run directory, Weights & Biases (the `wandb` extra; the event files too), or
    nowhere else. Only the logging depends on it: configs saved before this field load with
    "tensorboard"."""
    baseline_gravity: Literal["links", "exact"] = "links"
    """Whose gravity the torque baselines (osc, osc_fixed, joint_torque) compensate: the arm's
    own links alone, the pitcher, weight and payload excluded, as the paper gives its baselines,
    or MuJoCo's exact gravity of the arm and all it carries (a stronger baseline; the extra
    rows). Other controllers ignore it. Configs saved before this field load with "exact", what
    they were trained with (`LEGACY_VALUES`)."""
    mask_payload_contacts: bool = False
    """Leave out of OSCAR's model learning the samples of steps in which a payload (the
    pitcher, the pusher weight) touched the static world, as those in which an arm link did
    (`oscar.tasks.base.EnvConfig.flag_payload_contacts`; the learner's `mask_constrained`
    drops flagged samples). False, as the original: it learns from them, where the surface's
    push is in the applied torque (what that does to the learned gravity on push:
    docs/results/push-cpu-v2/README.md, point 3). Controllers without a learned model ignore
    it; configs saved before this field load with False."""


# -- valid values ------------------------------------------------------------------------------
def _activation() -> Valid:
    """A name rsl_rl's `resolve_nn_activation` resolves (the description lists rsl_rl 5.5's)."""

    def known(v: Any) -> bool:
        from rsl_rl.utils import resolve_nn_activation

        try:
            resolve_nn_activation(v)
        except (ValueError, AttributeError):
            return False
        return isinstance(v, str)

    return Valid(
        "an activation rsl_rl knows (elu, selu, relu, crelu, lrelu, tanh, sigmoid, "
        "softplus, gelu, swish, mish, identity)",
        known,
    )


RANGES: dict[str, Valid] = {
    "num_envs": integer(1),
    "iterations": integer(1),
    "seed": integer(0),
    "torch_threads": integer(0, note="0: all cores"),
    "update_threads": integer(0, none="torch_threads", note="0: every CPU"),
    "video_every": integer(0, note="0: never"),
    "ppo.num_steps_per_env": integer(1),
    "ppo.num_learning_epochs": integer(1),
    "ppo.num_mini_batches": integer(1),
    "ppo.learning_rate": number(0, 1, low_open=True),
    "ppo.desired_kl": number(0, low_open=True),
    "ppo.gamma": number(0, 1),
    "ppo.lam": number(0, 1),
    "ppo.clip_param": number(0, low_open=True),
    "ppo.value_loss_coef": number(0),
    "ppo.entropy_coef": number(0),
    "ppo.max_grad_norm": number(0, low_open=True),
    "ppo.actor_hidden_dims": layers(),
    "ppo.critic_hidden_dims": layers(),
    "ppo.activation": _activation(),
    "ppo.init_std": number(0, low_open=True),
    "ppo.save_interval": integer(1),
    "dynamics.lr": number(0),
    "dynamics.max_samples": integer(1, none="all"),
    "dynamics.steps_per_minibatch": integer(1),
    "dynamics.final_lr_fraction": number(0, 1),
    "dynamics.shards": integer(1),
    "dynamics.velocity_mask_scale": number(0, low_open=True),
}
"""`TrainConfig` field (dotted: "ppo.gamma") -> its valid values, for every field with a range;
the `Literal` and `bool` fields' choices come from their annotations (`valid_values`), and the
names (task, controller, distribution, backend, device, logger) from their registries."""

_SECTIONS = {"": TrainConfig, "ppo.": PPOConfig, "dynamics.": DynamicsTrainConfig}


def valid_values(path: str) -> Valid | None:
    """The valid values of a `TrainConfig` field (dotted), None where they are not a range or
    choices (a name a registry checks, a path)."""
    if path in RANGES:
        return RANGES[path]
    prefix, _, name = path.rpartition(".")
    cls = _SECTIONS.get(prefix + "." if prefix else "")
    if cls is None or name not in typing.get_type_hints(cls):
        raise KeyError(f"{path!r} is not a TrainConfig field")
    return from_type(typing.get_type_hints(cls)[name])


def config_fields() -> list[str]:
    """Every leaf field of `TrainConfig`, dotted ("seed", "ppo.gamma", "dynamics.lr")."""
    return [
        prefix + f.name
        for prefix, cls in _SECTIONS.items()
        for f in dataclasses.fields(cls)
        if not dataclasses.is_dataclass(typing.get_type_hints(cls)[f.name])
    ]


def check_value(path: str, value: Any, option: str | None = None) -> None:
    """A UserError naming the field, its option, the value and the valid values, unless `value`
    is valid for the `TrainConfig` field (dotted)."""
    valid = valid_values(path)
    if valid is not None:
        check(path, value, valid, option)


def check_ranges(cfg: TrainConfig, options: Mapping[str, str] | None = None) -> None:
    """A UserError for the first field of `cfg` out of its range (`RANGES`, the annotations'
    choices), or for more PPO minibatches than a rollout has samples; `options` names the
    command-line option of each field (dotted) for the message."""
    options = options or {}
    for path in config_fields():
        check_value(path, get_field(cfg, path), options.get(path))
    ppo = cfg.ppo
    samples = cfg.num_envs * ppo.num_steps_per_env
    if ppo.num_mini_batches > samples:
        named = "ppo.num_mini_batches" + (
            f" ({options['ppo.num_mini_batches']})" if "ppo.num_mini_batches" in options else ""
        )
        raise UserError(
            f"{named} must be at most the rollout's {samples} samples (num_envs {cfg.num_envs} "
            f"x num_steps_per_env {ppo.num_steps_per_env}), got {ppo.num_mini_batches}"
        )


def get_field(cfg: Any, path: str) -> Any:
    """A config's value at a dotted field name ("dynamics.residual")."""
    for name in path.split("."):
        cfg = getattr(cfg, name)
    return cfg


# -- the recipes' settings (`oscar.rl.recipes`) and the presets -------------------------------
PLAYGROUND = {
    "num_steps_per_env": 16,
    "num_learning_epochs": 8,
    "num_mini_batches": 8,
    "learning_rate": 5e-4,
    "entropy_coef": 5e-3,
    "gamma": 0.97,
}
"""The PPO fields the `playground` recipe changes from the original's (`PPOConfig`'s defaults):
MuJoCo Playground's PandaPickCubeCartesian reuse of each sample (8 epochs x 8 minibatches), its
learning rate and discount, a shorter rollout (its unroll is 10) and an entropy bonus a little
under its 7.5e-3."""


CPU = {**PLAYGROUND, "num_learning_epochs": 4, "num_mini_batches": 4}
"""The PPO fields the `cpu` recipe sets (the other fields are `PPOConfig`'s defaults, the
original's): `PLAYGROUND`'s 16 steps per env, learning rate 5e-4, entropy 5e-3 and discount
0.97 with the original's 4 epochs x 4 minibatches. The recipe sweep's choice
(docs/results/recipe-sweep/), searched one setting at a time from `PLAYGROUND` on the
baselines' (OSC, OSC with fixed gains) train tracking error at 500k env steps and wall time:
half the epochs cost half the update for the same error on both baselines."""

CPU_NUM_ENVS = 256
"""The `cpu` recipe's env count."""


QUICK_DYNAMICS_SAMPLES = 512
"""Samples per online dynamics step of the quick preset (of each PPO minibatch: 1024 samples in
the task phase, 2048 in pretraining)."""

QUICK_ITERATIONS = 120
"""Iterations of the quick preset's task phase: 120 x 256 envs x 16 steps, 0.49 M env steps (the
budget of the 60 iterations of 32 steps the preset had on the original's PPO)."""


def quick_preset(**overrides: Any) -> TrainConfig:
    """A small run for a CPU: 256 envs, the `cpu` recipe's PPO, 120 iterations (~0.5 M steps);
    a pretraining run the original's PPO, 100 iterations.

    The task phase (train, and finetune's sizes before `finetune_ppo`) takes the `cpu` recipe
    (`CPU` on `CPU_NUM_ENVS`, the constants `oscar.rl.recipes.cpu_recipe` reads, so that the
    two cannot differ): 256 envs x 16 steps per env, 4 epochs x 4 minibatches, lr 5e-4
    adaptive at KL 0.016, entropy 5e-3, discount 0.97 (docs/results/recipe-sweep/). It trains
    OSCAR's residual and encoder with per-joint normalized losses
    (`DynamicsTrainConfig.normalize_joints`), one step on a random 512 of each PPO minibatch
    (docs/results/notes.md, "Learned-dynamics speed";
    `oscar.experiments.studies.dynamics_subsampling`). The recipe's minibatches are 1024
    samples (256 x 16 / 4) where the original's PPO on 256 envs makes 2048, so the online
    learner takes twice as many steps per env step as on the original's PPO (one per
    minibatch, as every run on the recipe).

    The pretraining phase, where the model is the product and the policy only provides motion,
    keeps the original's PPO (`PPOConfig`'s defaults: 32 steps per env, lr 3e-4, discount 0.99,
    no entropy bonus) on 256 envs, so that `models/pretrain` and `models/pretrain_arm` come
    from their commands, and departs from the original's one learner step at 1e-4 per
    minibatch (`quick_pretrain_dynamics`, each departure measured at the demo's pretraining
    size in docs/results/notes.md, "Pretraining the base"): per-joint normalized losses, 4
    learner steps on a random 512 of each minibatch, the learning rate decaying from 3e-3 over
    the run; and the `workspace` distribution of the pretraining task, whose motion reaches the
    states of all three tasks (`oscar.tasks.pretrain`)."""
    if overrides.get("phase") == "pretrain":
        defaults: dict[str, Any] = {
            "num_envs": 256,
            "ppo": PPOConfig(),
            "dynamics": quick_pretrain_dynamics(),
            "distribution": "workspace",
            "iterations": QUICK_PRETRAIN_ITERATIONS,
        }
    else:
        defaults = {
            "num_envs": CPU_NUM_ENVS,
            "ppo": PPOConfig(**CPU),
            "iterations": QUICK_ITERATIONS,
            "dynamics": DynamicsTrainConfig(
                normalize_joints=True, max_samples=QUICK_DYNAMICS_SAMPLES
            ),
        }
    return _override(TrainConfig(), {**defaults, **overrides})


QUICK_PRETRAIN_ITERATIONS = 100
"""Iterations of the quick preset's pretraining run (`oscar pretrain --preset quick`)."""


def quick_pretrain_dynamics() -> DynamicsTrainConfig:
    """The quick preset's pretraining learner: normalized losses, 4 steps per minibatch on 512
    samples each, lr 3e-3 decaying on a cosine to 3e-5 (`quick_preset`)."""
    return DynamicsTrainConfig(
        lr=3e-3,
        normalize_joints=True,
        max_samples=QUICK_DYNAMICS_SAMPLES,
        steps_per_minibatch=4,
        lr_decay=True,
    )


def paper_preset(**overrides: Any) -> TrainConfig:
    """The original's scale and PPO (`PPOConfig`'s defaults, in every phase), for a GPU: 2048
    envs, 4000 iterations (8000 for pour and push), on the warp backend where CUDA is available
    (`oscar.sim.default_backend`), else on cpu."""
    from oscar.sim.registry import default_backend

    cfg = TrainConfig(num_envs=2048, iterations=4000, backend=default_backend())
    if overrides.get("task") in ("pour", "push"):
        cfg.iterations = 8000
    return _override(cfg, overrides)


def finetune_ppo(ppo: PPOConfig) -> PPOConfig:
    """The original's finetune PPO: horizon 1024 with 4 envs, minibatches of 512 (8 per pass)."""
    return dataclasses.replace(ppo, num_steps_per_env=1024, num_mini_batches=8)


PRESETS = {"quick": quick_preset, "paper": paper_preset}


def preset(name: str, **overrides: Any) -> TrainConfig:
    """A fresh preset config by name."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid: {sorted(PRESETS)}")
    return PRESETS[name](**overrides)


def _override(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    names = {f.name for f in dataclasses.fields(cfg)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown TrainConfig fields {unknown}; valid: {sorted(names)}")
    return dataclasses.replace(cfg, **overrides)


def to_rsl_rl_dict(cfg: TrainConfig, algorithm: str = "oscar.rl.ppo:OscarPPO") -> dict[str, Any]:
    """rsl_rl 5.5's runner config for a run, built fresh (rsl_rl mutates what it is given)."""
    p = copy.deepcopy(cfg.ppo)
    distribution = {
        "class_name": "GaussianDistribution",
        "init_std": p.init_std,
        "std_type": "scalar",
    }
    algorithm_cfg: dict[str, Any] = {"class_name": algorithm}
    if cfg.update_threads is not None:  # OscarPPO's own arguments
        algorithm_cfg["update_threads"] = cfg.update_threads
    if cfg.dynamics_thread:
        algorithm_cfg["dynamics_thread"] = True
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "save_interval": p.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "check_for_nan": True,
        "run_name": f"{cfg.task}/{cfg.controller}/seed{cfg.seed}",
        "logger": rsl_rl_logger(cfg.logger),
        "algorithm": {
            **algorithm_cfg,
            "num_learning_epochs": p.num_learning_epochs,
            "num_mini_batches": p.num_mini_batches,
            "learning_rate": p.learning_rate,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
            "gamma": p.gamma,
            "lam": p.lam,
            "clip_param": p.clip_param,
            "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef,
            "max_grad_norm": p.max_grad_norm,
            "use_clipped_value_loss": p.use_clipped_value_loss,
        },
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(p.actor_hidden_dims),
            "activation": p.activation,
            "obs_normalization": p.obs_normalization,
            "distribution_cfg": distribution,
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(p.critic_hidden_dims),
            "activation": p.activation,
            "obs_normalization": p.obs_normalization,
        },
    }


def config_to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """A JSON-able dict of a config (tuples as lists)."""
    return dataclasses.asdict(cfg)


LEGACY_VALUES: dict[str, Any] = {"baseline_gravity": "exact"}
"""`TrainConfig` fields whose value in a config saved before the field existed is not today's
default: what those runs were trained with."""


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of `config_to_dict` (`oscar.dataclass_dicts.from_dict`); unknown keys are an
    error, not silently dropped; a field a saved config lacks takes its `LEGACY_VALUES` value
    where it has one, else its default."""
    return from_dict(TrainConfig, {**LEGACY_VALUES, **data})
