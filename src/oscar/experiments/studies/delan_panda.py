"""Learned dynamics: accuracy on a closed-form arm and on the MuJoCo Panda, and speed.

1. Two-link arm: the DeLaN base (default 3 x 128) trained on random states of the textbook
   planar arm; torque nMSE and relative Frobenius error of H on held-out states.
2. Panda, no payload: random-motion trajectories (gravity compensation + a joint PD toward
   random targets that change every 0.5-1 s + smooth acceleration noise, all scaled by the true
   mass matrix, clipped to the torque limits), one sample per 20 ms policy step: (q, qd, qdd
   estimate, torque applied during the step). The base is fitted offline (`oscar.dynamics.fit`,
   the stock pretraining settings with the Panda's velocity limit) for a bounded time on
   some envs and evaluated on held-out envs against MuJoCo: torque nMSE, H against the arm block
   of M (mj_fullM), gravity error in N m, Coriolis and forward-dynamics error. The training
   target is the EMA finite-difference estimate (the pipeline's, `--target ema`) or MuJoCo's
   own acceleration (`--target true`); evaluation always uses MuJoCo's acceleration. The
   estimate's own error is reported too.
3. Panda, randomized payload (0.1-2 kg, log-uniform, per env): the frozen payload-free base
   alone, then base + residual (+ extrinsics over the 25-step history) variants trained on the
   payload data for a bounded time, on held-out payload envs.
4. Speed: a no-grad forward pass (H, c, g) at batch 2048 and one learner update at batch 16384,
   for each derivative method, at 1 and 2 torch threads (interleaved repeats, best of).

The true acceleration of a sample is M^-1 (tau - qfrc_bias) at the end state with the torque
held during the step: exact with no joint damping, friction or active constraints, so samples
in contact or at a joint limit are masked (and the identity is checked against mj_forward).

    python -m oscar.experiments.studies.delan_panda [--quick] [--minutes M] [--target ema|true]
        [--json PATH]

Headline figures are printed last, one per line as `key = value`.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from oscar.dynamics.acceleration import AccelerationEstimator
from oscar.dynamics.delan import DelanConfig
from oscar.dynamics.extrinsics import DEFAULT_HISTORY_LENGTH, HistoryBuffer
from oscar.dynamics.fit import FitConfig, fit
from oscar.dynamics.learner import (
    DynamicsLearner,
    LearnerConfig,
    normalized_mse,
    pretrain_learner_config,
    relative_frobenius,
)
from oscar.dynamics.model import (
    DERIVATIVE_METHODS,
    DynamicsModel,
    DynamicsModelConfig,
    model_variant,
)
from oscar.dynamics.residual import ResidualConfig
from oscar.dynamics.twolink import TwoLinkArm
from oscar.robot.panda import (
    DEFAULT_QPOS,
    JOINT_LOWER,
    JOINT_UPPER,
    LINK_NAMES,
    TORQUE_LIMIT,
    VELOCITY_LIMIT,
    build_panda,
)
from oscar.robot.payloads import attach_weight
from oscar.sim.mujoco_cpu import MujocoCpuBackend

DT = 0.02  # s, policy step: 4 substeps of 5 ms
HISTORY = DEFAULT_HISTORY_LENGTH  # steps in the history windows (the encoder's default)
PANDA_LIMIT = tuple(VELOCITY_LIMIT.tolist())  # rad/s, the learners' velocity mask


def log(msg: str) -> None:
    print(msg, flush=True)


# -- data -------------------------------------------------------------------------------------
@dataclass
class Trajectories:
    """E envs x S steps of samples; per-sample tensors flattened env-major to (E * S, ...)."""

    q: torch.Tensor  # (N, 7) rad, state at the end of the step
    qd: torch.Tensor  # (N, 7) rad/s
    qdd_ema: torch.Tensor  # (N, 7) rad/s^2, EMA finite-difference estimate
    qdd_fd: torch.Tensor  # (N, 7) rad/s^2, plain finite difference over the step
    qdd: torch.Tensor  # (N, 7) rad/s^2, MuJoCo's acceleration at the end state
    tau: torch.Tensor  # (N, 7) N m, torque held during the step
    H: torch.Tensor  # (N, 7, 7) kg m^2, arm block of MuJoCo's M
    g: torch.Tensor  # (N, 7) N m, gravity torques
    bias: torch.Tensor  # (N, 7) N m, qfrc_bias
    valid: torch.Tensor  # (N,) bool: no contact, inside the limits, settled after a reset
    features: torch.Tensor  # (E, S, 28) history step features, from HistoryBuffer
    env: torch.Tensor  # (N,) env of each sample
    step: torch.Tensor  # (N,) step of each sample
    mass: torch.Tensor  # (E,) kg payload mass (0 without payload)

    def __len__(self) -> int:
        return self.q.shape[0]

    def windows(self, idx: torch.Tensor) -> torch.Tensor:
        """(B, 25, 28) history windows of samples idx: steps s-24 .. s (zero before 0)."""
        e, s = self.env[idx], self.step[idx]
        k = s.unsqueeze(-1) - HISTORY + 1 + torch.arange(HISTORY)
        w = self.features[e.unsqueeze(-1), k.clamp(min=0)]
        return torch.where((k >= 0).unsqueeze(-1), w, torch.zeros_like(w))

    def batch(self, idx: torch.Tensor, target: str, history: bool) -> dict[str, torch.Tensor]:
        qdd = {"ema": self.qdd_ema, "true": self.qdd}[target]
        b = {
            "q": self.q[idx],
            "qd": self.qd[idx],
            "qdd": qdd[idx],
            "tau": self.tau[idx],
            "mask": self.valid[idx],
        }
        if history:
            b["history"] = self.windows(idx)
        return b


class ValidSamples:
    """The valid samples of `Trajectories` as a dataset for `fit`: learner batches with the
    training target `target` ("ema" or "true") and, if `history`, the history windows."""

    def __init__(self, data: Trajectories, target: str, history: bool):
        self.data, self.target, self.history = data, target, history
        self.pool = torch.nonzero(data.valid).squeeze(-1)

    def __len__(self) -> int:
        return self.pool.numel()

    def __getitem__(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.data.batch(self.pool[idx], self.target, self.history)


class RandomMotion:
    """Gravity compensation + mass-matrix-scaled joint PD toward random targets + OU noise."""

    def __init__(self, n: int, rng: np.random.Generator, omega=4.0, noise=2.0, tc=0.3):
        span = JOINT_UPPER - JOINT_LOWER
        self.lo, self.hi = JOINT_LOWER + 0.15 * span, JOINT_UPPER - 0.15 * span
        self.rng, self.n, self.omega, self.sigma, self.tc = rng, n, omega, noise, tc
        self.target = torch.from_numpy(rng.uniform(self.lo, self.hi, (n, 7)))
        self.countdown = rng.uniform(0.5, 1.0, n) / DT
        self.noise = torch.zeros(n, 7, dtype=torch.float64)
        self.limit = torch.from_numpy(TORQUE_LIMIT)

    def poses(self, n: int) -> torch.Tensor:
        return torch.from_numpy(self.rng.uniform(self.lo, self.hi, (n, 7)))

    def torque(self, be: MujocoCpuBackend) -> torch.Tensor:
        self.countdown -= 1
        new = self.countdown <= 0
        if new.any():
            k = int(new.sum())
            self.target[torch.from_numpy(new)] = self.poses(k)
            self.countdown[new] = self.rng.uniform(0.5, 1.0, k) / DT
        a = DT / self.tc
        white = torch.from_numpy(self.rng.standard_normal((self.n, 7)))
        self.noise = (1 - a) * self.noise + math.sqrt(2 * a) * self.sigma * white
        err = (self.target - be.q).clamp(-0.5, 0.5)
        acc = self.omega**2 * err - 2.0 * self.omega * be.qd + self.noise  # rad/s^2
        tau = be.gravity + (be.mass_matrix @ acc.unsqueeze(-1)).squeeze(-1)
        return torch.maximum(torch.minimum(tau, self.limit), -self.limit)


def collect(envs: int, steps: int, seed: int, payload: bool) -> tuple[Trajectories, dict]:
    """Roll out random motion in `envs` Panda envs for `steps` policy steps."""
    rng = np.random.default_rng(seed)
    spec = build_panda()
    bodies = list(LINK_NAMES[1:])
    if payload:
        attach_weight(spec, shape="box", size=(0.0275, 0.0275, 0.02), mass=0.5)
        bodies.append("weight")
    be = MujocoCpuBackend(
        spec,
        envs,
        ee_site="ee",
        contact_bodies=bodies,
        home_qpos=DEFAULT_QPOS["pretrain"],
        nthread=1,
    )
    ids = torch.arange(envs)
    mass = torch.zeros(envs, dtype=torch.float64)
    if payload:
        mass = torch.from_numpy(np.exp(rng.uniform(math.log(0.1), math.log(2.0), envs)))
        be.set_body_mass(ids, "weight", mass)
        be.commit_model(ids)
    motion = RandomMotion(envs, rng)
    be.reset(ids, motion.poses(envs))
    est = AccelerationEstimator(envs, 7, dt=DT, smoothing=0.5)
    est.reset(None, be.qd.clone())
    hist = HistoryBuffer(envs, HISTORY, TORQUE_LIMIT, dtype=torch.float32)
    lower, upper = torch.from_numpy(JOINT_LOWER), torch.from_numpy(JOINT_UPPER)
    keys = ("q", "qd", "qdd_ema", "qdd_fd", "qdd", "tau", "H", "g", "bias", "valid", "features")
    rec: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
    snapshots = {}
    settled = torch.zeros(envs, dtype=torch.long)
    start = time.perf_counter()
    for s in range(steps):
        tau = motion.torque(be)
        hist.push(be.q.float(), be.qd.float(), tau.float())
        rec["features"].append(hist.window[:, -1].clone())
        if s in (HISTORY + 3, steps - 1):
            snapshots[s] = hist.window.clone()
        qd_prev = be.qd.clone()
        be.step(tau, 4)
        qd = be.qd.clone()
        if be.diverged.any():  # reset envs: restart the estimate and the history
            bad = torch.nonzero(be.diverged).squeeze(-1)
            est.reset(bad, qd[bad])
            hist.reset(bad)
            settled[bad] = -HISTORY
        rec["qdd_ema"].append(est.update(qd))
        rec["qdd_fd"].append((qd - qd_prev) / DT)
        rec["qdd"].append(torch.linalg.solve(be.mass_matrix, tau - be.bias))
        contact = torch.stack([be.contact_force(b).norm(dim=-1) for b in bodies], -1).amax(-1)
        inside = ((be.q > lower + 1e-3) & (be.q < upper - 1e-3)).all(-1)
        settled += 1
        rec["valid"].append((contact == 0) & inside & (settled >= 2) & (est.steps >= 2))
        for k, v in (
            ("q", be.q),
            ("qd", qd),
            ("tau", tau),
            ("H", be.mass_matrix),
            ("g", be.gravity),
            ("bias", be.bias),
        ):
            rec[k].append(v.clone())
    elapsed = time.perf_counter() - start
    # the acceleration identity against MuJoCo's own forward dynamics, at the final states
    identity = 0.0
    for i in range(envs):
        m, d = be.env_model(i), be.env_data(i)
        d.ctrl[:7] = tau[i].numpy()
        mujoco.mj_forward(m, d)
        if d.nefc == 0:
            identity = max(identity, float(np.abs(d.qacc[:7] - rec["qdd"][-1][i].numpy()).max()))
    data = {k: torch.stack(v, 1) for k, v in rec.items()}  # (E, S, ...)
    flat = {k: v.flatten(0, 1) for k, v in data.items() if k != "features"}
    env, step = torch.meshgrid(torch.arange(envs), torch.arange(steps), indexing="ij")
    traj = Trajectories(
        **{k: v.float() if v.is_floating_point() else v for k, v in flat.items()},
        features=data["features"],
        env=env.flatten(),
        step=step.flatten(),
        mass=mass,
    )
    # the gathered windows equal what the buffer held at that step
    for s, snap in snapshots.items():
        idx = torch.arange(envs) * steps + s
        assert torch.equal(traj.windows(idx), snap), "history window gather mismatch"
    info = {
        "seconds": elapsed,
        "identity_err": identity,
        "diverged": be.num_diverged_total,
        "valid": float(traj.valid.float().mean()),
    }
    return traj, info


def acceleration_report(d: Trajectories) -> dict[str, float]:
    """Errors of the estimates against MuJoCo's acceleration (valid samples)."""
    v = d.valid
    out = {}
    for name, est in (("ema", d.qdd_ema), ("fd", d.qdd_fd)):
        err = est[v] - d.qdd[v]
        out[f"{name}_rms"] = float(err.pow(2).mean().sqrt())
        out[f"{name}_nmse"] = normalized_mse(est[v], d.qdd[v])
        tau = (d.H[v] @ est[v].unsqueeze(-1)).squeeze(-1) + d.bias[v]  # exact model, this input
        out[f"{name}_torque_nmse"] = normalized_mse(tau, d.tau[v])
    out["true_rms"] = float(d.qdd[v].pow(2).mean().sqrt())
    return out


