"""Running grids with the real `oscar` commands: a grid killed mid-cell and run again ends with
the results of one run straight through, a failed cell is reported and blocks only what needs
it, and the local and the Ray executors give the same cell results.

The fast tests run part of the smoke spec (`--only`: osc_nominal's training and one accuracy
cell, which need no pretraining); the slow one runs all of it, killing the grid's own process.
"""

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from oscar.experiments.analysis.report import write_report
from oscar.experiments.scheduler.cells import expand, select
from oscar.experiments.scheduler.griddir import GridDir, has_checkpoint, prepare
from oscar.experiments.scheduler.options import RunOptions
from oscar.experiments.scheduler.run import run_grid
from oscar.experiments.scheduler.status import cell_statuses, status_text
from oscar.experiments.specs import get_spec

SMOKE = get_spec("smoke")
ONLY = ("trace/osc_nominal/s1/accuracy-zero_shot",)
CELLS = [c.id for c in select(expand(SMOKE), ONLY)]
VOLATILE = ("timing", "versions", "command")  # wall times, dates and the --resume flag

DRIVER = """
import sys
from oscar.experiments.scheduler.options import RunOptions
from oscar.experiments.scheduler.run import run_grid
from oscar.experiments.specs import get_spec
if __name__ == "__main__":
    run_grid(get_spec("smoke"), sys.argv[1], RunOptions(workers=2, only=tuple(sys.argv[2:])))
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _running(state: dict) -> bool:
    """Whether the state names a live process (not a zombie the grid has yet to reap)."""
    try:
        return Path(f"/proc/{state['pid']}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except (KeyError, OSError):
        return False


def results(out, cells) -> dict:
    """The cells' results without what may differ between identical runs."""
    grid = GridDir(out)
    found = {}
    for cid in cells:
        r = grid.result(cid)
        found[cid] = None if r is None else {k: v for k, v in r.items() if k not in VOLATILE}
    return found


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight") / "grid"
    outcome = run_grid(SMOKE, out, RunOptions(workers=2, only=ONLY))
    assert sorted(outcome["done"]) == sorted(CELLS) and not outcome["failed"]
    return out


def test_straight_run_results_and_a_rerun_skips_everything(straight):
    found = results(straight, CELLS)
    assert all(found.values())
    train = found["trace/osc_nominal/s1/train"]
    assert train["iterations"] == 3 and [p["iteration"] for p in train["curve"]] == [0, 1, 2]
    # the quick preset's task phase: the cpu recipe's 16 steps per env
    assert [p["env_steps"] for p in train["curve"]] == [8 * 16 * i for i in (1, 2, 3)]
    acc = found["trace/osc_nominal/s1/accuracy-zero_shot"]["accuracy"]
    assert acc["controller"] == "osc_nominal" and acc["states"] == 20 and acc["H_rel_err"] > 0
    outcome = run_grid(SMOKE, straight, RunOptions(workers=2, only=ONLY))
    assert outcome["done"] == [] and sorted(outcome["skipped"]) == sorted(CELLS)
    assert "2 done" in status_text(straight)


def test_a_cell_killed_mid_run_resumes_to_the_same_results(straight, tmp_path):
    """The train cell is killed after its first checkpoint: the grid records it as killed and
    blocks its accuracy cell; run again, the cell resumes from model_0.pt and the grid ends with
    the straight run's results (bit for bit)."""
    out = tmp_path / "grid"
    grid = GridDir(out)
    victim = "trace/osc_nominal/s1/train"
    run = out / "runs" / victim
    outcome = {}
    thread = threading.Thread(
        target=lambda: outcome.update(run_grid(SMOKE, out, RunOptions(workers=2, only=ONLY)))
    )
    thread.start()
    killed = False
    while thread.is_alive() and not killed:
        state = grid.state(victim) or {}
        if (run / "model_0.pt").exists() and not (run / "model_2.pt").exists() and "pid" in state:
            os.kill(state["pid"], signal.SIGKILL)
            killed = True
        time.sleep(0.01)
    thread.join()
    assert killed, "the cell was not caught mid-run"
    assert outcome["failed"] == [victim] and outcome["blocked"] == [CELLS[-1]]
    assert "killed" in grid.state(victim)["error"] and grid.result(victim) is None
    outcome = run_grid(SMOKE, out, RunOptions(workers=2, only=ONLY))
    assert outcome["done"] == CELLS and not outcome["failed"]
    state = grid.state(victim)
    assert state["resumed"] is True and state["attempt"] == 2  # continued from model_0.pt
    assert "=== attempt 2" in (out / state["log"]).read_text()
    assert results(out, CELLS) == results(straight, CELLS)


