"""The paper's published numbers, as data (Wong et al., ICRA 2022): Table I and Table II.

Everything derived from them (the "Δ over the best baseline" rows, the row orders) is computed
from these tables (`oscar.experiments.analysis.stats`), not written down again.
"""

from __future__ import annotations

TABLE_I: dict[str, dict[str, tuple[float, float]]] = {
    "trace": {
        "joint_position": (24.4, 34.2),
        "joint_velocity": (482.2, 175.4),
        "joint_torque": (37.5, 10.8),
        "ik": (27.0, 6.1),
        "osc_fixed": (44.6, 7.4),
        "osc": (26.1, 5.3),
        "oscar": (20.0, 2.3),
    },
    "pour": {
        "joint_position": (1.9, 2.7),
        "joint_velocity": (0.0, 0.0),
        "joint_torque": (0.0, 0.0),
        "ik": (0.0, 0.0),
        "osc_fixed": (0.4, 0.4),
        "osc": (0.6, 0.2),
        "oscar": (73.8, 9.2),
    },
    "push": {
        "joint_position": (22.8, 16.1),
        "joint_velocity": (0.9, 0.5),
        "joint_torque": (8.4, 5.9),
        "ik": (33.4, 1.1),
        "osc_fixed": (7.7, 2.1),
        "osc": (46.5, 5.3),
        "oscar": (76.0, 14.2),
    },
}
"""Table I (zero-shot, mean +- std over 3 seeds): task -> controller -> (mean, std), in the
tasks' headline metrics (`oscar.tasks.task_metrics`: trace mm, pour and push %), the
controllers in the table's row order."""

TABLE_I_ROWS: tuple[str, ...] = tuple(TABLE_I["trace"])
"""Table I's seven controllers, in its row order."""

TABLE_II: dict[str, tuple[int, int, int]] = {
    "oscar": (844, 19, -62),
    "oscar_additive": (813, 24, -109),
    "oscar_no_extrinsics": (845, 45, -171),
    "oscar_base_finetune": (711, 76, -166),
    "oscar_base_frozen": (774, 99, -105),
    "oscar_base_scratch": (760, 20, -95),
}
"""Table II (cup pouring): variant (`oscar.experiments.specs.VARIANTS`) -> (train return mean,
std, zero-shot degradation: zero-shot minus train return), in the table's row order."""

TABLE_II_TASK = "pour"
"""The task of Table II."""

TABLE_II_ROWS: tuple[str, ...] = tuple(TABLE_II)
"""Table II's six variants, in its row order."""
