"""The training commands' options are generated from the run's config: every `TrainConfig` field
is an option of `oscar train` (or set by the command itself), each option given on a command
line lands in the config the run gets, its help is the field's docstring, and a value out of its
field's range stops the command before anything is built or written, naming the option, the
value and the range."""

import dataclasses
import functools
import typing

import pytest

from oscar.cli import RUN_OPTIONS, SET_BY_COMMAND, TRAIN_OPTIONS, PretrainArgs, TrainArgs, main
from oscar.options import field_docstrings, given, resolve, spellings
from oscar.rl.config import RANGES, TrainConfig, config_fields, preset

COMMANDS = {"train": TrainArgs, "pretrain": PretrainArgs}
FLAGS = {o.path for o in (*TRAIN_OPTIONS.values(), *RUN_OPTIONS.values()) if o.flag}
"""The fields given as a --x/--no-x pair."""
CHOICES = {  # str fields: a valid value that no preset has
    "task": "push",
    "controller": "oscar",
    "distribution": "zero_shot",
    "pretrained": "models/pretrain",
    "backend": "cpu",  # the only backend every install has: the preset's too
    "device": "cpu",
    "ppo.activation": "tanh",
    "dynamics.sample_state": "midpoint",
}


def _field(cfg, path):
    return functools.reduce(getattr, path.split("."), cfg)


def _other(path, value):
    """A valid value of the field `path` other than `value` (the preset's)."""
    cls, name = resolve(TrainConfig, path)
    hint = typing.get_type_hints(cls)[name]
    if path in CHOICES:
        return CHOICES[path]
    if hint is bool:
        return not value
    if typing.get_origin(hint) is typing.Literal:
        return next(c for c in typing.get_args(hint) if c != value)
    if isinstance(value, tuple):
        return (7, 5)
    if isinstance(value, float):
        return value / 2 if value else 0.125
    return 2 if value is None else value + 1  # the ints (and the None-default ones)


def _argv(command, values, run_dir):
    argv, names = [command], spellings(COMMANDS[command])
    for path, value in values.items():
        option = names[path].split(",")[0]
        if isinstance(value, bool) and path in FLAGS:
            argv.append(option if value else option.replace("--", "--no-", 1))
        elif isinstance(value, tuple):
            argv += [option, *map(str, value)]
        else:
            argv += [option, str(value)]
    return [*argv, "--run-dir", str(run_dir)]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_config_field_is_an_option_or_set_by_the_command(command):
    options = set(spellings(COMMANDS[command]))
    assert options.isdisjoint(SET_BY_COMMAND[command])
    assert options | set(SET_BY_COMMAND[command]) == set(config_fields())


@pytest.mark.parametrize("command", COMMANDS)
def test_every_option_given_lands_in_the_runs_config(command, tmp_path, monkeypatch):
    """Each field given a value other than the preset's: the config the run gets has them all
    (`--ppo.gamma 0.495`, `--no-extrinsics`, `--dynamics.lr 5e-05` ...), the rest as the
    preset's."""
    got = []
    monkeypatch.setattr("oscar.rl.runner.train", lambda cfg: got.append(cfg))
    phase = "pretrain" if command == "pretrain" else "train"
    base = preset("quick", task="push" if command == "train" else "pretrain", phase=phase)
    skip = {"run_dir", "dynamics.max_samples", "dynamics.residual"}  # below
    paths = [p for p in spellings(COMMANDS[command]) if p not in skip]
    values = {p: _other(p, _field(base, p)) for p in paths}
    if command == "pretrain":
        values["distribution"] = "arm"
    else:
        values["dynamics.residual"] = "additive"  # "none" would switch the extrinsics off
    values["dynamics.max_samples"] = 0  # on the command line: all of them
    main(_argv(command, values, tmp_path / "run"))
    (cfg,) = got
    values["dynamics.max_samples"] = None
    for path, value in values.items():
        assert _field(cfg, path) == value, path
    assert cfg.run_dir == str(tmp_path / "run") and cfg.phase == phase
    unchanged = set(config_fields()) - set(values) - {"run_dir", "task", "controller", "phase"}
    assert all(_field(cfg, p) == _field(base, p) for p in unchanged)


def test_the_options_help_is_the_config_fields_docstring_and_flags_count_off_their_default():
    hints = typing.get_type_hints(TrainArgs, include_extras=True)
    for attr, path in (
        ("update_threads", "update_threads"),
        ("save_interval", "ppo.save_interval"),
    ):
        cls, name = resolve(TrainConfig, path)
        help_text = hints[attr].__metadata__[0].help
        assert help_text == " ".join(field_docstrings(cls)[name].split())
    args = TrainArgs(extrinsics=True, freeze_base=False, dynamics_samples=0, seed=3)
    assert [(g.spelling, g.option.path, g.value) for g in given(args)] == [
        ("--no-freeze-base", "dynamics.freeze_base", False),
        ("--seed 3", "seed", 3),
        ("--dynamics-samples 0", "dynamics.max_samples", None),
    ]
    assert {f.name for f in dataclasses.fields(args.ppo)} == {
        f.name for f in dataclasses.fields(TrainConfig().ppo)
    } - {"save_interval"}


def _bad(path):
    """A command-line value out of the field's range, and how the error shows it."""
    if path == "ppo.activation":
        return "sine", "'sine'"
    if path.endswith("hidden_dims"):
        return "0", "(0,)"
    cls, name = resolve(TrainConfig, path)
    number = float in typing.get_args(typing.get_type_hints(cls)[name]) or (
        typing.get_type_hints(cls)[name] is float
    )
    return "-1", "-1.0" if number else "-1"


@pytest.mark.parametrize("path", sorted(set(RANGES) & set(spellings(TrainArgs))))
def test_a_value_out_of_range_stops_before_any_work_naming_option_value_and_range(
    path, tmp_path, capsys, monkeypatch
):
    def work(*args, **kwargs):
        raise AssertionError("work started before the error was found")

    for target in ("oscar.rl.runner.train", "oscar.rl.runner.build_run"):
        monkeypatch.setattr(target, work)
    option = spellings(TrainArgs)[path]
    value, shown = _bad(path)
    with pytest.raises(SystemExit) as stop:
        main(["train", option.split(",")[0], value, "--run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1, err
    assert f"oscar: error: {path} ({option}) must be {RANGES[path].description}" in err, err
    assert err.rstrip().endswith(f"got {shown}"), err
    assert not any(tmp_path.iterdir())  # nothing written
