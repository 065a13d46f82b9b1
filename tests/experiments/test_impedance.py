"""The impedance study reads the gains the policy commands: kp and zeta are the command's last
12 dimensions mapped linearly from [-1, 1] to [10, 300] 1/s^2 and [0, 2] (the original's VICES
ranges), recorded here from the policy's own actions."""

from pathlib import Path

import pytest
import torch

import oscar.rl.evaluate as evaluate
from oscar.experiments.studies import impedance

MODELS = Path(__file__).resolve().parents[2] / "models"
pytestmark = pytest.mark.skipif(
    not (MODELS / "trace_osc").is_dir(), reason="no models/ folder (an installed package)"
)


def test_gains_are_the_policys_commanded_impedance(monkeypatch):
    actions = []
    real = evaluate.inference_policy

    def recording(*args, **kwargs):
        policy = real(*args, **kwargs)

        def act(obs):
            a = policy(obs)
            actions.append(a.clone())
            return a

        return act

    monkeypatch.setattr(evaluate, "inference_policy", recording)
    r = impedance.gains_on_run(MODELS / "trace_osc", "zero_shot", steps=4, num_envs=2)
    a = torch.cat(actions).double()
    assert a.shape == (8, 18)
    kp = 10.0 + (a[:, 6:12] + 1.0) / 2.0 * 290.0
    zeta = a[:, 12:18] + 1.0
    assert r["kp_pos"] == pytest.approx(float(kp[:, :3].mean()), rel=1e-6)
    assert r["kp_rot"] == pytest.approx(float(kp[:, 3:].mean()), rel=1e-6)
    assert r["kp_pos_spread"] == pytest.approx(float(kp[:, :3].std()), rel=1e-6)
    assert r["zeta_pos"] == pytest.approx(float(zeta[:, :3].mean()), rel=1e-6)
    assert r["zeta_rot"] == pytest.approx(float(zeta[:, 3:].mean()), rel=1e-6)
    assert r["kp_pos_at_max"] == pytest.approx(float((kp[:, :3] >= 300 - 14.5).double().mean()))


def test_a_run_that_sets_no_impedance_is_refused_by_name(tmp_path):
    with pytest.raises(SystemExit):
        impedance.main([str(tmp_path)])  # neither a grid nor a run


def test_table_is_the_mean_and_std_over_seeds():
    one = {
        "kp_pos": 100.0,
        "kp_pos_spread": 10.0,
        "kp_rot": 50.0,
        "zeta_pos": 1.0,
        "zeta_rot": 0.5,
        "kp_pos_at_max": 0.25,
    }
    two = {k: 3 * v for k, v in one.items()}
    rows = impedance.table({"osc": {"train": {1: one, 2: two}}})
    assert rows[2].startswith("| osc | train | 2 | 200 ± 141 | 20 ± 14 | 100 ± 71 | 2.00 ± 1.41")
