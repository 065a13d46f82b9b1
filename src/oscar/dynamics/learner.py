"""Losses and the online/offline learner of the dynamics model.

Per valid sample (q, qd, qdd, tau), with the model's predictions tau_hat = H qdd + c + g,
qdd_hat = H^-1 (tau - c - g) and dE/dt_hat = qd^T H qdd + 1/2 qd^T Hdot qd + qd^T g:

    L_inv   = sum_j (tau_hat_j - tau_j)^2 / s_tau_j^2
    L_fwd   = sum_j (qdd_hat_j - qdd_j)^2 / s_qdd_j^2
    L_power = (dE/dt_hat - qd^T tau)^2 / s_P^2
    loss    = w_inv mean(L_inv) + w_fwd mean(L_fwd) + w_power mean(L_power)

The means run over valid samples only: a sample is invalid where any |qd_j| exceeds the joint
velocity limit (if the config sets one), where the batch's mask (a `DynamicsSample`'s
`valid`, a mapping's optional "mask") is False, or, with `mask_constrained` (the default),
where its step had an arm joint at its limit or an arm body touching the static world (a
`DynamicsSample`'s `joint_limit` and `arm_world_contact`, a mapping's optional keys of those
names): there the applied torque is not H qdd + c + g. The scales s are 1 (the
original: unnormalized, so the 87 N m joints dominate) or, with `normalize_joints`, running
standard deviations of each target over all valid samples seen (saved with the learner).

With `shards` S > 1, a step's samples are split into S contiguous shards whose losses and
parameter gradients are computed on S threads of the learner's own (each shard's loss is its
part of the sums above, divided by the whole batch's valid count, so the shards' gradients add
up to the batch's); the gradients are summed in shard order, so the result does not depend on
which thread finished first. Mathematically it is the same step; in floating point the sums
are taken in another order (float32 rounding, about 1e-7 relative).

`DynamicsLearner.update(batch)` takes one Adam step (lr 1e-4, weight decay 1e-5, gradient
norm clipped to 2: the original's), or `steps_per_batch` of them, on the trainable parameters
and returns the losses; the learning rate is constant (the original's) or decays on a cosine
over `decay_updates` steps. A
batch is a `DynamicsSample` (what the env records) or a mapping of the same tensors ("q", "qd",
"qdd", "tau", optional "history" and "mask"). `OscarPPO` calls `update` once per PPO minibatch;
`oscar.dynamics.fit` calls it in a loop over a dataset, with a decaying learning rate.

The defaults know no robot: no velocity limit, nothing per joint. A robot's limits come from
its own module (the Panda's: `oscar.robot.panda.VELOCITY_LIMIT`, passed by the run builder).
"""

from __future__ import annotations

import concurrent.futures
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch

from oscar.dynamics.model import DynamicsModel
from oscar.dynamics.sample import DynamicsSample

BATCH_KEYS = ("q", "qd", "qdd", "tau")
CONSTRAINT_KEYS = ("joint_limit", "arm_world_contact")
"""The batch's (B,) bool flags of steps a constraint outside the model acted in."""
OPTIONAL_KEYS = ("history", "mask", *CONSTRAINT_KEYS)

Batch = DynamicsSample | Mapping[str, torch.Tensor]
"""What the learner trains on: a `DynamicsSample`, or a mapping with its tensors by name."""


