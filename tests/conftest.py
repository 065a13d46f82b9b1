import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--warp-optimization-level",
        default="0",
        choices=("0", "1", "2", "3", "default"),
        help="LLVM/NVRTC optimization level of the Warp kernels the tests compile (default 0; "
        "'default': Warp's own, -O2 on the CPU, -O3 on CUDA)",
    )


def pytest_configure(config: pytest.Config) -> None:
    """Compile Warp's kernels at -O0 unless asked otherwise.

    MuJoCo Warp compiles its kernels on first use, for each scene, and caches them
    (`warp.config.kernel_cache_dir`, `WARP_CACHE_PATH`). On a fresh cache that compile is most of
    what the warp tests cost, and at -O0 it takes under half the time of Warp's -O2 default; the
    tests step a few envs for a few hundred steps, which the slower kernels cost a few seconds
    in all. MuJoCo Warp's own test
    suite has the same switch (its `--optimization_level`). The level is part of Warp's cache
    key, so these kernels are cached beside, not in place of, the -O2 ones of real runs.
    """
    _pin_xdist_worker()
    level = config.getoption("--warp-optimization-level")
    if level == "default":
        return
    try:
        import warp
    except ImportError:  # no gpu extra: the warp tests skip themselves
        return
    warp.config.optimization_level = int(level)


def _pin_xdist_worker() -> None:
    """Under pytest-xdist (`make test` runs `-n auto`), pin worker gwK to the K-th usable CPU.

    Each worker then runs its tests, and the processes they start, on one core of its own: torch
    sizes its thread pool from the affinity (`oscar.rl.ppo` reads `os.sched_getaffinity`), so two
    workers do not put four threads on two cores, and a grid test's cells lease that one core.
    Without xdist (a plain `pytest`), nothing changes."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if not worker.startswith("gw") or not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[int(worker[2:]) % len(cpus)]})
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    import torch

    torch.set_num_threads(1)


@pytest.fixture
def tiny_train():
    """`oscar train` (the CLI's `main`) of `controller` for 1 iteration on 2 envs into `run_dir`,
    with the extra `flags`: a run directory whose config the test then reads."""
    from oscar.cli import main

    def run(run_dir, controller: str = "oscar", *flags: str) -> None:
        main(
            [
                "train",
                "--controller",
                controller,
                "--num-envs",
                "2",
                "--iterations",
                "1",
                "--run-dir",
                str(run_dir),
                *flags,
            ]
        )

    return run
