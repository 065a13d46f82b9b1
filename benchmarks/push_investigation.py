"""Why the puck does not move along the path: the evidence of docs/results/push-investigation.md.

Three measurements, each a subcommand:

    replay   the scripted pusher's commands through the policy's normalized action interface:
             how far each dimension reaches before the env's clip to [-1, 1], and what the
             pusher completes when Gaussian noise of std sigma (in normalized units, as the
             policy's own sampling) is added to every command before the clip (or, with
             --squash, before a tanh, as the original's policy samples);
    curves   the per-term reward means of training runs (their metrics.json, `Reward/<term>`),
             the episode metrics and the policy's action std, one figure;
    rollout  a trained run's deterministic policy on the train distribution for one episode
             per env: where the weight is relative to the puck, what it touches, how far the
             puck moves; frames of env 0 as one PNG strip;
    gravity  a model-reading run's (OSCAR's, osc_nominal's) gravity g_hat(q) against MuJoCo's
             g(q) at its deterministic policy's step-start states, split by whether the weight
             was pressing on something (> 0.25 N at the state): the weight's contacts are the
             task's own, so the learner trains on those samples (`oscar.dynamics.sample`).

    python benchmarks/push_investigation.py replay [--envs 16] [--sigmas 0 0.1 0.3 0.6 1] [--squash]
    python benchmarks/push_investigation.py curves RUN[=LABEL] ... --out terms.png
    python benchmarks/push_investigation.py rollout RUN [--envs 8] [--frames PNG]
    python benchmarks/push_investigation.py gravity RUN [--envs 8]

Each prints a table, then `key = value` lines.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from oscar.rl.rsl_rl_compat import mean_entropy
from oscar.rl.runs import VERSIONS_FILE
from oscar.tasks import EnvConfig, make_env
from oscar.tasks.push import PushEnv, PushExpert
from oscar.tasks.push.scene import PRESS_SENSOR

TERMS = ("completed", "target", "reach", "contact", "press", "goal")
"""The push reward's terms, as `Reward/<term>` in a run's metrics.json."""


# -- replay -------------------------------------------------------------------------------------
def expert_command(env: PushEnv, expert: PushExpert) -> torch.Tensor:
    """(N, 18) the pusher's command of this step in the policy's normalized units, not clipped
    (a value beyond +-1 is one the policy's interface cannot express)."""
    ctrl, n = env.controller, env.num_envs
    delta, rot = expert.pose_delta(env)
    kp = torch.full((n, 6), expert.config.kp, dtype=torch.float64)
    zeta = torch.ones(n, 6, dtype=torch.float64)
    physical = torch.cat((delta, rot, kp, zeta), dim=-1)
    low, high = ctrl.command_low.double(), ctrl.command_high.double()
    return 2 * (physical - low) / (high - low) - 1


def noisy(u: torch.Tensor, eps: torch.Tensor, sigma: float, squash: bool) -> torch.Tensor:
    """The command u (N, A) with Gaussian noise eps (N, A) of std sigma as a policy samples it:
    added, then clipped to [-1, 1] (this project's rsl_rl Gaussian and the env's clip), or,
    with `squash`, added before a tanh (the original's squashed Gaussian: tanh(atanh(u) +
    sigma eps), u kept inside +-0.999)."""
    if squash:
        return torch.tanh(torch.atanh(u.clamp(-0.999, 0.999)) + sigma * eps)
    return (u + sigma * eps).clamp(-1, 1)


def replay(envs: int, sigmas: list[float], seed: int, squash: bool) -> None:
    dims = ["dx", "dy", "dz", "rx", "ry", "rz"] + [f"kp_{a}" for a in "xyzXYZ"]
    dims += [f"zeta_{a}" for a in "xyzXYZ"]
    rows = []
    for sigma in sigmas:
        env = make_env("push", "train", EnvConfig(num_envs=envs, controller="osc", seed=seed))
        expert = PushExpert(env)
        noise = torch.Generator().manual_seed(seed + 1)
        commands, ret = [], torch.zeros(envs)
        for _ in range(env.max_episode_length):
            u = expert_command(env, expert)
            commands.append(u)
            eps = torch.randn(u.shape, generator=noise, dtype=torch.float64)
            _, reward, _, extras = env.step(noisy(u, eps, sigma, squash).float())
            ret += reward
        log = extras["log"]  # every env ends its first episode at the last step
        rows.append((sigma, log["Metric/completed"], log["Metric/goal"], log["Metric/fell"], ret))
        if sigma == sigmas[0]:
            u = torch.stack(commands).abs()  # (T, N, 18)
            print(f"the pusher's normalized commands (sigma {sigma}, {envs} envs x 300 steps)")
            print(f"{'dim':>7} {'max |u|':>8} {'|u| > 1':>8} {'|u| >= 0.99':>12}")
            for i, name in enumerate(dims):
                x = u[..., i]
                print(
                    f"{name:>7} {x.max():8.3f} {(x > 1).double().mean():8.4f}"
                    f" {(x >= 0.99).double().mean():12.4f}"
                )
            beyond = (u[..., :3] > 1).double().mean().item()
            print(f"push_expert_position_beyond_bounds = {beyond:.4f}")
            print(f"push_expert_rotation_beyond_bounds = {(u[..., 3:6] > 1).double().mean():.4f}")
            print(f"push_expert_kp_at_upper_bound = {(u[..., 6:12] >= 0.99).double().mean():.3f}")
    how = "tanh-squashed (the original's)" if squash else "clipped (this project's)"
    print(f"\nthe pusher with Gaussian noise on its normalized commands, {how}, {envs} episodes")
    print(f"{'sigma':>6} {'completed':>10} {'std':>6} {'goal':>6} {'fell':>6} {'return':>7}")
    for sigma, completed, goal, fell, ret in rows:
        print(
            f"{sigma:6.2f} {completed.mean():10.3f} {completed.std():6.3f} {goal.mean():6.3f}"
            f" {fell.mean():6.3f} {ret.mean():7.1f}"
        )
    tag = "_tanh" if squash else ""
    for sigma, completed, _, fell, ret in rows:
        print(f"push_expert{tag}_completed_sigma_{sigma:g} = {completed.mean():.3f}")
        print(f"push_expert{tag}_fell_sigma_{sigma:g} = {fell.mean():.3f}")
        print(f"push_expert{tag}_return_sigma_{sigma:g} = {ret.mean():.1f}")


# -- curves -------------------------------------------------------------------------------------
def action_std(entropy: float, dims: int = 18) -> float:
    """The per-dimension std of a diagonal Gaussian of one std over `dims` dims with this
    entropy (rsl_rl's scalar std): H = dims (1/2 ln(2 pi e) + ln sigma)."""
    return math.exp(entropy / dims - 0.5 * math.log(2 * math.pi * math.e))


def curves(runs: list[str], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [f"Reward/{t}" for t in TERMS] + ["mean_return", "Metric/completed", "Metric/fell"]
    panels += ["action std"]
    fig, axes = plt.subplots(2, 5, figsize=(17, 6.2), sharex=True)
    for spec in runs:
        path, _, label = spec.partition("=")
        records = json.loads((Path(path) / "metrics.json").read_text())
        rsl_rl = json.loads((Path(path) / VERSIONS_FILE).read_text())["rsl_rl"]
        for r in records:  # the std whose entropy the run's rsl_rl logged
            r["action std"] = action_std(mean_entropy(r["loss/entropy"], rsl_rl))
        label = label or Path(path).name
        it = [r["iteration"] for r in records]
        for ax, key in zip(axes.flat, panels, strict=True):
            y = [r.get(key, float("nan")) for r in records]
            ax.plot(it, y, label=label, lw=1.2)
        first, last = records[0], records[-1]
        print(f"{label}: {len(records)} iterations, {last['env_steps']:.3g} env steps")
        for key in panels:
            a, b = first.get(key, float("nan")), last.get(key, float("nan"))
            tail = np.mean([r.get(key, float("nan")) for r in records[-10:]])
            print(f"  {key:>18}: first {a:8.4f}  last {b:8.4f}  mean of the last 10 {tail:8.4f}")
    for ax, key in zip(axes.flat, panels, strict=True):
        ax.set_title(key, fontsize=10)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("iteration")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("push, OSC: per-term reward means per iteration (raw terms, before weights)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"figure = {out}")


# -- rollout ------------------------------------------------------------------------------------
def trained(run: str, envs: int):
    """A trained run's config, its push env of `envs` train-distribution episodes (seeded by
    the run's seed) and its deterministic policy: what `rollout` and `gravity` run."""
    from oscar.rl.evaluate import inference_policy
    from oscar.rl.runner import build_run
    from oscar.rl.runs import latest_checkpoint, load_config

    cfg = load_config(run)
    torch.manual_seed(cfg.seed)
    setup = build_run(cfg, num_envs=envs, distribution="train")
    env: PushEnv = setup.env
    return cfg, env, inference_policy(setup, cfg, latest_checkpoint(run))


def rollout(run: str, envs: int, frames: Path | None, frame_steps: list[int]) -> None:
    from oscar.sim.render import VideoRecorder, caption, side_by_side

    _, env, policy = trained(run, envs)
    be = env.backend
    recorder = None
    if frames is not None:
        recorder = VideoRecorder(be, env=0, camera="path", width=400, height=300)
    start = be.body_pos("puck").clone()
    rec: dict[str, list[torch.Tensor]] = {
        k: []
        for k in (
            "on_puck",
            "on_anything",
            "arm",
            "dist_xy",
            "height",
            "behind",
            "moved",
            "col_offset",
            "reach_dist_half",
            "reach_height_half",
        )
    }
    shots = []
    for step in range(env.max_episode_length):
        action = policy(env.get_observations())
        if recorder is not None and step in frame_steps:
            shot = recorder.render()
            shots.append(caption(shot, [f"step {step}"], size=14))
        _, _, _, extras = env.step(action)
        if step == env.max_episode_length - 1:
            break  # the envs have reset: the last step's state is in the metrics
        puck, ee = be.body_pos("puck"), be.ee_pos
        target = env.current_target()
        to_target = (target - puck)[:, :2]
        u = to_target / to_target.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        p = puck - ee
        rec["reach_dist_half"].append(0.5 * (1 - torch.tanh(10 * p.norm(dim=-1))))
        rec["reach_height_half"].append(0.5 * (1 - torch.tanh(10 * p[:, 2].abs())))
        rec["on_puck"].append(be.sensor(PRESS_SENSOR).norm(dim=-1) > 0)
        rec["on_anything"].append(be.contact_force("weight").norm(dim=-1) > 0.25)
        rec["arm"].append(env.arm_contact_force() > 0)
        rec["dist_xy"].append((puck - ee)[:, :2].norm(dim=-1))
        rec["height"].append(ee[:, 2] - (puck[:, 2] - env.puck_half_height))
        rec["behind"].append(((puck - ee)[:, :2] * u).sum(-1) > 0)  # the weight on the far side
        rec["moved"].append((puck - start)[:, :2].norm(dim=-1))
        rec["col_offset"].append((puck[:, 1] - env.tile_pos[:, 0, 1]).abs())
    log = extras["log"]
    r = {k: torch.stack(v).double() for k, v in rec.items()}  # (T, N)
    print(f"{run}: deterministic policy, train, {envs} episodes")
    print(f"  completed {log['Metric/completed'].mean():.3f}  fell {log['Metric/fell'].mean():.3f}")
    summary = {
        "weight_on_puck_fraction": r["on_puck"].mean(),
        "weight_contact_fraction": r["on_anything"].mean(),
        "arm_contact_fraction": r["arm"].mean(),
        "weight_puck_xy_median_m": r["dist_xy"].median(),
        "weight_height_above_support_median_m": r["height"].median(),
        "weight_behind_puck_fraction": r["behind"].mean(),
        "reach_distance_half_mean": r["reach_dist_half"].mean(),
        "reach_height_half_mean": r["reach_height_half"].mean(),
        "puck_moved_final_mean_m": r["moved"][-1].mean(),
        "puck_moved_max_mean_m": r["moved"].amax(0).mean(),
        "puck_to_start_column_y_initial_mean_m": r["col_offset"][0].mean(),
        "puck_to_start_column_y_final_mean_m": r["col_offset"][-1].mean(),
    }
    for key, value in summary.items():
        print(f"push_rollout_{key} = {float(value):.4f}")
    if recorder is not None:
        frames.parent.mkdir(parents=True, exist_ok=True)
        from PIL import Image

        rows = [side_by_side(shots[i : i + 2]) for i in range(0, len(shots), 2)]
        width = max(row.shape[1] for row in rows)
        rows = [np.pad(row, ((0, 0), (0, width - row.shape[1]), (0, 0))) for row in rows]
        Image.fromarray(np.concatenate(rows, axis=0)).save(frames)
        recorder.close()
        print(f"frames = {frames}")


def gravity(run: str, envs: int) -> None:
    """Mean over joints of |g_hat_j(q) - g_j(q)| (N m), the accuracy cells' `gravity_err_nm`,
    over one episode per env, split by the weight's contact at the step's start state."""
    cfg, env, policy = trained(run, envs)
    if env.dynamics is None:
        raise SystemExit(f"{run} is a {cfg.controller} run: its controller reads no model")
    be, model = env.backend, env.dynamics
    err, touching, g_norm = [], [], []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(env.max_episode_length - 1):
            model.condition(env.history.window)
            g_hat, g = model.gravity(be.q.clone()), be.gravity
            err.append((g_hat - g).abs().mean(-1))
            g_norm.append(g.abs().mean(-1))
            touching.append(be.contact_force("weight").norm(dim=-1) > 0.25)
            obs, _, _, _ = env.step(policy(obs))
    e, c, gn = torch.stack(err).double(), torch.stack(touching), torch.stack(g_norm).double()
    print(f"{run} ({cfg.controller}): deterministic policy, train, {envs} episodes")
    print("| states | share | gravity error (N m) | mean |g| (N m) |")
    print("|---|---|---|---|")
    heads = {}
    for name, key, mask in (
        ("all", "", torch.ones_like(c)),
        ("weight touching", "_touching", c),
        ("weight free", "_free", ~c),
    ):
        n = int(mask.sum())
        mean = float(e[mask].mean()) if n else math.nan
        g_mean = float(gn[mask].mean()) if n else math.nan
        print(f"| {name} | {n / mask.numel():.2f} | {mean:.2f} | {g_mean:.2f} |")
        heads[f"push_gravity_err{key}_nm"] = mean
    for key, value in heads.items():
        print(f"{key} = {value:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("replay", help="the pusher through the policy's action interface")
    p.add_argument("--envs", type=int, default=16, help="episodes per sigma")
    p.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.6, 1.0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--squash", action="store_true", help="the original's tanh-squashed noise")
    p = sub.add_parser("curves", help="per-term reward curves of training runs")
    p.add_argument("runs", nargs="+", help="run directories, each optionally =LABEL")
    p.add_argument("--out", type=Path, required=True, help="the figure (png)")
    p = sub.add_parser("rollout", help="a trained policy at the puck")
    p.add_argument("run", help="the run directory")
    p.add_argument("--envs", type=int, default=8, help="episodes (one per env)")
    p.add_argument("--frames", type=Path, default=None, help="a PNG strip of env 0's episode")
    p.add_argument("--frame-steps", type=int, nargs="+", default=[0, 100, 200, 299])
    p = sub.add_parser("gravity", help="a learned model's gravity, the weight touching or not")
    p.add_argument("run", help="the run directory (oscar or osc_nominal)")
    p.add_argument("--envs", type=int, default=8, help="episodes (one per env)")
    args = parser.parse_args()
    if args.command == "replay":
        replay(args.envs, args.sigmas, args.seed, args.squash)
    elif args.command == "curves":
        curves(args.runs, args.out)
    elif args.command == "rollout":
        rollout(args.run, args.envs, args.frames, args.frame_steps)
    else:
        gravity(args.run, args.envs)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