# -- training and evaluation ------------------------------------------------------------------
def train(model, learner_cfg, data, seconds, target, batch_size, seed, eval_fn=None, label=""):
    """A time-bounded `fit` on the valid samples (cosine learning rate over the time budget),
    with the held-out error logged every minute; returns the steps taken."""
    next_log = [60.0]

    def report(steps: int, elapsed: float, out: dict[str, float]) -> None:
        if eval_fn is not None and elapsed > next_log[0]:
            log(
                f"  {label} {elapsed:5.0f}s step {steps:6d} loss {out['loss']:.3g} "
                f"held-out torque nMSE {eval_fn(model)['torque_nmse']:.2e}"
            )
            next_log[0] += 60.0

    dataset = ValidSamples(data, target, model.uses_extrinsics)
    budget = FitConfig(seconds=seconds, batch_size=batch_size, seed=seed)
    return fit(model, dataset, budget, learner_cfg, callback=report).steps


@torch.no_grad()
def evaluate(model: DynamicsModel, d: Trajectories, max_n: int = 20000) -> dict[str, float]:
    """Held-out errors against MuJoCo, on valid samples under the velocity limit."""
    keep = d.valid & (d.qd.abs() <= torch.from_numpy(VELOCITY_LIMIT).float()).all(-1)
    idx = torch.nonzero(keep).squeeze(-1)[:max_n]
    model.eval()
    z = model.encode(d.windows(idx)) if model.uses_extrinsics else None
    q, qd, qdd, tau = d.q[idx], d.qd[idx], d.qdd[idx], d.tau[idx]
    terms = model.dynamics(q, qd, z)
    tau_hat = (terms.H @ qdd.unsqueeze(-1)).squeeze(-1) + terms.c + terms.g
    tau_ema = (terms.H @ d.qdd_ema[idx].unsqueeze(-1)).squeeze(-1) + terms.c + terms.g
    qdd_hat = model(q, qd, tau, z)
    g_err = terms.g - d.g[idx]
    c_true = d.bias[idx] - d.g[idx]
    return {
        "torque_nmse": normalized_mse(tau_hat, tau),
        "torque_nmse_ema": normalized_mse(tau_ema, tau),
        "H_rel_err": relative_frobenius(terms.H, d.H[idx]),
        "gravity_rms_nm": float(g_err.pow(2).mean().sqrt()),
        "gravity_max_nm": float(g_err.abs().max()),
        "coriolis_nmse": normalized_mse(terms.c, c_true),
        "forward_nmse": normalized_mse(qdd_hat, qdd),
        "forward_rms": float((qdd_hat - qdd).pow(2).mean().sqrt()),
        "n": int(idx.numel()),
    }


