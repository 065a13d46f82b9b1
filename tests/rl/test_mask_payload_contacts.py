"""`oscar train --mask-payload-contacts`: a run setting, saved in the run's config, built into
the env (whose samples it flags: `tests/tasks/test_dynamics_flags.py`), kept by a resume; off by
default and in configs saved before it."""

from __future__ import annotations

from oscar.rl.config import TrainConfig, config_from_dict, config_to_dict
from oscar.rl.runs import load_config


def test_off_by_default_and_in_configs_saved_before_the_field():
    assert TrainConfig().mask_payload_contacts is False
    cfg = TrainConfig(mask_payload_contacts=True)
    assert config_from_dict(config_to_dict(cfg)) == cfg
    saved = config_to_dict(TrainConfig())
    del saved["mask_payload_contacts"]  # a config written before the field
    assert config_from_dict(saved).mask_payload_contacts is False
    assert load_config("models/push_v2_oscar").mask_payload_contacts is False


def test_oscar_train_takes_the_flag_into_the_env_and_a_resume_keeps_it(tmp_path, tiny_train):
    from oscar.cli import main
    from oscar.rl.runner import build_run

    for flags, expected in (([], False), (["--mask-payload-contacts"], True)):
        run = tmp_path / str(expected)
        tiny_train(run, "oscar", "--task", "push", *flags)
        cfg = load_config(run)
        assert cfg.mask_payload_contacts is expected
        assert build_run(cfg, num_envs=2).env.cfg.flag_payload_contacts is expected
    main(["train", "--resume", "--run-dir", str(tmp_path / "True"), "--iterations", "2"])
    assert load_config(tmp_path / "True").mask_payload_contacts is True
