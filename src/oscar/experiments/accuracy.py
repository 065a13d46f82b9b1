"""The dynamics model a controller acts on, against MuJoCo, on the states its policy visits.

For a trained run whose controller reads a model (OSCAR's learned one, osc_nominal's nominal
one), the deterministic policy runs `steps` policy steps on a distribution, and at every step

    H_rel_err      ||H_hat(q) - M(q)||_F / ||M(q)||_F          at the step's start state, the
    gravity_err_nm mean_j |g_hat_j(q) - g_j(q)|  (N m)          model conditioned on the history
                                                                the controller sees
    torque_nmse    mean_j MSE_j / Var_j(tau)  of  tau_hat = H_hat qdd + c_hat + g_hat  against
                   the applied torque tau, on the env's dynamics samples (q, qd at the step's
                   end or midpoint, as the run's samples hold them: `EnvConfig.sample_state`;
                   qdd its acceleration estimate, the history before it: what the learner
                   trains on), clean samples only (`DynamicsSample.clean`)

with M and g MuJoCo's (armature, randomized offsets and payload included). The paper could not
report these numbers; they tell whether a controller's failures come from its model.

`python -m oscar.experiments.accuracy RUN --distribution zero_shot --out FILE` writes the
numbers as JSON (the grid's accuracy cells run exactly that).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import tyro

from oscar.dynamics.learner import normalized_mse


def model_accuracy(
    run: str | Path, distribution: str = "train", steps: int = 300, num_envs: int = 4
) -> dict[str, Any]:
    """The model's errors against MuJoCo on `steps` x `num_envs` states of the run's
    deterministic policy (see the module docstring)."""
    from oscar.rl.evaluate import inference_policy
    from oscar.rl.runner import build_run
    from oscar.rl.runs import RunError, latest_checkpoint, load_config
    from oscar.tasks import distributions

    run_dir = Path(run)
    cfg = load_config(run_dir)
    if distribution not in distributions(cfg.task):
        raise RunError(
            f"unknown distribution {distribution!r} of task {cfg.task!r}; valid: "
            f"{list(distributions(cfg.task))}"
        )
    if steps < 1 or num_envs < 1:
        raise ValueError("steps and num_envs must be at least 1")
    path = latest_checkpoint(run_dir)
    torch.manual_seed(cfg.seed)
    setup = build_run(cfg, num_envs=num_envs, distribution=distribution)
    env = setup.env
    model = env.dynamics
    if model is None:
        raise RunError(f"{run_dir} is a {cfg.controller} run: its controller reads no model")
    policy = inference_policy(setup, cfg, path)  # the clipped action mean
    h_err, g_err, tau_hat, tau = [], [], [], []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            be = env.backend
            q = be.q.clone()
            model.condition(env.history.window)
            mass, grav = model.mass_matrix(q), model.gravity(q)
            true_mass = be.mass_matrix
            h_err.append(
                torch.linalg.matrix_norm(mass - true_mass) / torch.linalg.matrix_norm(true_mass)
            )
            g_err.append((grav - be.gravity).abs().mean(-1))
            obs, _, _, _ = env.step(policy(obs))
            s = env.dynamics_sample
            keep = s.clean.bool()  # the motion the rigid-body model is meant to explain
            if not keep.any():
                continue
            sq, sqd = s.q.double(), s.qd.double()
            model.condition(s.history)
            bias = model.coriolis(sq, sqd) + model.gravity(sq)
            pred = (model.mass_matrix(sq) @ s.qdd.double().unsqueeze(-1)).squeeze(-1) + bias
            tau_hat.append(pred[keep])
            tau.append(s.tau.double()[keep])
    h, g = torch.cat(h_err), torch.cat(g_err)
    out: dict[str, Any] = {
        "distribution": distribution,
        "controller": cfg.controller,
        "checkpoint": path.name,
        "states": int(h.numel()),
        "H_rel_err": float(h.mean()),
        "gravity_err_nm": float(g.mean()),
        "torque_samples": sum(int(t.shape[0]) for t in tau),
        "torque_nmse": normalized_mse(torch.cat(tau_hat), torch.cat(tau)) if tau else float("nan"),
    }
    return out


@dataclass
class AccuracyArgs:
    """Measure a run's dynamics model against MuJoCo on its policy's states; prints the numbers
    as JSON and writes them to --out if given."""

    run: tyro.conf.Positional[str]
    """The trained run's directory."""
    distribution: str = "train"
    """The distribution to run the policy on."""
    steps: int = 300
    """Policy steps per env."""
    num_envs: int = 4
    """Parallel envs."""
    out: str | None = None
    """A JSON file to write the numbers to."""


def main(argv: list[str] | None = None) -> None:
    """The command line (`python -m oscar.experiments.accuracy`); user errors print one line
    and exit 2, as the `oscar` command."""
    import sys

    from oscar.files import write_json

    args = tyro.cli(AccuracyArgs, args=argv)
    try:
        result = model_accuracy(args.run, args.distribution, args.steps, args.num_envs)
    except ValueError as err:
        print(f"oscar: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.out is not None:
        write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