def test_committed_results_without_their_runs_make_again_the_run_a_new_cell_reads(
    straight, tmp_path
):
    """A clone of a committed grid has the cells' result files but not `runs/`. A cell still
    to run (the accuracy cell) reads its train cell's checkpoint, so the grid trains again from
    the seed, then runs it, and ends with the straight run's results."""
    out = tmp_path / "grid"
    shutil.copytree(straight, out, ignore=shutil.ignore_patterns("runs"))
    train, accuracy = CELLS
    GridDir(out).result_path(accuracy).unlink()
    outcome = run_grid(SMOKE, out, RunOptions(workers=2, only=ONLY))
    assert outcome["done"] == [train, accuracy] and not outcome["failed"]
    assert has_checkpoint(out / "runs" / train)
    assert results(out, CELLS) == results(straight, CELLS)
    outcome = run_grid(SMOKE, out, RunOptions(workers=2, only=ONLY))
    assert outcome["done"] == [] and sorted(outcome["skipped"]) == sorted(CELLS)


def test_a_failed_cell_is_reported_and_blocks_only_its_dependents(tmp_path):
    out = tmp_path / "grid"
    grid = prepare(SMOKE, out)
    broken = out / "runs/trace/osc_nominal/s1/train"
    broken.mkdir(parents=True)
    (broken / "model_0.pt").write_bytes(b"not a checkpoint")  # the resume will fail on it
    only = ("trace/osc_nominal/s1/finetune-eval", "trace/osc_nominal/s2/train")
    written = []

    def report(root):
        written.append(write_report(root)[0])

    outcome = run_grid(SMOKE, out, RunOptions(workers=2, only=only), on_finish=report)
    assert outcome["failed"] == ["trace/osc_nominal/s1/train"]
    assert sorted(outcome["blocked"]) == [
        "trace/osc_nominal/s1/finetune",
        "trace/osc_nominal/s1/finetune-eval",
    ]
    assert outcome["done"] == ["trace/osc_nominal/s2/train"]  # the rest of the grid went on
    state = grid.state("trace/osc_nominal/s1/train")
    assert state["status"] == "failed" and state["exit_code"] != 0 and state["error"]
    assert (out / state["log"]).is_file()
    text = status_text(out)
    assert "trace/osc_nominal/s1/train: " + state["error"] in text and state["log"] in text
    assert written == [out.resolve() / "report.md"]  # the scheduler's callback, once at its end
    report = (out / "report.md").read_text()
    assert "## Failed cells" in report and "cells_failed = 1" in report


def test_ray_and_local_executors_give_the_same_results(straight, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "grid"
    outcome = run_grid(SMOKE, out, RunOptions(executor="ray", workers=2, only=ONLY))
    assert sorted(outcome["done"]) == sorted(CELLS) and not outcome["failed"]
    assert results(out, CELLS) == results(straight, CELLS)
    sessions = json.loads((out / "grid.json").read_text())["sessions"]
    assert sessions[-1]["executor"] == "ray"


@pytest.mark.slow
def test_whole_smoke_grid_killed_twice_and_on_ray_equals_one_straight_run(tmp_path):
    """All 30 cells: straight; killed in a pretraining or training cell and again in a finetune
    cell, then finished; and on a local Ray."""
    ids = [c.id for c in expand(SMOKE)]
    straight = tmp_path / "straight"
    assert not run_grid(SMOKE, straight, RunOptions(workers=2))["failed"]
    out = tmp_path / "killed"
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    grid = GridDir(out)
    for kinds in (("pretrain", "train"), ("finetune",)):
        driver = subprocess.Popen([sys.executable, str(script), str(out)])
        caught = pid = None
        while caught is None and driver.poll() is None:
            for c in expand(SMOKE):
                if (
                    c.kind in kinds
                    and grid.result(c) is None
                    and [p.name for p in (out / c.run).glob("model_*.pt")] == ["model_0.pt"]
                    and _running(grid.state(c) or {})
                ):
                    pid = grid.state(c)["pid"]
                    # held still while its grid is killed, so that it cannot finish first
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGSTOP)
                        caught = c.id
                    break
            time.sleep(0.02)
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        assert caught is not None, f"no {kinds} cell was caught mid-run"
        with contextlib.suppress(ProcessLookupError):  # (it may have died with its grid already)
            os.kill(pid, signal.SIGCONT)
        for _ in range(500):  # the cell dies with the grid (it polls the grid's pid)
            if not _alive(pid):
                break
            time.sleep(0.02)
        assert not _alive(pid), f"cell {caught} (pid {pid}) outlived its killed grid"
        status = {st.cell.id: st.status for st in cell_statuses(SMOKE, expand(SMOKE), grid)}
        assert status[caught] == "interrupted"
    assert not run_grid(SMOKE, out, RunOptions(workers=2))["failed"]
    assert results(out, ids) == results(straight, ids)
    pytest.importorskip("ray")
    on_ray = tmp_path / "ray"
    assert not run_grid(SMOKE, on_ray, RunOptions(executor="ray", workers=2))["failed"]
    assert results(on_ray, ids) == results(straight, ids)