@dataclass
class LearnerConfig:
    """Optimizer and loss settings (defaults: the original's online DeLaN update, for any
    number of joints)."""

    lr: float = 1e-4
    """Adam learning rate (original 1e-4, constant)."""
    weight_decay: float = 1e-5
    """Adam (L2) weight decay (original 1e-5)."""
    max_grad_norm: float = 2.0
    """Global gradient-norm clip (original 2.0); 0 disables."""
    inverse_weight: float = 1.0
    """Weight of the inverse-dynamics (torque) loss."""
    forward_weight: float = 1.0
    """Weight of the forward-dynamics (acceleration) loss."""
    power_weight: float = 1.0
    """Weight of the power-conservation loss."""
    normalize_joints: bool = False
    """Divide each joint's squared error by the running variance of its target (and the power
    error by that of qd^T tau), so that the shoulder joints do not dominate."""
    velocity_limit: tuple[float, ...] | None = None
    """(n,) rad/s; samples with any |qd_j| above it are masked (None: no masking)."""
    max_samples: int | None = None
    """Train on a random subset of at most this many samples of each batch (None: all)."""
    mask_constrained: bool = True
    """Leave out the samples whose step had an arm joint at its limit or an arm body touching
    the static world (the batch's `CONSTRAINT_KEYS`): the limit's or the contact's force is
    not in the applied torque the model is fitted to (how many there are: docs/results/notes.md,
    "Dynamics samples under a constraint"). False trains on them, as the original does."""
    steps_per_batch: int = 1
    """Optimizer steps `update` takes on each batch it is given (the original: 1). Each step
    draws its own `max_samples` subset."""
    decay_updates: int | None = None
    """Optimizer steps over which the learning rate decays on a cosine from `lr` to
    `final_lr_fraction` times it, staying there after (`cosine_lr`); None: a constant `lr`
    (the original)."""
    final_lr_fraction: float = 0.01
    """Learning rate at the end of the decay, as a fraction of `lr` (`oscar.dynamics.fit`'s
    default)."""
    compile: bool = False
    """Run the loss (model forward and derivatives) through `torch.compile`: faster per step on
    the CPU, after a compile per new batch shape (docs/results/notes.md, "Learned-dynamics
    speed")."""
    shards: int = 1
    """Split each step's samples into this many shards whose losses and gradients are computed
    on threads of their own (the module docstring), so that a step uses several cores where one
    is idle (as while PPO's thread waits for the dynamics steps); 1: one pass on the caller's
    thread."""

    def validate(self) -> None:
        for name in (
            "lr",
            "weight_decay",
            "max_grad_norm",
            "inverse_weight",
            "forward_weight",
            "power_weight",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.max_samples is not None and self.max_samples < 1:
            raise ValueError(f"max_samples must be >= 1 or None, got {self.max_samples}")
        if self.steps_per_batch < 1:
            raise ValueError(f"steps_per_batch must be >= 1, got {self.steps_per_batch}")
        if not 0.0 <= self.final_lr_fraction <= 1.0:
            raise ValueError(f"final_lr_fraction must be in [0, 1], got {self.final_lr_fraction}")
        if self.decay_updates is not None and self.decay_updates < 1:
            raise ValueError(f"decay_updates must be >= 1 or None, got {self.decay_updates}")
        if self.shards < 1:
            raise ValueError(f"shards must be >= 1, got {self.shards}")


def pretrain_learner_config(**overrides) -> LearnerConfig:
    """Offline pretraining: per-joint normalization, a large initial learning rate (1e-2, for
    use with a decaying schedule: `oscar.dynamics.fit`'s cosine over its budget) and the
    forward loss weighted 0.1 (on the Panda, whose H has lambda_min ~ 0.004 kg m^2 without
    armature, the normalized acceleration error otherwise dominates the gradient; measured in
    oscar.experiments.studies.delan_panda)."""
    kw = {"lr": 1e-2, "normalize_joints": True, "forward_weight": 0.1}
    return LearnerConfig(**{**kw, **overrides})


def cosine_lr(lr0: float, fraction: float, final_fraction: float) -> float:
    """lr_0 (r + (1 - r) (1 + cos(pi f)) / 2) at f = `fraction` clipped to [0, 1], r =
    `final_fraction`: torch's CosineAnnealingLR in closed form, eta_min = r lr_0."""
    f = min(max(fraction, 0.0), 1.0)
    return lr0 * (final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * f)))


class RunningMoments:
    """Count, mean and sum of squared deviations of a (d,) quantity over weighted samples."""

    def __init__(self, dim: int, dtype: torch.dtype, device: torch.device):
        self.count = torch.zeros((), dtype=torch.float64, device=device)
        self.mean = torch.zeros(dim, dtype=torch.float64, device=device)
        self.m2 = torch.zeros(dim, dtype=torch.float64, device=device)
        self.dtype = dtype

    def update(self, x: torch.Tensor, w: torch.Tensor) -> None:
        """Merge samples x (N, d) with weights w (N,) in {0, 1} (Chan et al.)."""
        x, w = x.detach().double(), w.detach().double().unsqueeze(-1)
        n = w.sum()
        if not bool(n > 0):
            return
        mean = (w * x).sum(0) / n
        m2 = (w * (x - mean) ** 2).sum(0)
        total = self.count + n
        delta = mean - self.mean
        self.mean = self.mean + delta * n / total
        self.m2 = self.m2 + m2 + delta**2 * self.count * n / total
        self.count = total

    def variance(self, floor: float = 1e-8) -> torch.Tensor:
        """(d,) variance (1 before any sample), at least floor times its mean over d."""
        if not bool(self.count > 0):
            return torch.ones_like(self.mean).to(self.dtype)
        var = self.m2 / self.count
        return torch.clamp(var, min=floor * float(var.mean()) + 1e-30).to(self.dtype)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"count": self.count.clone(), "mean": self.mean.clone(), "m2": self.m2.clone()}

    def load_state_dict(self, state: Mapping[str, torch.Tensor]) -> None:
        self.count = state["count"].clone().to(self.count)
        self.mean = state["mean"].clone().to(self.mean)
        self.m2 = state["m2"].clone().to(self.m2)


