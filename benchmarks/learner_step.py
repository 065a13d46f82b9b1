"""Where the time of one online dynamics step goes, and how exact the derivative methods are.

The OSCAR model (the `oscar` variant: frozen base, multiplicative residual, extrinsics encoder)
as the quick preset trains it in the task phase: a random 512 of a 1024-sample minibatch,
normalized losses, on one torch thread. Three tables:

- derivative methods (`DynamicsModelConfig.derivatives`) at the env step's batch (256 states):
  the milliseconds of `model.dynamics` (H, c, g: what OSCAR's controller reads each step), and
  the largest relative error of each method's Coriolis vector against the full-derivative
  ("lagrangian": dH/dq along all n directions) one, max over states of |c - c_ref| / |c_ref|,
  in float32. The default, "tangent", is the Jacobian-vector-product path: one forward-mode
  tangent along qd (Hdot) and one reverse pass (d(qd^T H qd)/dq and g);
- the learner step's parts (medians over steps, ms): drawing the subset, the normalization
  statistics, the encoder over the history windows, the model's prediction (inverse torque,
  forward acceleration and energy rate, with their derivatives), the losses, the backward
  pass, the gradient clip and Adam; then whole steps with `LearnerConfig.shards` 1 and 2;
- the forward model's solve H^-1 (tau - c - g) at the learner's batch, forward and backward:
  batched LU (`torch.linalg.solve_ex`, the model's) against batched LAPACK Cholesky.

    python benchmarks/learner_step.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections import defaultdict
from collections.abc import Callable

import torch

from oscar.dynamics.learner import DynamicsLearner, LearnerConfig
from oscar.dynamics.model import DERIVATIVE_METHODS, DynamicsModel, model_variant

MINIBATCH, SAMPLES, ENVS = 1024, 512, 256
"""PPO minibatch (the quick preset's task phase: 256 envs x 16 steps / 4), the learner's subset
of it (`QUICK_DYNAMICS_SAMPLES`), envs of an env step."""


def _model(derivatives: str = "tangent", seed: int = 0) -> DynamicsModel:
    torch.manual_seed(seed)
    model = DynamicsModel(model_variant("oscar", derivatives=derivatives))
    with torch.no_grad():  # a residual away from identity, so that its terms are exercised
        for p in model.residual.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return model


def _states(n: int, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "q": 2.0 * torch.rand(n, 7, generator=g) - 1.0,
        "qd": 2.0 * torch.randn(n, 7, generator=g),
        "qdd": 10.0 * torch.randn(n, 7, generator=g),
        "tau": 10.0 * torch.randn(n, 7, generator=g),
        "history": torch.randn(n, 25, 28, generator=g),
    }


def _ms(fn: Callable[[], object], reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def coriolis_errors(num_states: int = 1024, seed: int = 0) -> dict[str, float]:
    """Max over states of |c - c_lagrangian| / |c_lagrangian| for each derivative method, in
    float32 (the same model weights in every method)."""
    models = {m: _model(m) for m in DERIVATIVE_METHODS}
    for model in models.values():
        model.load_state_dict(models["lagrangian"].state_dict())
    s = _states(num_states, seed)
    with torch.no_grad():
        z = models["lagrangian"].encode(s["history"])
        ref = models["lagrangian"].coriolis(s["q"], s["qd"], z)
    out = {}
    for method, model in models.items():
        with torch.no_grad() if method != "autograd" else torch.enable_grad():
            c = model.coriolis(s["q"], s["qd"], z).detach()
        out[method] = float(((c - ref).norm(dim=-1) / ref.norm(dim=-1)).max())
    return out


def derivative_table(reps: int) -> dict[str, tuple[float, float]]:
    """(ms of `dynamics` at ENVS states, Coriolis error) per derivative method."""
    errors = coriolis_errors()
    s = _states(ENVS, 1)
    out = {}
    for method in DERIVATIVE_METHODS:
        model = _model(method)
        with torch.no_grad():
            z = model.encode(s["history"])

        def run(model: DynamicsModel = model, z: torch.Tensor = z) -> None:
            if model.derivatives == "autograd":
                model.dynamics(s["q"], s["qd"], z)
            else:
                with torch.no_grad():
                    model.dynamics(s["q"], s["qd"], z)

        out[method] = (_ms(run, reps), errors[method])
    return out


def learner_parts(steps: int) -> dict[str, float]:
    """Median ms of each part of `DynamicsLearner._step` (one shard), spelled out here."""
    learner = DynamicsLearner(_model(), LearnerConfig(normalize_joints=True, max_samples=SAMPLES))
    model, batch = learner.model, _states(MINIBATCH, 2)
    acc: dict[str, list[float]] = defaultdict(list)
    for step in range(steps + 2):
        marks = [time.perf_counter()]
        b = learner._batch(batch)
        valid = learner.valid_mask(b)
        marks.append(time.perf_counter())
        _, _, scales = learner._prepare(b, update_stats=True)
        marks.append(time.perf_counter())
        z = model.encode(b["history"])
        marks.append(time.perf_counter())
        pred = model.predict(b["q"], b["qd"], b["qdd"], b["tau"], z)
        marks.append(time.perf_counter())
        count = valid.float().sum()
        loss = (
            ((pred.tau - b["tau"]) ** 2 / scales[0]).sum() / count
            + ((pred.qdd - b["qdd"]) ** 2 / scales[1]).sum() / count
            + ((pred.power - (b["qd"] * b["tau"]).sum(-1)) ** 2 / scales[2]).sum() / count
        )
        marks.append(time.perf_counter())
        learner.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        marks.append(time.perf_counter())
        torch.nn.utils.clip_grad_norm_(learner.params, 2.0)
        marks.append(time.perf_counter())
        learner.optimizer.step()
        marks.append(time.perf_counter())
        if step >= 2:  # after a warm-up
            names = (
                "subset",
                "statistics",
                "encoder",
                "predict",
                "losses",
                "backward",
                "clip",
                "adam",
            )
            for name, a, b_ in zip(names, marks, marks[1:], strict=False):
                acc[name].append(1e3 * (b_ - a))
    return {name: statistics.median(v) for name, v in acc.items()}


def learner_steps(steps: int, rounds: int) -> dict[int, float]:
    """Median ms of a whole `DynamicsLearner.update` with 1 and 2 shards, interleaved."""
    batch = _states(MINIBATCH, 2)
    learners = {
        shards: DynamicsLearner(
            _model(), LearnerConfig(normalize_joints=True, max_samples=SAMPLES, shards=shards)
        )
        for shards in (1, 2)
    }
    times: dict[int, list[float]] = {s: [] for s in learners}
    for _ in range(rounds):
        for shards, learner in learners.items():
            times[shards].append(_ms(lambda learner=learner: learner.update(batch), steps))
    return {s: statistics.median(t) for s, t in times.items()}


def solve_table(reps: int) -> dict[str, float]:
    """Forward and backward ms of H^-1 r at SAMPLES SPD matrices, LU and Cholesky."""
    g = torch.Generator().manual_seed(3)
    a = torch.randn(SAMPLES, 7, 7, generator=g)
    H0, r0 = a @ a.mT + 0.1 * torch.eye(7), torch.randn(SAMPLES, 7, generator=g)

    def lu() -> None:
        H, r = H0.clone().requires_grad_(True), r0.clone().requires_grad_(True)
        torch.linalg.solve_ex(H, r)[0].square().sum().backward()

    def cholesky() -> None:
        H, r = H0.clone().requires_grad_(True), r0.clone().requires_grad_(True)
        chol = torch.linalg.cholesky_ex(H).L
        torch.cholesky_solve(r.unsqueeze(-1), chol).square().sum().backward()

    return {"LU (solve_ex)": _ms(lu, reps), "Cholesky (LAPACK)": _ms(cholesky, reps)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the env step and the quick preset's update run
    reps = 10 if args.quick else 40
    load = "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    print(f"OSCAR model, one torch thread, CPUs {os.cpu_count()}; {load} (start)")

    deriv = derivative_table(reps)
    print(f"\nmodel.dynamics at {ENVS} states, Coriolis against the full-derivative path (float32)")
    print(f"{'method':>12}{'ms':>9}{'max rel err':>14}")
    for method, (ms, err) in deriv.items():
        print(f"{method:>12}{ms:>9.2f}{err:>14.2e}")

    parts = learner_parts(reps)
    whole = learner_steps(reps, 3 if args.quick else 5)
    print(f"\nlearner step, {SAMPLES} of {MINIBATCH} samples, median ms")
    for name, ms in parts.items():
        print(f"{name:>12}{ms:>9.2f}")
    print(f"{'sum':>12}{sum(parts.values()):>9.2f}")
    for shards, ms in whole.items():
        print(f"{f'update, {shards} shard' + ('s' if shards > 1 else ''):>20}{ms:>9.2f}")

    solves = solve_table(reps * 5)
    print(f"\nH^-1 r at {SAMPLES} 7x7 SPD matrices, forward + backward, ms")
    for name, ms in solves.items():
        print(f"{name:>20}{ms:>9.3f}")
    print("load average {:.2f} {:.2f} {:.2f} (end)".format(*os.getloadavg()))

    headlines = {
        "coriolis_jvp_max_rel_err": deriv["tangent"][1],
        "dynamics_tangent_ms": deriv["tangent"][0],
        "dynamics_lagrangian_ms": deriv["lagrangian"][0],
        "learner_step_ms": whole[1],
        "learner_step_2_shards_ms": whole[2],
        "learner_encoder_share": (parts["encoder"]) / sum(parts.values()),
        "solve_cholesky_vs_lu": solves["Cholesky (LAPACK)"] / solves["LU (solve_ex)"],
    }
    for key, value in headlines.items():
        print(f"{key} = {value:.3g}")


if __name__ == "__main__":
    main()