def test_backend_and_device_reach_the_run_cells_and_bad_ones_stop_before_writing(tmp_path):
    """--backend / --device go to the pretrain and train cells' commands (finetunes and evals
    follow the run's config); an unknown backend is one line naming the valid ones, and no
    grid directory is made."""
    from oscar.experiments.scheduler.kinds import command
    from oscar.experiments.scheduler.options import placement_args

    spec = get_spec("smoke")
    grid = GridDir(tmp_path / "g")
    placement = placement_args(RunOptions(backend="cpu", device="cpu"))
    assert placement == ("--backend", "cpu", "--device", "cpu")
    for cell in expand(spec):
        argv = command(cell, spec, grid, threads=1, resume=False, placement=placement).argv
        has = "--backend" in argv
        assert has == (cell.kind in ("pretrain", "train")), (cell.id, argv)
        if has:
            assert argv[argv.index("--backend") + 1] == "cpu"
            assert argv[argv.index("--device") + 1] == "cpu"
    assert placement_args(RunOptions()) == ()
    out = tmp_path / "bad"
    with pytest.raises(ValueError, match=r"unknown backend 'gpu'; valid: \['cpu', 'warp'\]"):
        run_grid(spec, out, RunOptions(backend="gpu"))
    assert not out.exists()


def test_ray_cells_ask_for_gpus_the_cluster_must_have(tmp_path):
    """A cell asks Ray for a GPU with --device cuda (or --gpus-per-cell); a local Ray without
    GPUs is refused by name before any cell runs."""
    from oscar.experiments.scheduler.cells import GridError
    from oscar.experiments.scheduler.options import gpus_per_cell

    assert gpus_per_cell(RunOptions()) == 0.0
    assert gpus_per_cell(RunOptions(device="cuda:1")) == 1.0
    assert gpus_per_cell(RunOptions(device="cuda", gpus_per_cell=0.25)) == 0.25
    with pytest.raises(GridError, match="--gpus-per-cell must be >= 0"):
        run_grid(SMOKE, tmp_path / "bad", RunOptions(gpus_per_cell=-1))
    assert not (tmp_path / "bad").exists()
    pytest.importorskip("ray")
    out = tmp_path / "grid"
    with pytest.raises(GridError, match="asks for 1 GPU but the Ray cluster has 0"):
        run_grid(SMOKE, out, RunOptions(executor="ray", workers=1, only=ONLY, gpus_per_cell=1))
    assert not list(out.glob("cells/*"))


def test_the_local_executor_finishes_a_run_s_cells_before_starting_the_next_training(
    tmp_path, monkeypatch
):
    """Two workers, a grid of two train runs each with its evaluations, and a third training: a
    cell starts only when a worker is free, the first ready one in the grid's order, so the
    first training's evaluations run before the third training starts (a pool queue in
    submission order would start every training first). The cells are timed fakes of
    `execute`: the order is the executor's, not the cells'."""
    from oscar.experiments.scheduler import local
    from oscar.experiments.scheduler.cells import Cell
    from oscar.experiments.scheduler.options import Work

    def cell(cid: str, *deps: str) -> Cell:
        return Cell(cid, "eval" if "eval" in cid else "train", 1, deps=deps)

    todo = [
        cell("a/train"),
        cell("a/eval-train", "a/train"),
        cell("a/eval-zero_shot", "a/train"),
        cell("b/train"),
        cell("b/eval-train", "b/train"),
        cell("c/train"),
    ]
    lengths = {"a/train": 0.05, "b/train": 0.3, "c/train": 0.05}  # s; evaluations 0.05
    started: list[str] = []
    lock = threading.Lock()

    def fake_execute(c, *args):
        with lock:
            started.append(c.id)
        time.sleep(lengths.get(c.id, 0.05))
        return {"id": c.id, "status": "done", "wall_s": 0.0}

    monkeypatch.setattr(local, "execute", fake_execute)
    opts = RunOptions(workers=2, refresh_s=0.01)
    info = {"events": []}
    work = Work(todo, SMOKE, GridDir(tmp_path), opts, info, todo, lambda *a: None)
    outcome = local.run_local(work, workers=2, cpus=1)
    assert sorted(outcome["done"]) == sorted(c.id for c in todo) and not outcome["failed"]
    assert started[:2] == ["a/train", "b/train"]  # both workers busy, in the grid's order
    # a finishes while b trains: a's evaluations take the free worker before c's training
    assert started.index("a/eval-zero_shot") < started.index("c/train")