def two_link(steps: int, seed: int) -> dict[str, float]:
    arm = TwoLinkArm()
    g = torch.Generator().manual_seed(seed)
    train_set, test = arm.sample(50000, g), arm.sample(5000, g)
    torch.manual_seed(seed)
    model = DynamicsModel(DynamicsModelConfig(num_joints=2, base=DelanConfig()))
    start = time.perf_counter()
    # the cosine from 2e-3 to 2e-5 over the steps, no gradient clipping
    fit(
        model,
        train_set,
        FitConfig(steps=steps, batch_size=512, seed=seed),
        LearnerConfig(lr=2e-3, max_grad_norm=0),
    )
    q, qd, qdd = test["q"], test["qd"], test["qdd"]
    with torch.no_grad():
        terms = model.dynamics(q, qd)
        tau = model.inverse(q, qd, qdd)
    qq, qqd = q.double(), qd.double()
    return {
        "torque_nmse": normalized_mse(tau, test["tau"]),
        "H_rel_err": relative_frobenius(terms.H, arm.mass_matrix(qq).float()),
        "gravity_nmse": normalized_mse(terms.g, arm.gravity(qq).float()),
        "coriolis_nmse": normalized_mse(terms.c, arm.coriolis(qq, qqd).float()),
        "seconds": time.perf_counter() - start,
        "steps": steps,
    }


