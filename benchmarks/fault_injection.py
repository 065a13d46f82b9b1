"""Fault injection: training runs killed at random moments, resumed, and compared with the run
that was never interrupted; and the command's answers to bad input.

Each faulted run is the real `oscar train` command in a subprocess, SIGKILLed by pid at a moment
drawn at random (seeded) from one of four kinds:

    collection   at env step s of iteration i's rollout
    update       at PPO minibatch step k of iteration i's update (before the dynamics step)
    checkpoint   inside the write of a checkpoint, a fraction f of its bytes written
    torn         in a rollout, and then the newest checkpoint cut to a fraction f of its bytes
                 (what a power loss can leave)

The process is held at the moment by a fault hook installed in the child before `oscar.cli`
runs (the library has no test hooks); the benchmark sees it arrive and kills it. Then
`oscar train --resume --run-dir RUN` continues it, and the result is compared with an
uninterrupted run of the same seed: the final checkpoint bit for bit (weights, optimizers,
normalizers, env, RNG, logger buffers; not the wall time), metrics.json record for record and
the TensorBoard scalars step for step (both without the timing fields), and the files left in
the run directory that the uninterrupted run does not have (locks, temporary files, extra
checkpoints; event files are not counted, each session writes its own).

The bad-input cases run the command in this process; each must give one line on stderr
starting `oscar: error:`, exit code 2, and leave the directory it names untouched.

    python benchmarks/fault_injection.py [--quick] [--runs N] [--seed S]

Headlines: fault_runs, fault_bit_identical, fault_metrics_identical, fault_leftover_files (over
all runs), user_error_cases, user_error_one_line.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from oscar.rl.config import preset
from oscar.rl.runs import event_scalars

ENVS, ITERATIONS, SAVE_INTERVAL = 16, 4, 2
"""Each run: 16 envs, 4 iterations, checkpoints at iterations 0 and 2 and the last (3)."""
_PPO = preset("quick", task="trace").ppo
STEPS, UPDATES = _PPO.num_steps_per_env, _PPO.num_learning_epochs * _PPO.num_mini_batches
"""Env steps per iteration's rollout and PPO minibatch steps per update (the quick preset's task
phase, which the runs train on)."""
TIMINGS = ("collect_s", "learn_s", "steps_per_s")
KINDS = ("collection", "update", "checkpoint", "torn")
TIMEOUT = 600.0

HOOK = textwrap.dedent("""
    import os, time
    kind, a, b = os.environ["FAULT"].split(":")
    def hold():
        open(os.environ["MARK"], "w").close()
        time.sleep(3600)
    if kind in ("collection", "torn"):
        from oscar.rl.ppo import OscarPPO
        target, calls, inner = int(a) * {steps} + int(b), [0], OscarPPO.process_env_step
        def counted(self, *args, **kwargs):
            if calls[0] == target:
                hold()
            calls[0] += 1
            return inner(self, *args, **kwargs)
        OscarPPO.process_env_step = counted
    elif kind == "update":  # before PPO's step on minibatch b of iteration a
        from oscar.rl.ppo import MinibatchStorage
        target, calls, inner = int(a) * {updates} + int(b), [0], MinibatchStorage.mini_batch_generator
        def counted(self, *args, **kwargs):
            for batch in inner(self, *args, **kwargs):
                if calls[0] == target:
                    hold()
                calls[0] += 1
                yield batch
        MinibatchStorage.mini_batch_generator = counted
    elif kind == "checkpoint":
        import torch
        save = torch.save
        def torn_save(obj, f, *args, **kwargs):
            save(obj, f, *args, **kwargs)
            if os.path.basename(str(f)).startswith(".model_" + a + ".pt."):
                os.truncate(f, int(os.path.getsize(f) * float(b)))
                hold()
        torch.save = torn_save
    import sys
    from oscar.cli import main
    main(sys.argv[1:])
