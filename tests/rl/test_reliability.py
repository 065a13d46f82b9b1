"""Runs that survive faults: the real `oscar` command killed by pid (SIGKILL in a rollout, SIGKILL
in its first checkpoint write, SIGINT), two commands into one run directory at once, a corrupt
latest checkpoint, a finetune resumed. Each resumed run is compared with the run that was never
interrupted (same seed): checkpoint bit for bit, metrics.json and the TensorBoard scalars record
for record, nothing left behind."""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from oscar.cli import main
from oscar.rl.runs import event_scalars

TIMEOUT = 240.0
"""Seconds any one subprocess or wait may take before the test fails."""
RUN = ["train", "--recipe", "original", "--num-envs", "16", "--iterations", "3"]
"""The runs of these tests: 16 envs of 32 steps per iteration (the original's PPO: an episode
ends in iteration 2), 3 iterations, the quick preset's checkpoint interval (checkpoints at
iterations 0 and 2)."""
TIMINGS = ("collect_s", "learn_s", "steps_per_s")
"""Record fields that measure the machine, not the run."""


# -- helpers ---------------------------------------------------------------------------------------
def oscar(*argv: str, code: str = "", mark: Path | None = None) -> subprocess.Popen:
    """The `oscar` command in a subprocess, after `code` (a fault injection that touches the
    file `mark` when it holds the process at its fault)."""
    script = f"{code}\nimport sys\nfrom oscar.cli import main\nmain(sys.argv[1:])"
    env = {**os.environ, "MARK": str(mark)}
    proc = subprocess.Popen(
        [sys.executable, "-c", script, *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    STARTED.append(proc)
    return proc


STARTED: list[subprocess.Popen] = []
"""The subprocesses a test started (killed after it, if still running)."""


@pytest.fixture(autouse=True)
def _kill_what_the_test_started():
    yield
    while STARTED:
        proc = STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def wait_for(condition, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.time() + TIMEOUT
    while not condition():
        if proc is not None and proc.poll() is not None:
            pytest.fail(
                f"the process exited ({proc.returncode}) before {what}: "
                f"{proc.stderr.read()[-2000:]}"
            )
        if time.time() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=TIMEOUT)
    return proc.returncode, out, err


def logged(run: Path, iteration: int) -> bool:
    """Whether the run's metrics.json holds the record of `iteration`."""
    try:
        return any(
            r["iteration"] == iteration for r in json.loads((run / "metrics.json").read_text())
        )
    except (OSError, ValueError):
        return False


def records(run: Path) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k not in TIMINGS}
        for r in json.loads((run / "metrics.json").read_text())
    ]


def same(a, b, where: str = "") -> None:
    """Assert two checkpoint contents are equal, bit for bit."""
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            same(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}/{i}")
    elif hasattr(a, "batch_size"):  # a TensorDict
        same(dict(a.items()), dict(b.items()), where)
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        assert np.array_equal(a, b), where
    else:
        assert a == b, where


def checkpoint(path: Path) -> dict:
    state = torch.load(path, weights_only=False)
    state["logger"].pop("tot_time", None)  # seconds spent
    return state


