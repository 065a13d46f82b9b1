"""What a variable-impedance policy does with its gains, on the train and zero-shot states.

For every finished train run of the operational-space controllers with variable impedance (OSC,
OSCAR and its variants, osc_nominal) in a grid directory, the deterministic policy runs `steps`
policy steps on each distribution, and at every step the controller's current gains are read
(`OSCController.kp`, `.kd`; the command's last 12 dimensions mapped to kp in [10, 300] 1/s^2 and
zeta in [0, 2]):

    kp_pos, kp_rot     mean stiffness of the translational / rotational axes (1/s^2)
    zeta_pos, zeta_rot mean damping ratio zeta = kd / (2 sqrt(kp)) of those axes
    kp_pos_spread      std of the translational stiffness over envs, steps and axes: how much
                       the policy modulates it
    kp_pos_at_max      fraction of translational (env, step, axis) entries within 5 % of the
                       range's top: a policy asking for all the stiffness it can get

A policy that answers a heavier payload by stiffening (kp up, zeta up) is compensating with
impedance what its model does not know; one whose gains do not change between distributions
relies on the model. Tracking the same goal with a heavier load and the same gains costs error
in proportion to the model's error in the payload's direction.

    python -m oscar.experiments.studies.impedance GRID_OR_RUN ... [--task trace] [--steps 300]
        [--num-envs 4] [--json PATH] [--markdown PATH]

Prints a table per controller and distribution (mean +- std over seeds), then headline figures,
one per line as `key = value`.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

import torch

VARIABLE = ("osc", "oscar", "osc_nominal")
"""Registered controllers whose policy chooses its impedance (VICES)."""
DISTRIBUTIONS = ("train", "zero_shot")
TOP = 0.05
"""Fraction of the kp range below its top counted as "at max"."""


def gains_on_run(
    run: str | Path, distribution: str, steps: int = 300, num_envs: int = 4, seed: int = 0
) -> dict[str, float]:
    """The gains the run's deterministic policy holds over `steps` x `num_envs` policy steps
    of `distribution` (module docstring's keys)."""
    from oscar.rl.evaluate import inference_policy
    from oscar.rl.runner import build_run
    from oscar.rl.runs import load_checkpoint, load_config

    run_dir = Path(run)
    cfg = load_config(run_dir)
    torch.manual_seed(seed)
    setup = build_run(cfg, num_envs=num_envs, distribution=distribution)
    env = setup.env
    ctrl = env.controller
    if getattr(getattr(ctrl, "config", None), "impedance", None) != "variable":
        raise ValueError(f"{run_dir} is a {cfg.controller} run: its policy sets no impedance")
    found = load_checkpoint(run_dir)
    assert found is not None
    policy = inference_policy(setup, cfg, found[0])
    top = ctrl.config.kp_range[1] - TOP * (ctrl.config.kp_range[1] - ctrl.config.kp_range[0])
    kp, zeta = [], []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            obs, _, _, _ = env.step(policy(obs))
            k = ctrl.kp.double()
            kp.append(k.clone())
            zeta.append(ctrl.kd.double() / (2.0 * k.clamp_min(1e-9).sqrt()))
    k, z = torch.cat(kp), torch.cat(zeta)  # (steps * N, 6)
    return {
        "kp_pos": float(k[:, :3].mean()),
        "kp_pos_spread": float(k[:, :3].std()),
        "kp_rot": float(k[:, 3:].mean()),
        "zeta_pos": float(z[:, :3].mean()),
        "zeta_rot": float(z[:, 3:].mean()),
        "kp_pos_at_max": float((k[:, :3] >= top).double().mean()),
    }


def grid_runs(grid_dir: str | Path, task: str) -> dict[str, dict[int, Path]]:
    """{variant: {seed: run dir}} of the grid's finished train runs of variable-impedance
    controllers on `task`."""
    from oscar.experiments.scheduler.griddir import open_grid

    spec, cells, grid = open_grid(grid_dir)
    variants = spec.variants()
    out: dict[str, dict[int, Path]] = {}
    for c in cells:
        if c.kind != "train" or c.task != task or grid.result(c) is None:
            continue
        assert c.variant is not None
        if variants[c.variant].controller in VARIABLE and grid.run_dir(c).is_dir():
            out.setdefault(c.variant, {})[c.seed] = grid.run_dir(c)
    return out


def _stat(values: Sequence[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return mean, std


def table(results: dict[str, dict[str, dict[int, dict[str, float]]]]) -> list[str]:
    """Markdown rows: controller x distribution, mean +- std over seeds of every key."""
    keys = ("kp_pos", "kp_pos_spread", "kp_rot", "zeta_pos", "zeta_rot", "kp_pos_at_max")
    lines = [
        "| controller | distribution | seeds | " + " | ".join(keys) + " |",
        "|---|---|---|" + "---|" * len(keys),
    ]
    for variant, by_dist in results.items():
        for dist, by_seed in by_dist.items():
            cols = []
            for k in keys:
                m, s = _stat([r[k] for r in by_seed.values()])
                cols.append(
                    f"{m:.2f} ± {s:.2f}"
                    if k.startswith(("zeta", "kp_pos_at"))
                    else f"{m:.0f} ± {s:.0f}"
                )
            lines.append(f"| {variant} | {dist} | {len(by_seed)} | " + " | ".join(cols) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "sources",
        nargs="+",
        help="grid directories with their runs (oscar "
        "experiment run), or run or released model directories",
    )
    parser.add_argument("--task", default="trace")
    parser.add_argument("--steps", type=int, default=300, help="policy steps per env")
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument("--quick", action="store_true", help="60 steps, the first seed only")
    parser.add_argument("--json", default=None, help="write the per-run numbers here")
    parser.add_argument("--markdown", default=None, help="write the table here")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.num_envs < 1:
        parser.error("--steps and --num-envs must be >= 1")
    torch.set_num_threads(1)
    runs: dict[str, dict[int, Path]] = {}
    for source in args.sources:
        path = Path(source)
        if (path / "grid.json").is_file():
            found = grid_runs(path, args.task)
            if not found:
                parser.error(
                    f"{path} has no finished {args.task} train run of {list(VARIABLE)} "
                    "with its run directory"
                )
            for variant, seeds in found.items():
                runs.setdefault(variant, {}).update(seeds)
        elif (path / "config.json").is_file():
            runs[path.name] = {0: path}
        else:
            parser.error(f"{path} is neither a grid directory (grid.json) nor a run (config.json)")
    steps = 60 if args.quick else args.steps
    results: dict[str, dict[str, dict[int, dict[str, float]]]] = {}
    for variant, seeds in runs.items():
        for dist in DISTRIBUTIONS:
            for seed, run in sorted(seeds.items())[: 1 if args.quick else None]:
                r = gains_on_run(run, dist, steps, args.num_envs)
                results.setdefault(variant, {}).setdefault(dist, {})[seed] = r
                print(
                    f"{variant} s{seed} {dist}: " + ", ".join(f"{k} {v:.3g}" for k, v in r.items()),
                    flush=True,
                )
    lines = table(results)
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    if args.markdown:
        Path(args.markdown).write_text("\n".join(lines) + "\n")
    for variant, by_dist in results.items():
        for dist, by_seed in by_dist.items():
            for k in ("kp_pos", "zeta_pos"):
                print(
                    f"{args.task}_{variant}_{dist}_{k} = {_stat([r[k] for r in by_seed.values()])[0]:.3f}"
                )


if __name__ == "__main__":
    main()