""").format(steps=STEPS, updates=UPDATES)


def command(run: Path, controller: str) -> list[str]:
    return [
        "train",
        "--controller",
        controller,
        "--num-envs",
        str(ENVS),
        "--iterations",
        str(ITERATIONS),
        "--save-interval",
        str(SAVE_INTERVAL),
        "--run-dir",
        str(run),
    ]


def oscar(
    argv: list[str], fault: str | None = None, mark: Path | None = None, log: Path | None = None
) -> subprocess.Popen:
    """The `oscar` command in a subprocess; with `fault` ("kind:a:b"), held at that moment."""
    env = dict(os.environ)
    if fault is not None:
        env.update(FAULT=fault, MARK=str(mark))
        args = [sys.executable, "-c", HOOK, *argv]
    else:
        args = [sys.executable, "-m", "oscar.cli", *argv]
    err = open(log, "w") if log else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=err, text=True, env=env)


# -- comparing runs --------------------------------------------------------------------------------
def checkpoint(path: Path) -> dict:
    state = torch.load(path, weights_only=False)
    state.get("logger", {}).pop("tot_time", None)
    return state


def equal(a: Any, b: Any) -> bool:
    """Whether two checkpoint contents are the same, bit for bit."""
    if isinstance(a, dict) or hasattr(a, "batch_size"):
        a, b = dict(a.items()), dict(b.items())
        return a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def records(run: Path) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k not in TIMINGS}
        for r in json.loads((run / "metrics.json").read_text())
    ]


def leftovers(run: Path, ref: Path) -> list[str]:
    """Files in `run` that the uninterrupted `ref` does not have (event files aside)."""
    names = {p.name for p in ref.iterdir()}
    return sorted(
        p.name
        for p in run.iterdir()
        if p.name not in names and not p.name.startswith("events.out.tfevents.")
    )


# -- one faulted run -------------------------------------------------------------------------------
def draw(kind: str, rng: random.Random) -> tuple[str, str]:
    """A random moment of a kind: (the hook's "kind:a:b", a description)."""
    if kind in ("collection", "torn"):
        it, step = rng.randrange(ITERATIONS), rng.randrange(STEPS)
        return f"{kind}:{it}:{step}", f"iteration {it}, env step {step}"
    if kind == "update":
        it, step = rng.randrange(ITERATIONS), rng.randrange(UPDATES)
        return f"{kind}:{it}:{step}", f"iteration {it}, minibatch {step}"
    saved = [i for i in range(ITERATIONS) if i % SAVE_INTERVAL == 0] + [ITERATIONS - 1]
    which, fraction = rng.choice(sorted(set(saved))), rng.uniform(0.05, 0.95)
    return f"{kind}:{which}:{fraction:.3f}", f"writing model_{which}.pt, {fraction:.0%} written"


def faulted(kind: str, controller: str, ref: Path, work: Path, rng: random.Random) -> dict:
    run, mark = work / "run", work / "mark"
    fault, moment = draw(kind, rng)
    start = time.time()
    proc = oscar(command(run, controller), fault, mark, work / "killed.log")
    deadline = time.time() + TIMEOUT
    while not mark.exists():
        if proc.poll() is not None or time.time() > deadline:
            proc.kill()
            raise RuntimeError(
                f"{kind} run never reached {moment}: {(work / 'killed.log').read_text()[-2000:]}"
            )
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    if kind == "torn":
        saved = sorted(run.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
        if saved:
            fraction = rng.uniform(0.0, 0.95)
            os.truncate(saved[-1], int(saved[-1].stat().st_size * fraction))
            moment += f"; {saved[-1].name} torn to {fraction:.0%}"
    resumed = oscar(["train", "--resume", "--run-dir", str(run)], log=work / "resumed.log")
    out, _ = resumed.communicate(timeout=TIMEOUT)
    line = next((s for s in out.splitlines() if s.startswith("resuming")), "")
    source = line.rsplit("from ", 1)[-1] if "from model" in line else "its beginning"
    row = {
        "kind": kind,
        "controller": controller,
        "moment": moment,
        "from": source,
        "rc": resumed.returncode,
        "seconds": time.time() - start,
    }
    if resumed.returncode != 0:
        row.update(bit=False, metrics=False, left=["(resume failed)"])
        return row
    last = f"model_{ITERATIONS - 1}.pt"
    row["bit"] = equal(checkpoint(run / last), checkpoint(ref / last))
    row["metrics"] = records(run) == records(ref) and event_scalars(run) == event_scalars(ref)
    row["left"] = leftovers(run, ref)
    return row


# -- bad input -------------------------------------------------------------------------------------
def bad_inputs(root: Path) -> list[dict]:
    """The bad-input cases, each in a fresh folder: (name, argv) run by `oscar.cli.main`."""
    from oscar.cli import main
    from oscar.rl.config import TrainConfig, config_to_dict

    cases = {
        "negative --num-envs": ["train", "--num-envs", "-4", "--run-dir", "{d}/new"],
        "--torch-threads -2": ["pretrain", "--torch-threads", "-2", "--run-dir", "{d}/new"],
        "--iterations 0": ["train", "--iterations", "0", "--run-dir", "{d}/new"],
        "--run-dir is a file": ["train", "--run-dir", "{d}/file"],
        "--run-dir under a file": ["train", "--run-dir", "{d}/file/run"],
        "--out is a file": ["demo", "--out", "{d}/file"],
        "--video under a file": ["eval", "{d}/run", "--video", "{d}/file/v.mp4"],
        "config.json does not parse": ["eval", "{d}/broken"],
        "eval.json does not parse": ["eval", "{d}/evaluated"],
        "resume without a run": ["train", "--resume", "--run-dir", "{d}/new"],
        "resume with another --task": [
            "train",
            "--resume",
            "--run-dir",
            "{d}/run",
            "--task",
            "push",
        ],
        "pretrain --resume of a train run": ["pretrain", "--resume", "--run-dir", "{d}/run"],
        "finetune of a run without checkpoints": ["finetune", "{d}/run", "--num-envs", "1"],
    }
    rows = []
    for i, (name, argv) in enumerate(cases.items()):
        d = root / f"case{i}"
        (d / "run").mkdir(parents=True)
        config = json.dumps(config_to_dict(TrainConfig(run_dir=str(d / "run"))))
        (d / "run" / "config.json").write_text(config)
        (d / "broken").mkdir()
        (d / "broken" / "config.json").write_text(config[: len(config) // 2])
        (d / "evaluated").mkdir()
        (d / "evaluated" / "config.json").write_text(config)
        (d / "evaluated" / "eval.json").write_text('{"train": ')
        (d / "file").write_text("a file")
        before = {p: p.stat().st_mtime_ns for p in d.rglob("*")}
        err, code = io.StringIO(), None
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                main([a.format(d=d) for a in argv])
            except SystemExit as exit_:
                code = exit_.code
            except Exception as exc:  # noqa: BLE001 - a traceback is what the case must not give
                code = type(exc).__name__
        text = err.getvalue()
        lines = text.strip().splitlines()
        one_line = (
            code == 2
            and len(lines) == 1
            and lines[0].startswith("oscar: error: ")
            and {p: p.stat().st_mtime_ns for p in d.rglob("*")} == before
        )
        rows.append(
            {"case": name, "code": code, "ok": one_line, "line": lines[-1] if lines else ""}
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one run of each kind (osc, oscar)")
    parser.add_argument("--runs", type=int, default=None, help="faulted runs (default 12; 4 quick)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault moments")
    args = parser.parse_args()
    n = args.runs or (len(KINDS) if args.quick else 3 * len(KINDS))
    rng = random.Random(args.seed)
    controllers = ("osc", "oscar")
    root = Path(tempfile.mkdtemp(prefix="fault_injection_"))
    try:
        refs = {}
        for controller in controllers:
            refs[controller] = root / f"ref_{controller}"
            proc = oscar(command(refs[controller], controller))
            proc.communicate(timeout=TIMEOUT)
            if proc.returncode != 0:
                raise RuntimeError(f"the uninterrupted {controller} run failed")
        rows = []
        print(
            f"{'run':>3} {'kill':<11} {'ctrl':<6} {'moment':<52} resumed from      "
            "bit-identical, metrics identical, files left, seconds"
        )
        for i in range(n):
            kind, controller = KINDS[i % len(KINDS)], controllers[(i // len(KINDS) + i) % 2]
            work = root / f"fault{i}"
            work.mkdir()
            rows.append(faulted(kind, controller, refs[controller], work, rng))
            r = rows[-1]
            print(
                f"{i:>3} {r['kind']:<11} {r['controller']:<6} {r['moment']:<52} from "
                f"{r['from']:<14} bit {'yes' if r['bit'] else 'NO':<4}metrics "
                f"{'yes' if r['metrics'] else 'NO':<4}left {len(r['left'])} "
                f"{r['seconds']:5.1f}s",
                flush=True,
            )
        errors = bad_inputs(root / "bad")
    finally:
        shutil.rmtree(root, ignore_errors=True)

    print()
    print(f"{'bad input':<40} {'exit':>5}  one line, nothing written")
    for e in errors:
        print(f"{e['case']:<40} {e['code']!s:>5}  {'yes' if e['ok'] else 'NO'}: {e['line'][:90]}")
    print()
    print(f"fault_runs = {len(rows)}")
    print(f"fault_bit_identical = {sum(r['bit'] for r in rows)}")
    print(f"fault_metrics_identical = {sum(r['metrics'] for r in rows)}")
    print(f"fault_leftover_files = {sum(len(r['left']) for r in rows)}")
    print(f"user_error_cases = {len(errors)}")
    print(f"user_error_one_line = {sum(e['ok'] for e in errors)}")


if __name__ == "__main__":
    main()
