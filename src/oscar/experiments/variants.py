"""The controllers a grid runs: named variants of the registered controllers (`VARIANTS`).

A variant is a registered controller and, for OSCAR, its model variant (`oscar.dynamics.model.
MODEL_VARIANTS`, the one table of the model switches): OSCAR's Table II ablations are the same
controller with another model variant. The torque baselines compensate the gravity their spec
says (`ExperimentSpec.baseline_gravity`) unless the variant fixes it (the `*_exact_gravity`
rows). `variant(name)` raises a `SpecError` that lists the valid names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from oscar.dynamics.model import MODEL_VARIANTS
from oscar.errors import UserError
from oscar.experiments.analysis.paper import TABLE_I_ROWS, TABLE_II_ROWS


class SpecError(UserError):
    """A spec, or a field or name in it, is not valid (the message names the valid choices)."""


@dataclass(frozen=True)
class Variant:
    """A controller of a grid: a registered controller and, for OSCAR, its model variant (whose
    switches are the `oscar train` flags of the paper's ablations)."""

    controller: str
    """Registered controller (`oscar.controllers.controller_names()`)."""
    label: str
    """Its row name in the report's tables (the paper's name where it has one)."""
    pretrained: bool = False
    """Start from its seed's pretraining run (`--pretrained`): OSCAR's frozen pretrained base.
    Without one the base trains from scratch, whatever the model variant's freezing says
    (`oscar.rl.phases.Train`)."""
    model_variant: str | None = None
    """OSCAR's model variant (`oscar.dynamics.model.MODEL_VARIANTS`: its residual, extrinsics
    and base freezing); None for the other controllers."""
    model: Literal["none", "learned", "nominal"] = "none"
    """Which model the controller reads, measured against MuJoCo by the accuracy cells: none (the
    baselines on MuJoCo's true model, and the joint-space controllers), learned (OSCAR),
    nominal (osc_nominal)."""
    gravity: Literal["links", "exact"] | None = None
    """For a torque baseline (`reads_baseline_gravity`), the gravity it compensates whatever the
    spec's `baseline_gravity` (`oscar.controllers.GravityModel`): the exact-gravity rows; None:
    the spec's."""
    mask_payload_contacts: bool = False
    """For OSCAR, leave out of its model learning the samples in which the payload touched the
    static world (`oscar train --mask-payload-contacts`); not in the paper."""

    def train_args(self) -> list[str]:
        """The `oscar train` flags of the variant beyond --controller (none for baselines): the
        model variant's switches that are not the flags' defaults (the extrinsics only with a
        residual, which they feed), and the payload-contact mask where it is set."""
        if self.model_variant is None:
            return []
        m = MODEL_VARIANTS[self.model_variant]
        args = ["--residual", m.residual]
        if not m.extrinsics and m.residual != "none":
            args.append("--no-extrinsics")
        if not m.freeze_base:
            args.append("--no-freeze-base")
        if self.mask_payload_contacts:
            args.append("--mask-payload-contacts")
        return args


def reads_baseline_gravity(controller: str) -> bool:
    """Whether a registered controller compensates gravity on MuJoCo's true model, so that
    `oscar train --baseline-gravity` decides whose (the torque baselines: joint_torque,
    osc_fixed, osc); OSCAR and osc_nominal read their model's."""
    from oscar.controllers.registry import default_config

    cfg = default_config(controller)
    return (
        hasattr(cfg, "gravity")
        and getattr(cfg, "model", "true") == "true"
        and getattr(cfg, "compensation", "none") != "none"
    )


def _oscar(label: str, model_variant: str, pretrained: bool = True) -> Variant:
    return Variant("oscar", label, pretrained, model_variant, model="learned")


VARIANTS: dict[str, Variant] = {
    "joint_position": Variant("joint_position", "Joint Position"),
    "joint_velocity": Variant("joint_velocity", "Joint Velocity"),
    "joint_torque": Variant("joint_torque", "Joint Torque"),
    "ik": Variant("ik", "IK"),
    "osc_fixed": Variant("osc_fixed", "OSC (no VICES)"),
    "osc": Variant("osc", "OSC"),
    "osc_nominal": Variant("osc_nominal", "OSC (nominal model)", model="nominal"),
    "joint_torque_exact_gravity": Variant(
        "joint_torque", "Joint Torque (exact gravity)", gravity="exact"
    ),
    "osc_fixed_exact_gravity": Variant(
        "osc_fixed", "OSC (no VICES, exact gravity)", gravity="exact"
    ),
    "osc_exact_gravity": Variant("osc", "OSC (exact gravity)", gravity="exact"),
    "oscar": _oscar("OSCAR", "oscar"),
    "oscar_additive": _oscar("Additive residual", "additive_residual"),
    "oscar_no_extrinsics": _oscar("No extrinsics", "no_extrinsics"),
    "oscar_base_finetune": _oscar("No residual + finetune pretrain", "no_residual_finetune"),
    "oscar_base_frozen": _oscar("No residual + freeze pretrain", "no_residual_freeze"),
    "oscar_base_scratch": _oscar("No residual + no pretrain", "no_residual_freeze", False),
    "oscar_payload_masked": Variant(
        "oscar",
        "OSCAR (payload contacts masked)",
        pretrained=True,
        model_variant="oscar",
        model="learned",
        mask_payload_contacts=True,
    ),
}
"""Variant name -> variant. The paper's seven controllers under their registry names (the
torque baselines at the spec's `baseline_gravity`), osc_nominal (OSC on the Panda's nominal
model, not in the paper), the torque baselines with MuJoCo's exact gravity (`*_exact_gravity`,
not in the paper: a stronger baseline than its), OSCAR's five Table II ablations (oscar
itself is the sixth row), and OSCAR learning without the samples in which its payload touched
the static world (`oscar_payload_masked`, not in the paper)."""

PAPER_CONTROLLERS = TABLE_I_ROWS
"""Table I's seven controllers, in its row order (`oscar.experiments.analysis.paper`)."""
ABLATIONS = TABLE_II_ROWS
"""Table II's six variants, in its row order."""
EXACT_GRAVITY_ROWS = ("joint_torque_exact_gravity", "osc_fixed_exact_gravity", "osc_exact_gravity")
"""The torque baselines with MuJoCo's exact gravity, in Table I's order of their controllers."""


def variant(name: str) -> Variant:
    """The named variant."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise SpecError(f"unknown controller {name!r}; valid: {list(VARIANTS)}") from None
