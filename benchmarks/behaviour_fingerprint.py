"""The behaviour of a source tree as hashes of what its commands write, to compare two trees.

    python benchmarks/behaviour_fingerprint.py SRC_ROOT OUT.json [--work DIR] [--no-quick]
    python benchmarks/behaviour_fingerprint.py --compare BEFORE.json AFTER.json

SRC_ROOT is a checkout of the repository (its `src/` goes first on PYTHONPATH of every command,
checked: `oscar.__file__` must lie under it; its `models/` are the released models used). In the
scratch folder `--work` (removed first; the same path for both trees, so that the paths the
commands record are the same), with this interpreter and `MUJOCO_GL=egl`, it runs:

1. `oscar experiment run smoke --out grid --workers 2`: the smoke grid (30 cells, every kind),
   which also writes the report; then `oscar experiment report grid` and `oscar experiment
   summary --grids grid --out grid/summary.md`;
2. `oscar train --task trace --controller osc --iterations 2 --num-envs 64 --seed 1` and the
   same with `--controller oscar --pretrained models/pretrain` (the released base);
3. `oscar eval` of the released `models/trace_osc` and `models/trace_oscar` on the train and
   zero-shot distributions, 4 episodes each (`--eval-file`, so `models/` is left unchanged);
4. (unless `--no-quick`) `oscar quick` (`make demo`) at a tiny size: 8 envs, 2 pretraining and 2
   training iterations, one episode per evaluation and per released model, a video frame every
   50 steps.

What is hashed (sha256), by path relative to the scratch folder:

- JSON files (`result.json`, `accuracy.json`, `metrics.json`, `eval.json`, `config.json`, the
  released evaluations, `comparison.json`, `released.json`): parsed, the scratch folder's path
  replaced by `<work>` in every string, these keys dropped at any depth: TIME_KEYS (wall and
  per-iteration seconds, throughput, times of day, host, cores: they differ from run to run),
  and in a cell's result `versions` (the git commit, which differs between the trees by
  design); then dumped with sorted keys. `grid.json`: its `spec` and `cells` only (the rest is
  its sessions: times, machine, commit). `versions.json`, `state.json`, logs and TensorBoard
  events are not hashed (pids, times, the commit).
- Checkpoints (`*.pt`): loaded with torch on the CPU and hashed by content, not by the pickle's
  bytes: every tensor by its dtype, shape and bytes, every other value by its `repr`, dict keys
  in sorted order; dropped: the logger's `tot_time` (wall seconds). The RNG states are tensors,
  so they count.
- `report.md`: its lines from the first table section on, without the "Seconds per iteration"
  section and the `grid_wall_minutes` headline (the header names the commit, the machine and
  the times). `summary.md`: as written. Figures (`*.png`): their bytes; the mp4 is not hashed.

It ends with `key = value` lines: `files_hashed`, and per step its wall seconds. `--compare`
prints the files that differ or exist in one fingerprint only, then `files_compared`,
`files_differing` and `identical = True|False` (exit code 1 unless identical).

Each run trains and evaluates for several minutes on 2 cores: run it under the machine's CPU
lock (`flock /tmp/oscar-cpu.lock python benchmarks/behaviour_fingerprint.py ...`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

TIME_KEYS = frozenset(
    {
        "collect_s",
        "learn_s",
        "steps_per_s",
        "iteration_s",
        "wall_s",
        "finished",
        "started",
        "host",
        "cores",
        "timing",
        "tot_time",
    }
)
"""Keys dropped from JSON files and checkpoints: times, throughput, where it ran."""
SMOKE_CELLS = 30


def run(cmd: Sequence[str], work: Path, env: dict[str, str], log: Path) -> float:
    """Run `python -m oscar.cli ...` (or another module) in `work`; its output to `log`;
    returns its wall seconds. Raises on a non-zero exit code, naming the log."""
    start = time.time()
    with open(log, "a") as f:
        f.write(f"\n$ {' '.join(cmd)}\n")
        f.flush()
        code = subprocess.call(
            [sys.executable, *cmd], cwd=work, env=env, stdout=f, stderr=f, stdin=subprocess.DEVNULL
        )
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)} failed with exit code {code}; see {log}")
    return time.time() - start


def clean(value: Any, work: str) -> Any:
    """A JSON value without TIME_KEYS and with the scratch folder's path as `<work>`."""
    if isinstance(value, dict):
        return {k: clean(v, work) for k, v in value.items() if k not in TIME_KEYS}
    if isinstance(value, list):
        return [clean(v, work) for v in value]
    if isinstance(value, str):
        return value.replace(work, "<work>")
    return value