class DynamicsLearner:
    """Trains a `DynamicsModel` with its own Adam optimizer (see the module docstring)."""

    def __init__(self, model: DynamicsModel, config: LearnerConfig | None = None):
        cfg = config or LearnerConfig()
        cfg.validate()
        self.model, self.config = model, cfg
        n = model.n
        device = model.base.eye.device
        if cfg.velocity_limit is not None and len(cfg.velocity_limit) != n:
            raise ValueError(f"velocity_limit needs {n} values, got {len(cfg.velocity_limit)}")
        self.velocity_limit = (
            None
            if cfg.velocity_limit is None
            else torch.tensor(cfg.velocity_limit, dtype=model.dtype, device=device)
        )
        params = model.trainable_parameters()
        self.optimizer = (
            # fused: one kernel for all parameters (docs/results/notes.md, "Learned-dynamics speed")
            torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
            if params
            else None
        )
        self.params = params
        self.stats = {
            "tau": RunningMoments(n, model.dtype, device),
            "qdd": RunningMoments(n, model.dtype, device),
            "power": RunningMoments(1, model.dtype, device),
        }
        self.updates = 0
        self._loss_fn = torch.compile(self._loss_terms) if cfg.compile else self._loss_terms
        self._generator = torch.Generator(device=device).manual_seed(0)
        self._pool = (
            concurrent.futures.ThreadPoolExecutor(cfg.shards, thread_name_prefix="learner-shard")
            if cfg.shards > 1
            else None
        )

    # -- batches --------------------------------------------------------------------------
    def _batch(self, batch: Batch) -> dict[str, torch.Tensor]:
        if isinstance(batch, DynamicsSample):
            batch = {
                "q": batch.q,
                "qd": batch.qd,
                "qdd": batch.qdd,
                "tau": batch.tau,
                "mask": batch.valid,
                "history": batch.history,
                "joint_limit": batch.joint_limit,
                "arm_world_contact": batch.arm_world_contact,
            }
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise KeyError(
                f"batch is missing {missing}; needs {list(BATCH_KEYS)}, optional "
                f"{list(OPTIONAL_KEYS)}"
            )
        unknown = [k for k in batch if k not in BATCH_KEYS + OPTIONAL_KEYS]
        if unknown:
            raise KeyError(
                f"unknown batch keys {unknown}; valid: {list(BATCH_KEYS + OPTIONAL_KEYS)}"
            )
        if self.model.uses_extrinsics and "history" not in batch:
            raise KeyError("this model uses extrinsics: the batch needs a 'history' window")
        dtype = self.model.dtype
        out = {k: batch[k].to(dtype) for k in BATCH_KEYS}
        if self.model.uses_extrinsics:
            out["history"] = batch["history"]
        for key in ("mask", *CONSTRAINT_KEYS):
            if key in batch:
                out[key] = batch[key].to(torch.bool)
        B = out["q"].shape[0]
        cap = self.config.max_samples
        if cap is not None and B > cap:
            idx = torch.randperm(B, generator=self._generator, device=out["q"].device)[:cap]
            out = {k: v[idx] for k, v in out.items()}
        # tensors recorded under inference mode (a rollout's samples) cannot be saved for the
        # backward pass: copied here, after the subset is drawn, so only the subset is copied
        return {k: v.clone() if v.is_inference() else v for k, v in out.items()}

    def valid_mask(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """(B,) bool: within the velocity limits, the batch's own mask and, with
        `mask_constrained`, no constraint flag."""
        qd = batch["qd"]
        valid = torch.ones(qd.shape[0], dtype=torch.bool, device=qd.device)
        if self.velocity_limit is not None:
            valid &= (qd.abs() <= self.velocity_limit).all(-1)
        if "mask" in batch:
            valid &= batch["mask"]
        if self.config.mask_constrained:
            for key in CONSTRAINT_KEYS:
                if key in batch:
                    valid &= ~batch[key]
        return valid

    # -- losses ---------------------------------------------------------------------------
    def losses(self, batch: Batch, update_stats: bool = False):
        """Dict of loss tensors (with gradients): loss, inverse, forward, power, valid, and
        fallback for the "free" residual (on all samples in one pass, whatever `shards`)."""
        b, valid, scales = self._prepare(batch, update_stats)
        terms = self._loss_fn(b["q"], b["qd"], b["qdd"], b["tau"], b.get("history"), valid, *scales)
        return self._weighted(terms)

    def _prepare(self, batch: Batch, update_stats: bool):
        """The step's samples (the subset drawn), their valid mask and the loss scales; the
        normalization statistics merged first where `update_stats`."""
        b = self._batch(batch)
        valid = self.valid_mask(b)
        if update_stats and self.config.normalize_joints:
            w = valid.to(b["q"].dtype)
            self.stats["tau"].update(b["tau"], w)
            self.stats["qdd"].update(b["qdd"], w)
            self.stats["power"].update((b["qd"] * b["tau"]).sum(-1, keepdim=True), w)
        if self.config.normalize_joints:
            scales = (
                self.stats["tau"].variance(),
                self.stats["qdd"].variance(),
                self.stats["power"].variance(),
            )
        else:
            one = b["q"].new_ones(1)
            scales = (one, one, one)
        return b, valid, scales

    def _weighted(self, terms) -> dict[str, torch.Tensor]:
        inv, fwd, power, frac, fallback = terms
        cfg = self.config
        loss = cfg.inverse_weight * inv + cfg.forward_weight * fwd + cfg.power_weight * power
        out = {"loss": loss, "inverse": inv, "forward": fwd, "power": power, "valid": frac}
        if fallback is not None:
            out["fallback"] = fallback
        return out

    def _loss_terms(self, q, qd, qdd, tau, history, valid, s_tau, s_qdd, s_p, count=None):
        """The three mean losses over valid samples, the valid fraction and the residual's
        fallback fraction (compilable). `count`: the divisor of the means (None: the valid
        samples here; a shard passes its whole batch's)."""
        z = self.model.encode(history) if history is not None else None
        pred = self.model.predict(q, qd, qdd, tau, z)
        w = valid.to(q.dtype)
        if count is None:
            count = w.sum().clamp(min=1.0)
        zero = torch.zeros_like(qdd)  # select, not multiply: a masked sample may be non-finite
        inv_err = torch.where(valid.unsqueeze(-1), pred.tau - tau, zero)
        fwd_err = torch.where(valid.unsqueeze(-1), pred.qdd - qdd, zero)
        p_err = torch.where(valid, pred.power - (qd * tau).sum(-1), zero[:, 0])
        inv = (inv_err**2 / s_tau).sum() / count
        fwd = (fwd_err**2 / s_qdd).sum() / count
        power = (p_err**2 / s_p).sum() / count
        return inv, fwd, power, w.mean(), pred.fallback

    def learning_rate(self) -> float:
        """The learning rate of the next step: `lr`, or with a decay `cosine_lr` at
        f = k / `decay_updates` for update k (`updates`, saved with the learner)."""
        cfg = self.config
        if cfg.decay_updates is None:
            return cfg.lr
        return cosine_lr(cfg.lr, self.updates / cfg.decay_updates, cfg.final_lr_fraction)

    def update(self, batch: Batch) -> dict[str, float]:
        """`steps_per_batch` optimizer steps on a batch; returns the losses of the first (before
        its step) as floats."""
        if self.optimizer is None:
            raise RuntimeError("every parameter of the model is frozen: nothing to update")
        out: dict[str, float] = {}
        for step in range(self.config.steps_per_batch):
            losses = self._step(batch, update_stats=step == 0)  # each sample counted once
            if step == 0:
                out = losses
        return out

    def _step(self, batch: Batch, update_stats: bool) -> dict[str, float]:
        assert self.optimizer is not None
        self.model.train()
        self.optimizer.zero_grad(set_to_none=True)
        if self._pool is None:
            terms = self.losses(batch, update_stats=update_stats)
            terms["loss"].backward()
        else:
            terms = self._sharded_backward(*self._prepare(batch, update_stats))
        if self.config.max_grad_norm > 0:
            norm = torch.nn.utils.clip_grad_norm_(self.params, self.config.max_grad_norm)
        else:
            norm = torch.linalg.vector_norm(
                torch.stack([p.grad.norm() for p in self.params if p.grad is not None])
            )
        if self.config.decay_updates is not None:
            lr = self.learning_rate()
            for group in self.optimizer.param_groups:
                group["lr"] = lr
        self.optimizer.step()
        self.updates += 1
        out = {k: float(v.detach()) for k, v in terms.items()}
        out["grad_norm"] = float(norm)
        return out

    def _sharded_backward(self, b, valid, scales) -> dict[str, torch.Tensor]:
        """The step's losses (detached) with the parameters' gradients set: each shard's loss
        and gradients on a thread of the pool, summed in shard order (the module docstring)."""
        assert self._pool is not None
        count = valid.to(b["q"].dtype).sum().clamp(min=1.0)
        B = b["q"].shape[0]
        bounds = [B * k // self.config.shards for k in range(self.config.shards + 1)]

        def shard(lo: int, hi: int):
            with torch.enable_grad():
                history = b["history"][lo:hi] if "history" in b else None
                q, qd, qdd, tau = (b[k][lo:hi] for k in BATCH_KEYS)
                inv, fwd, power, _, fallback = self._loss_fn(
                    q, qd, qdd, tau, history, valid[lo:hi], *scales, count=count
                )
                loss = self._weighted((inv, fwd, power, None, None))["loss"]
                grads = torch.autograd.grad(loss, self.params, allow_unused=True)
            parts = (loss, inv, fwd, power)
            weight = (hi - lo) / B  # the shard's share of the batch, for the fallback's mean
            return (
                [t.detach() for t in parts],
                grads,
                None if fallback is None else fallback * weight,
            )

        futures = [self._pool.submit(shard, lo, hi) for lo, hi in itertools.pairwise(bounds)]
        results = [f.result() for f in futures]  # in shard order, whichever finished first
        for i, p in enumerate(self.params):
            p.grad = _ordered_sum([grads[i] for _, grads, _ in results if grads[i] is not None])
        sums = [_ordered_sum([parts[k] for parts, _, _ in results]) for k in range(4)]
        out = dict(zip(("loss", "inverse", "forward", "power"), sums, strict=True))
        out["valid"] = valid.to(b["q"].dtype).mean()
        fallbacks = [fallback for _, _, fallback in results if fallback is not None]
        if fallbacks:
            out["fallback"] = _ordered_sum(fallbacks)
        return out

    @torch.no_grad()
    def evaluate(self, batch: Batch) -> dict[str, float]:
        """The losses on a batch without a step (model in eval mode, statistics unchanged)."""
        was = self.model.training
        self.model.eval()
        try:
            return {k: float(v) for k, v in self.losses(batch).items()}
        finally:
            self.model.train(was)

    # -- checkpoints ----------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Model, optimizer, normalization statistics, update count and sampling RNG."""
        return {
            "model": self.model.state_dict(),
            "optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
            "stats": {k: v.state_dict() for k, v in self.stats.items()},
            "updates": self.updates,
            "generator": self._generator.get_state(),
        }

    def load_state_dict(self, state: Mapping) -> None:
        self.model.load_state_dict(state["model"])
        if self.optimizer is not None and state["optimizer"] is not None:
            self.optimizer.load_state_dict(state["optimizer"])
        for k, v in state["stats"].items():
            self.stats[k].load_state_dict(v)
        self.updates = int(state["updates"])
        generator = state["generator"].cpu()
        if generator.numel() == self._generator.get_state().numel():
            self._generator.set_state(generator)
        # else: saved on another kind of device (a CUDA generator's state does not fit a CPU
        # one): the subsampling draws restart from the learner's seed


def _ordered_sum(tensors: list[torch.Tensor]) -> torch.Tensor | None:
    """((t_0 + t_1) + t_2) + ...: a fixed order, so the sum's bits do not depend on threads;
    None for no tensors."""
    total = None
    for t in tensors:
        total = t if total is None else total + t
    return total


def normalized_mse(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean over joints of MSE_j / Var_j(target): 0 is perfect, 1 is predicting the mean."""
    err = ((pred - target) ** 2).mean(0)
    var = target.var(0, unbiased=False).clamp(min=1e-12)
    return float((err / var).mean())


def relative_frobenius(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean over samples of ||pred - target||_F / ||target||_F for (B, n, n) matrices."""
    num = torch.linalg.matrix_norm(pred - target)
    return float((num / torch.linalg.matrix_norm(target)).mean())


__all__ = [
    "DynamicsLearner",
    "LearnerConfig",
    "RunningMoments",
    "cosine_lr",
    "normalized_mse",
    "pretrain_learner_config",
    "relative_frobenius",
]
