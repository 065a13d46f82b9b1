"""Differential inverse kinematics on position servos (the paper's IK baseline)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from oscar.controllers.base import NUM_JOINTS, Controller, DynamicsSource, RobotState, as_vector
from oscar.controllers.rotations import orientation_error, quat_from_rotvec, quat_mul
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER


@dataclass
class IKConfig:
    """Delta-pose commands solved by one damped least-squares step."""

    max_delta_pos: float = 0.1
    """m position delta of the normalized command +-1, per axis (the original's +-0.1)."""
    max_delta_rot: float = 0.5
    """rad axis-angle delta of the normalized command +-1, per axis (the original's +-0.5)."""
    damping: float = 0.05
    """lambda of the damped least squares (m, rad); lambda^2 = 0.0025 is added to J J^T."""
    joint_lower: tuple[float, ...] = field(default_factory=lambda: tuple(JOINT_LOWER))
    """(7,) rad lower bound of the joint targets."""
    joint_upper: tuple[float, ...] = field(default_factory=lambda: tuple(JOINT_UPPER))
    """(7,) rad upper bound of the joint targets."""


def damped_least_squares(
    jacobian: torch.Tensor, error: torch.Tensor, damping: float
) -> torch.Tensor:
    """(N, 7) dq = J^T (J J^T + lambda^2 I)^-1 e for J (N, 6, 7) and e (N, 6).

    The minimizer of |J dq - e|^2 + lambda^2 |dq|^2: the least-squares step, bounded near
    singularities (|dq| <= |e| / (2 lambda)).
    """
    jjt = jacobian @ jacobian.transpose(-1, -2)
    eye = torch.eye(jjt.shape[-1], dtype=jjt.dtype, device=jjt.device)
    y = torch.linalg.solve(jjt + damping**2 * eye, error.unsqueeze(-1))
    return (jacobian.transpose(-1, -2) @ y).squeeze(-1)


class IKController(Controller):
    """ik: a delta pose, one damped least-squares step to a joint target, position servos.

    Command (6): [dp (3) m in +-0.1, dr (3) rad axis-angle in +-0.5]. At `set_command`, with the
    state at the start of the policy step:

        goal position    p_d = p + dp
        goal orientation R_d = R(dr) R      (the delta applied in the world frame, on the left)
        error            e = [p_d - p; log(R_d R^T)] = [dp; dr]
        joint step       dq = J^T (J J^T + lambda^2 I)^-1 e,   lambda = 0.05
        servo target     q* = clip(q + dq, lower, upper)

    The target is held until the next command (one control step per policy step, as the
    original); the servos then move the arm under MuJoCo gravity compensation. Output: q*
    (N, 7) rad. Reads q, ee_pos, ee_quat and the Jacobian from the state.
    """

    name = "ik"
    output = "position"
    gravcomp = True

    checkpoint_state = (
        *Controller.checkpoint_state,
        *("_lower", "_upper", "target", "goal_pos", "goal_quat"),
    )
    """The base's, the joint limits, the joint targets and the goal pose."""

    def __init__(
        self,
        config: IKConfig | None = None,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        self.config = cfg = config or IKConfig()
        if cfg.max_delta_pos <= 0 or cfg.max_delta_rot <= 0 or cfg.damping < 0:
            raise ValueError("max_delta_pos and max_delta_rot must be positive, damping >= 0")
        high = torch.tensor([cfg.max_delta_pos] * 3 + [cfg.max_delta_rot] * 3, dtype=dtype)
        super().__init__(num_envs, -high, high, device, dtype)
        self._lower = as_vector(cfg.joint_lower, NUM_JOINTS, "joint_lower", self.device, dtype)
        self._upper = as_vector(cfg.joint_upper, NUM_JOINTS, "joint_upper", self.device, dtype)
        self.target = torch.zeros(num_envs, NUM_JOINTS, dtype=dtype, device=self.device)
        """(N, 7) rad current servo targets."""
        self.goal_pos = torch.zeros(num_envs, 3, dtype=dtype, device=self.device)
        """(N, 3) m goal position of the last command."""
        self.goal_quat = torch.zeros(num_envs, 4, dtype=dtype, device=self.device)
        """(N, 4) goal orientation (w, x, y, z) of the last command."""

    def _init_envs(self, env_ids: torch.Tensor, state: RobotState) -> None:
        self.target[env_ids] = state.q[env_ids].to(self.dtype)
        self.goal_pos[env_ids] = state.ee_pos[env_ids].to(self.dtype)
        self.goal_quat[env_ids] = state.ee_quat[env_ids].to(self.dtype)

    def _set_goal(self, command: torch.Tensor, state: RobotState) -> None:
        pos, quat = state.ee_pos.to(self.dtype), state.ee_quat.to(self.dtype)
        self.goal_pos = pos + command[:, :3]
        self.goal_quat = quat_mul(quat_from_rotvec(command[:, 3:]), quat)
        error = torch.cat((self.goal_pos - pos, orientation_error(self.goal_quat, quat)), dim=-1)
        dq = damped_least_squares(state.jacobian.to(self.dtype), error, self.config.damping)
        target = state.q.to(self.dtype) + dq
        self.target = torch.minimum(torch.maximum(target, self._lower), self._upper)

    def _compute(self, state: RobotState, dynamics: DynamicsSource | None) -> torch.Tensor:
        return self.target.clone()