def hash_json(path: Path, work: str) -> str:
    data = json.loads(path.read_text())
    if path.name == "grid.json":
        data = {"spec": data["spec"], "cells": data["cells"]}
    elif path.name == "result.json":
        data.pop("versions", None)
    text = json.dumps(clean(data, work), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def hash_checkpoint(path: Path) -> str:
    """The sha256 of a checkpoint's contents (module docstring)."""
    import numpy as np
    import torch

    h = hashlib.sha256()

    def feed(value: Any, key: str = "") -> None:
        if isinstance(value, torch.Tensor):
            t = value.detach().cpu().contiguous()
            h.update(f"tensor {t.dtype} {tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        elif isinstance(value, np.ndarray):
            h.update(f"array {value.dtype} {value.shape}".encode())
            h.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, dict):
            h.update(b"{")
            for k in sorted(value, key=str):
                if k in TIME_KEYS:
                    continue
                h.update(repr(k).encode())
                feed(value[k], str(k))
            h.update(b"}")
        elif isinstance(value, list | tuple):
            h.update(b"[")
            for v in value:
                feed(v, key)
            h.update(b"]")
        else:
            h.update(repr(value).encode())

    feed(torch.load(path, map_location="cpu", weights_only=False))
    return h.hexdigest()


def hash_report(path: Path) -> str:
    lines = path.read_text().splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.startswith("## ")), len(lines))
    kept, skipping = [], False
    for ln in lines[first:]:
        if ln.startswith("## "):
            skipping = ln.startswith("## Seconds per iteration")
        if not skipping and not ln.startswith("grid_wall_minutes ="):
            kept.append(ln)
    return hashlib.sha256("\n".join(kept).encode()).hexdigest()


def fingerprint_files(work: Path) -> dict[str, str]:
    """Relative path -> sha256 of every file the fingerprint covers (module docstring)."""
    out: dict[str, str] = {}
    for path in sorted(work.rglob("*")):
        if not path.is_file():
            continue
        rel = str(path.relative_to(work))
        if rel.startswith("models/"):
            continue  # the inputs, copied
        if path.suffix == ".json" and path.name not in ("versions.json", "state.json"):
            out[rel] = hash_json(path, str(work))
        elif path.suffix == ".pt":
            out[rel] = hash_checkpoint(path)
        elif path.name == "report.md":
            out[rel] = hash_report(path)
        elif path.suffix == ".png" or path.name == "summary.md":
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def fingerprint(src_root: Path, out: Path, work: Path, quick: bool) -> None:
    src = (src_root / "src").resolve()
    if not (src / "oscar" / "__init__.py").is_file():
        raise SystemExit(f"{src_root} is not a checkout of the project: no src/oscar")
    walls = run_all(src_root, src, out, work, quick)
    write(src_root, out, work, walls)


