"""The `oscar` command line: one subcommand per job, options from typed dataclasses (tyro)."""

from __future__ import annotations

import tyro

from oscar.demos.hold_pose import HoldPoseDemoConfig, run_hold_pose


def demo(cfg: HoldPoseDemoConfig) -> None:
    """Hold the Panda's pose under gravity compensation while its joints are kicked; writes a
    table to the terminal and `outputs/demo/hold_pose.mp4`."""
    run_hold_pose(cfg)


COMMANDS = {"demo": demo}


def main() -> None:
    tyro.extras.subcommand_cli_from_dict(COMMANDS)


if __name__ == "__main__":
    main()