def assert_resumed_exactly(run: Path, ref: Path, extra: tuple[str, ...] = ()) -> None:
    """The resumed run is the uninterrupted one: final checkpoint, records, scalars; and no
    lock or temporary file is left, nor a checkpoint the reference lacks but `extra`."""
    same(checkpoint(run / "model_2.pt"), checkpoint(ref / "model_2.pt"))
    assert records(run) == records(ref)
    assert [r["env_steps"] for r in records(run)] == [512, 1024, 1536]
    assert "mean_return" in records(ref)[2]
    tb = event_scalars(run)
    assert len({(t, s) for t, s, _ in tb}) == len(tb), "a step logged twice"
    assert tb == event_scalars(ref)
    left = sorted(p.name for p in run.iterdir() if p.name.startswith("."))
    assert left == [], left
    assert {p.name for p in run.glob("model_*.pt")} == {
        p.name for p in ref.glob("model_*.pt")
    } | set(extra)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run."""
    run = tmp_path_factory.mktemp("ref") / "run"
    main([*RUN, "--run-dir", str(run)])
    return run


# -- kills -----------------------------------------------------------------------------------------
def test_sigkill_in_a_rollout_resumes_exactly_to_the_runs_own_total(tmp_path, reference, capsys):
    run = tmp_path / "run"
    proc = oscar(*RUN, "--run-dir", str(run))
    wait_for(lambda: (run / "model_0.pt").exists(), "the first checkpoint", proc)
    os.kill(proc.pid, signal.SIGKILL)  # in iteration 1's rollout
    assert finish(proc)[0] == -signal.SIGKILL
    assert not (run / "model_2.pt").exists() and (run / ".run.lock").exists()
    capsys.readouterr()
    main(["train", "--resume", "--run-dir", str(run)])  # takes the dead process's lock over
    out, err = capsys.readouterr()
    assert f"resuming {run} after 1 of 3 iterations" in out and "no longer running" in err
    assert json.loads((run / "config.json").read_text())["iterations"] == 3
    assert_resumed_exactly(run, reference)
    # a given total extends the run, and the resume says so; then there is nothing to do
    main(["train", "--resume", "--run-dir", str(run), "--iterations", "4"])
    out = capsys.readouterr().out
    assert "after 3 of 4 iterations (--iterations; its own total was 3)" in out
    assert json.loads((run / "config.json").read_text())["iterations"] == 4
    assert [r["iteration"] for r in records(run)] == [0, 1, 2, 3]
    main(["train", "--resume", "--run-dir", str(run)])
    assert "has done all its 4 iterations: nothing to train" in capsys.readouterr().out


HALT_IN_FIRST_SAVE = textwrap.dedent("""
    import os, time, torch
    _save = torch.save
    def save(obj, f, *args, **kwargs):
        if ".model_0.pt." in os.path.basename(str(f)):  # the temporary file of model_0.pt
            _save(obj, f, *args, **kwargs)
            os.truncate(f, os.path.getsize(f) // 2)  # half of it written
            open(os.environ["MARK"], "w").close()
            time.sleep(600)
        return _save(obj, f, *args, **kwargs)
    torch.save = save
""")
HALT_IN_SECOND_UPDATE = textwrap.dedent("""
    import os, time
    from oscar.rl.ppo import OscarPPO
    _update, calls = OscarPPO.update, []
    def update(self):
        calls.append(1)
        if len(calls) == 2:  # iteration 1's: wait for the test
            open(os.environ["MARK"], "w").close()
            while os.path.exists(os.environ["MARK"]):
                time.sleep(0.01)
        return _update(self)
    OscarPPO.update = update
""")


def test_sigkill_in_the_first_checkpoint_write_resumes_from_the_beginning(
    tmp_path, reference, capsys
):
    run, mark = tmp_path / "run", tmp_path / "mark"
    proc = oscar(*RUN, "--run-dir", str(run), code=HALT_IN_FIRST_SAVE, mark=mark)
    wait_for(mark.exists, "the first checkpoint write", proc)
    os.kill(proc.pid, signal.SIGKILL)
    assert finish(proc)[0] == -signal.SIGKILL
    assert not list(run.glob("model_*.pt")) and [
        p for p in run.iterdir() if p.name.startswith(".model_0.pt.")
    ]
    with pytest.raises(SystemExit):  # not a dead end: a fresh start says to resume
        main([*RUN, "--run-dir", str(run)])
    assert "exists: pass --resume" in capsys.readouterr().err
    main(["train", "--resume", "--run-dir", str(run)])
    out, err = capsys.readouterr()
    assert "no checkpoint yet, so it starts from its beginning" in out
    assert "half-written" in err
    assert_resumed_exactly(run, reference)


def test_one_process_owns_a_run_directory_and_ctrl_c_saves_and_says_how_to_resume(
    tmp_path, reference, capsys
):
    run, mark = tmp_path / "run", tmp_path / "mark"
    procs = [
        oscar(*RUN, "--run-dir", str(run), code=HALT_IN_SECOND_UPDATE, mark=mark) for _ in range(2)
    ]  # started together
    wait_for(mark.exists, "iteration 1's update")
    pid = int((run / ".run.lock").read_text().split()[1])
    owner, other = sorted(procs, key=lambda p: p.pid != pid)
    code, _, err = finish(other)
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("oscar: error: ")
    assert f"in use by pid {pid}" in err or "exists: pass --resume" in err, err
    with pytest.raises(SystemExit) as exit_:  # and a resume while its owner runs
        main(["train", "--resume", "--run-dir", str(run)])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"in use by pid {pid}" in err and "\n" not in err.strip()
    os.kill(owner.pid, signal.SIGINT)  # in iteration 1
    mark.unlink()
    code, _, err = finish(owner)
    assert code == 130 and "Traceback" not in err, err
    assert (
        f"stopped after iteration 1 (saved: {run / 'model_1.pt'}); continue with: oscar "
        f"train --resume --run-dir {run}" in err
    )
    assert logged(run, 1) and not (run / ".run.lock").exists()
    main(["train", "--resume", "--run-dir", str(run)])
    assert "after 2 of 3 iterations" in capsys.readouterr().out
    assert_resumed_exactly(run, reference, extra=("model_1.pt",))


# -- corrupt files ---------------------------------------------------------------------------------
def test_a_corrupt_latest_checkpoint_is_named_and_the_newest_intact_one_used(
    tmp_path, reference, capsys
):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    latest = run / "model_2.pt"
    latest.write_bytes(latest.read_bytes()[: latest.stat().st_size // 3])
    main(["eval", str(run), "--episodes", "1", "--num-envs", "1"])
    err = capsys.readouterr().err
    assert f"checkpoint {latest} is unreadable" in err and "using model_0.pt" in err
    assert json.loads((run / "eval.json").read_text())["train"]["checkpoint"] == str(
        run / "model_0.pt"
    )
    latest.write_bytes(b"")  # an empty one, then resume from the intact one: still exact
    main(["train", "--resume", "--run-dir", str(run)])
    out, err = capsys.readouterr()
    assert "(empty)" in err and "after 1 of 3 iterations" in out
    (run / "eval.json").unlink()
    assert_resumed_exactly(run, reference)


# -- finetune ----------------------------------------------------------------------------------------
def test_a_finetune_resumes_with_oscar_finetune_to_its_own_total(tmp_path, reference, capsys):
    source = tmp_path / "source"
    shutil.copytree(reference, source)
    tune = source / "finetune_finetune"
    main(["finetune", str(source), "--num-envs", "1", "--iterations", "1"])
    capsys.readouterr()
    main(["finetune", str(source), "--resume"])  # its own total: 1, not the default 20
    assert f"{tune} has done all its 1 iterations: nothing to train" in capsys.readouterr().out
    assert [r["iteration"] for r in records(tune)] == [0]
    with pytest.raises(SystemExit):
        main(["finetune", str(source)])
    err = capsys.readouterr().err
    assert f"(`oscar finetune {source} --resume --run-dir {tune}`)" in err
    with pytest.raises(SystemExit):  # the finetune run is not continued as another source's
        main(["finetune", str(tmp_path), "--resume", "--run-dir", str(tune)])
    assert f"not {tmp_path} (the run's init_from is '{source}')" in capsys.readouterr().err


def test_a_finetune_of_a_run_without_checkpoints_writes_nothing(tmp_path, reference, capsys):
    source = tmp_path / "source"
    source.mkdir()
    shutil.copy(reference / "config.json", source / "config.json")
    with pytest.raises(SystemExit) as exit_:
        main(["finetune", str(source), "--num-envs", "1", "--iterations", "1"])
    assert exit_.value.code == 2 and "no checkpoint" in capsys.readouterr().err
    assert sorted(p.name for p in source.iterdir()) == ["config.json"]


# -- files -----------------------------------------------------------------------------------------
def test_run_files_have_the_umasks_mode_and_the_checkpoint_interval_is_an_option(
    tmp_path, reference
):
    umask = os.umask(0)
    os.umask(umask)
    mode = 0o666 & ~umask  # as TensorBoard's event files, not 0600
    for path in reference.iterdir():
        if path.is_file():
            assert path.stat().st_mode & 0o777 == mode, path.name
    run = tmp_path / "run"
    main(
        [
            "train",
            "--num-envs",
            "2",
            "--iterations",
            "3",
            "--save-interval",
            "1",
            "--run-dir",
            str(run),
        ]
    )
    assert sorted(p.name for p in run.glob("model_*.pt")) == [
        "model_0.pt",
        "model_1.pt",
        "model_2.pt",
    ]
    assert json.loads((run / "config.json").read_text())["ppo"]["save_interval"] == 1


# -- the pieces ------------------------------------------------------------------------------------
def test_load_checkpoint_names_and_skips_unreadable_files(tmp_path, capsys):
    from oscar.rl.runs import RunError, load_checkpoint

    torch.save({"actor_state_dict": {}, "iter": 0}, tmp_path / "model_0.pt")
    (tmp_path / "model_5.pt").write_bytes(b"")
    (tmp_path / "model_9.pt").write_bytes(b"PK\x03\x04 torn")
    path, state = load_checkpoint(tmp_path)
    err = capsys.readouterr().err
    assert path.name == "model_0.pt" and state["iter"] == 0
    assert f"checkpoint {tmp_path / 'model_9.pt'} is unreadable (" in err
    assert f"checkpoint {tmp_path / 'model_5.pt'} is unreadable (empty)" in err
    (tmp_path / "model_0.pt").write_bytes(b"garbage")
    with pytest.raises(RunError, match="no intact checkpoint in .*model_9.pt.*model_5.pt"):
        load_checkpoint(tmp_path)
    assert load_checkpoint(tmp_path, required=False) is None


def test_a_run_lock_refuses_a_live_owner_and_takes_over_a_dead_ones(tmp_path, capsys):
    from oscar.rl.runs import LOCK_FILE, RunError, RunLock

    with RunLock(tmp_path / "run"):
        with (
            pytest.raises(RunError, match=f"in use by pid {os.getpid()} on "),
            RunLock(tmp_path / "run"),
        ):
            pass
    assert not (tmp_path / "run" / LOCK_FILE).exists()
    (tmp_path / "run" / LOCK_FILE).write_text("pid 4194304 on elsewhere since 2020-01-01\n")
    with RunLock(tmp_path / "run"):  # the file of an owner that died without removing it
        assert f"pid {os.getpid()}" in (tmp_path / "run" / LOCK_FILE).read_text()
    err = capsys.readouterr().err
    assert "took over" in err and "from pid 4194304 on elsewhere" in err
    assert not (tmp_path / "run" / LOCK_FILE).exists()


def test_temporaries_of_killed_writers_are_removed_and_json_errors_name_the_file(tmp_path):
    from oscar.errors import UserError
    from oscar.files import read_json, remove_temporaries, write_json

    dead = tmp_path / ".model_3.pt.4194304-0123abcd.tmp"  # no process has that pid
    mine = tmp_path / f".metrics.json.{os.getpid()}-89abcdef.tmp"
    live = tmp_path / f".eval.json.{os.getppid()}-00ff00ff.tmp"  # its writer runs
    for path in (dead, mine, live):
        path.write_bytes(b"half")
    assert sorted(remove_temporaries(tmp_path)) == sorted([dead, mine]) and live.exists()
    write_json(tmp_path / "a.json", {"x": 1})
    assert read_json(tmp_path / "a.json") == {"x": 1}
    (tmp_path / "a.json").write_text('{"x": ')
    with pytest.raises(UserError, match=f"{tmp_path / 'a.json'} is not valid JSON"):
        read_json(tmp_path / "a.json")