# -- speed ------------------------------------------------------------------------------------
def speed(repeats: int, compiled: bool) -> dict[str, float]:
    """ms per no-grad (H, c, g) at 2048 and per learner update at 16384, best of repeats."""
    g = torch.Generator().manual_seed(0)

    def states(b):
        q = torch.from_numpy(np.random.default_rng(0).uniform(JOINT_LOWER, JOINT_UPPER, (b, 7)))
        return q.float(), torch.randn(b, 7, generator=g), torch.randn(b, 7, generator=g)

    q2, qd2, _ = states(2048)
    q16, qd16, qdd16 = states(16384)
    batch = {"q": q16, "qd": qd16, "qdd": qdd16, "tau": 10 * torch.randn(16384, 7, generator=g)}
    torch.manual_seed(0)
    base = DynamicsModel(model_variant("base"))
    osc = DynamicsModel(model_variant("oscar"))
    hist16 = torch.randn(16384, HISTORY, 28, generator=g)
    z2 = osc.encode(torch.randn(2048, HISTORY, 28, generator=g)).detach()
    panda = LearnerConfig(velocity_limit=PANDA_LIMIT)
    learners = {"base": DynamicsLearner(base, panda), "oscar": DynamicsLearner(osc, panda)}
    cases = [(f"{m}", m, "base") for m in DERIVATIVE_METHODS]
    cases.append(("tangent oscar", "tangent", "oscar"))
    if compiled:  # the same base model, its loss through torch.compile (compiled in warm-up)
        compiled = LearnerConfig(velocity_limit=PANDA_LIMIT, compile=True)
        learners["compiled"] = DynamicsLearner(base, compiled)
        cases.append(("tangent compiled", "tangent", "compiled"))
    results: dict[str, list[float]] = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for rep in range(repeats + 1):  # interleaved; the first round warms up
            for name, method, kind in cases:
                model = osc if kind == "oscar" else base
                model.derivatives = method
                z = z2 if kind == "oscar" else None
                with torch.no_grad():
                    t = time.perf_counter()
                    model.dynamics(q2, qd2, z)
                    fwd = time.perf_counter() - t
                b = {**batch, "history": hist16} if kind == "oscar" else batch
                t = time.perf_counter()
                learners[kind].update(b)
                step = time.perf_counter() - t
                if rep and kind != "compiled":  # (its forward pass is the eager one)
                    results.setdefault(f"forward_ms_2048 {name} t{threads}", []).append(fwd)
                if rep:
                    results.setdefault(f"train_step_ms_16384 {name} t{threads}", []).append(step)
    torch.set_num_threads(1)
    base.derivatives = osc.derivatives = "tangent"
    return {k: 1e3 * min(v) for k, v in results.items()}