def run_all(src_root: Path, src: Path, out: Path, work: Path, quick: bool) -> dict[str, float]:
    """Run the commands of the module docstring in a fresh `work`; their wall seconds."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    shutil.copytree(src_root / "models", work / "models")
    env = {**os.environ, "PYTHONPATH": str(src), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    found = subprocess.run(
        [sys.executable, "-c", "import oscar; print(oscar.__file__)"],
        env=env,
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    )
    if not Path(found.stdout.strip()).resolve().is_relative_to(src):
        raise SystemExit(f"oscar is imported from {found.stdout.strip()}, not from {src}")
    log = out.with_suffix(".log")
    log.write_text(f"fingerprint of {src_root} in {work}\n")
    cli = ["-m", "oscar.cli"]
    walls: dict[str, float] = {}
    walls["smoke_grid"] = run(
        [*cli, "experiment", "run", "smoke", "--out", "grid", "--workers", "2"], work, env, log
    )
    walls["report"] = run([*cli, "experiment", "report", "grid"], work, env, log)
    walls["report"] += run(
        [*cli, "experiment", "summary", "--grids", "grid", "--out", "grid/summary.md"],
        work,
        env,
        log,
    )
    train = [
        *cli,
        "train",
        "--task",
        "trace",
        "--iterations",
        "2",
        "--num-envs",
        "64",
        "--seed",
        "1",
    ]
    walls["train_osc"] = run(
        [*train, "--controller", "osc", "--run-dir", "train_osc"], work, env, log
    )
    walls["train_oscar"] = run(
        [
            *train,
            "--controller",
            "oscar",
            "--pretrained",
            "models/pretrain",
            "--run-dir",
            "train_oscar",
        ],
        work,
        env,
        log,
    )
    walls["released_eval"] = 0.0
    for name in ("trace_osc", "trace_oscar"):
        for dist in ("train", "zero_shot"):
            walls["released_eval"] += run(
                [
                    *cli,
                    "eval",
                    f"models/{name}",
                    "--distribution",
                    dist,
                    "--episodes",
                    "4",
                    "--num-envs",
                    "4",
                    "--eval-file",
                    f"released/{name}_eval.json",
                ],
                work,
                env,
                log,
            )
    if quick:
        walls["quick"] = run(
            [
                *cli,
                "quick",
                "--out",
                "quick",
                "--num-envs",
                "8",
                "--pretrain-iterations",
                "2",
                "--train-iterations",
                "2",
                "--eval-episodes",
                "1",
                "--released-episodes",
                "1",
                "--video-frame-every",
                "50",
            ],
            work,
            env,
            log,
        )
    return walls


def write(src_root: Path, out: Path, work: Path, walls: dict[str, float]) -> None:
    """Hash what the commands left in `work` into `out`."""
    results = sorted((work / "grid" / "cells").rglob("result.json"))
    if len(results) != SMOKE_CELLS:
        raise SystemExit(f"the smoke grid left {len(results)} result files, not {SMOKE_CELLS}")
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=src_root, capture_output=True, text=True
    ).stdout.strip()
    files = fingerprint_files(work)
    out.write_text(
        json.dumps(
            {
                "source": str(src_root.resolve()),
                "commit": commit,
                "work": str(work),
                "wall_s": walls,
                "files": files,
            },
            indent=1,
        )
    )
    print(f"fingerprint of {src_root} ({commit[:12]}): {out}, log {out.with_suffix('.log')}")
    print(f"files_hashed = {len(files)}")
    for step, seconds in walls.items():
        print(f"{step}_wall_s = {seconds:.0f}")


def compare(a_path: Path, b_path: Path) -> bool:
    a, b = json.loads(a_path.read_text()), json.loads(b_path.read_text())
    fa, fb = a["files"], b["files"]
    print(f"before: {a['source']} at {a['commit'][:12]}, {len(fa)} files")
    print(f"after:  {b['source']} at {b['commit'][:12]}, {len(fb)} files")
    differing = sorted(k for k in set(fa) & set(fb) if fa[k] != fb[k])
    only = sorted(set(fa) ^ set(fb))
    for k in differing:
        print(f"  differs: {k}")
    for k in only:
        print(f"  only in {'before' if k in fa else 'after'}: {k}")
    kinds: dict[str, int] = {}
    for k in set(fa) & set(fb):
        kind = Path(k).suffix or Path(k).name
        kinds[kind] = kinds.get(kind, 0) + 1
    print("compared by kind: " + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())))
    same = not differing and not only
    print(f"files_compared = {len(set(fa) & set(fb))}")
    print(f"files_differing = {len(differing) + len(only)}")
    print(f"identical = {same}")
    return same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "paths",
        nargs=2,
        type=Path,
        help="SRC_ROOT OUT.json, or with --compare BEFORE.json AFTER.json",
    )
    parser.add_argument("--compare", action="store_true", help="compare two fingerprints")
    parser.add_argument(
        "--work",
        type=Path,
        default=Path("/tmp/oscar-fingerprint"),
        help="scratch folder (removed first)",
    )
    parser.add_argument("--no-quick", action="store_true", help="leave out `oscar quick`")
    parser.add_argument(
        "--hash-only",
        action="store_true",
        help="hash what an earlier run left in --work, without running anything",
    )
    args = parser.parse_args()
    if args.compare:
        raise SystemExit(0 if compare(*args.paths) else 1)
    src_root, out, work = args.paths[0], args.paths[1].resolve(), args.work.resolve()
    if args.hash_only:
        write(src_root, out, work, {})
    else:
        fingerprint(src_root, out, work, not args.no_quick)


if __name__ == "__main__":
    main()