# -- main -------------------------------------------------------------------------------------
def table(title: str, rows: list[tuple[str, dict]], keys: list[str]) -> None:
    log(f"\n{title}")
    log("| variant | " + " | ".join(keys) + " |")
    log("|---|" + "---|" * len(keys))
    for name, r in rows:
        cells = [f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k]) for k in keys]
        log(f"| {name} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a run of a few minutes")
    parser.add_argument(
        "--minutes",
        type=float,
        default=10.0,
        help="minutes of base training; the residual variants share half as many",
    )
    parser.add_argument(
        "--target",
        choices=("ema", "true"),
        default="ema",
        help="training acceleration: the EMA estimate or MuJoCo's",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed-only", action="store_true", help="only the speed section")
    parser.add_argument("--json", type=str, default=None, help="write all results here")
    args = parser.parse_args()
    torch.set_num_threads(1)  # 2 shared cores: one thread is faster and steadier for training
    minutes = min(args.minutes, 1.0) if args.quick else args.minutes
    envs, steps, test_envs, test_steps = (8, 1500, 2, 1000) if args.quick else (32, 5000, 4, 2500)
    twolink_steps = 1500 if args.quick else 6000
    res_variants = ["oscar (mult free + z)"]
    if not args.quick:
        res_variants += ["mult psd + z", "additive + z", "mult free, no z", "no residual, finetune"]
    results: dict = {"args": vars(args)}
    if args.speed_only:
        for k, v in speed(2 if args.quick else 5, compiled=not args.quick).items():
            log(f"  {k:44s} {v:8.1f}")
        return

    log(f"== two-link arm: DeLaN 3x128, {twolink_steps} steps of 512")
    tl = two_link(twolink_steps, args.seed)
    results["twolink"] = tl
    log(
        f"  torque nMSE {tl['torque_nmse']:.2e}, H rel err {tl['H_rel_err']:.4f}, g nMSE "
        f"{tl['gravity_nmse']:.2e}, c nMSE {tl['coriolis_nmse']:.2e}, {tl['seconds']:.0f} s"
    )

    log(f"== Panda data: {envs} x {steps} train steps, {test_envs} x {test_steps} held-out")
    train_set, info = collect(envs, steps, args.seed, payload=False)
    test_set, _ = collect(test_envs, test_steps, args.seed + 100, payload=False)
    log(
        f"  collected in {info['seconds']:.1f} s, valid {info['valid']:.3f}, diverged "
        f"{info['diverged']}, |qacc - mj_forward| max {info['identity_err']:.1e}"
    )
    acc = acceleration_report(test_set)
    results["acceleration"] = acc
    table(
        "acceleration estimate vs MuJoCo's qacc (held-out, valid samples)",
        [
            ("EMA (alpha 1/2)", {k[4:]: v for k, v in acc.items() if k.startswith("ema")}),
            ("finite difference", {k[3:]: v for k, v in acc.items() if k.startswith("fd_")}),
        ],
        ["rms", "nmse", "torque_nmse"],
    )
    log(
        f"  (rms of the true qacc {acc['true_rms']:.2f} rad/s^2; torque_nmse: the exact model "
        f"fed the estimate)"
    )

    base_seconds = 60 * minutes
    log(f"== Panda base: training {base_seconds / 60:.1f} min on target '{args.target}'")
    torch.manual_seed(args.seed)
    base = DynamicsModel(model_variant("base"))
    cfg = pretrain_learner_config(velocity_limit=PANDA_LIMIT)
    n_steps = train(
        base,
        cfg,
        train_set,
        base_seconds,
        args.target,
        512,
        args.seed,
        lambda m: evaluate(m, test_set, 4000),
        "base",
    )
    panda = evaluate(base, test_set)
    panda["steps"] = n_steps
    results["panda_base"] = panda
    keys = [
        "torque_nmse",
        "torque_nmse_ema",
        "H_rel_err",
        "gravity_rms_nm",
        "gravity_max_nm",
        "coriolis_nmse",
        "forward_nmse",
        "forward_rms",
        "steps",
    ]
    table("Panda, no payload, held-out (errors vs MuJoCo)", [("DeLaN base", panda)], keys)

    log("== Panda with randomized payload (0.1-2 kg)")
    pay_train, _ = collect(envs, steps, args.seed + 1, payload=True)
    pay_test, _ = collect(test_envs, test_steps, args.seed + 101, payload=True)
    log(
        f"  payload masses train {pay_train.mass.numpy().round(2)}, held-out "
        f"{pay_test.mass.numpy().round(2)}"
    )
    rows = [("frozen base alone", {**evaluate(base, pay_test), "steps": 0})]
    res_seconds = 60 * minutes * 0.5 / len(res_variants)
    factories = {
        "oscar (mult free + z)": lambda: model_variant("oscar"),
        "mult psd + z": lambda: model_variant("oscar", residual_net=ResidualConfig(factor="psd")),
        "additive + z": lambda: model_variant("additive_residual"),
        "mult free, no z": lambda: model_variant("no_extrinsics"),
        "no residual, finetune": lambda: model_variant("no_residual_finetune"),
    }
    fallback = {}
    for name in res_variants:
        torch.manual_seed(args.seed + 1)
        model = DynamicsModel(factories[name]())
        model.load_base(base.state_dict())
        log(f"  training '{name}' for {res_seconds / 60:.1f} min")
        cfg = pretrain_learner_config(lr=3e-3, velocity_limit=PANDA_LIMIT)
        n = train(model, cfg, pay_train, res_seconds, args.target, 512, args.seed + 1)
        r = evaluate(model, pay_test)
        r["steps"] = n
        if model.residual is not None and model.residual.needs_check:
            fallback[name] = model.last_fallback_fraction
        rows.append((name, r))
    results["payload"] = dict(rows)
    table("Panda, randomized payload, held-out (errors vs MuJoCo)", rows, keys)
    for name, f in fallback.items():
        log(f"  '{name}': fraction of held-out samples whose free factor was dropped: {f:.4f}")

    log("== speed (ms, best of interleaved repeats)")
    sp = speed(2 if args.quick else 5, compiled=not args.quick)
    results["speed"] = sp
    for k, v in sp.items():
        log(f"  {k:44s} {v:8.1f}")

    oscar_row = dict(rows)["oscar (mult free + z)"]
    best = {
        "forward_ms_2048": min(sp["forward_ms_2048 tangent t1"], sp["forward_ms_2048 tangent t2"]),
        "train_step_ms_16384": min(
            sp["train_step_ms_16384 tangent t1"], sp["train_step_ms_16384 tangent t2"]
        ),
    }
    headline = {
        "twolink_torque_nmse": tl["torque_nmse"],
        "twolink_H_rel_err": tl["H_rel_err"],
        "panda_torque_nmse": panda["torque_nmse"],
        "panda_H_rel_err": panda["H_rel_err"],
        "panda_gravity_err_nm": panda["gravity_rms_nm"],
        "panda_residual_torque_nmse": oscar_row["torque_nmse"],
        **best,
    }
    results["headline"] = headline
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1, default=float)
    log("")
    for k, v in headline.items():
        log(f"{k} = {v:.4g}")


if __name__ == "__main__":
    main()
