"""A tiny 1-D robot for fast tests: a point mass that must stop near a goal.

State ``[x, v]``, control ``u`` in [-1, 1] (acceleration 2 u), goal reached when |x_T - goal| <= 0.05.
Simulated human: V = mean(x - start) sign-scaled, A = mean |v|, D = max |v| — simple and monotone.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from robots.base import RobotSpec
from vadcli.errors import InvalidInputError
from vadcli.types import VAD, FloatArray, Task, Trajectory

if TYPE_CHECKING:
    import torch


class ToyRobot:
    spec = RobotSpec(
        name="toy",
        backend="torch",
        state_names=("x", "v"),
        control_names=("u",),
        feature_names=("x", "v", "goal", "dt"),
        dt_bounds_s=(0.05, 0.3),
        nominal_dt_s=0.1,
        network_hidden=(4, 8),
    )
    control_time_exponents = (2.0,)
    success_projection_weights = (1.0,)

    def sample_task(self, rng: np.random.Generator) -> Task:
        return Task(robot="toy", params={"goal": float(rng.uniform(0.5, 1.0))})

    def validate_task(self, task: Task) -> None:
        if task.robot != self.spec.name or "goal" not in task.params:
            raise InvalidInputError(f"not a toy task: {task.params}")

    def horizon(self, task: Task) -> int:
        return 10

    def initial_state(self, task: Task) -> FloatArray:
        return np.zeros(2)

    def initial_controls(self, task: Task) -> FloatArray:
        goal = float(task.params["goal"])
        u = 4.0 * goal / (self.horizon(task) * self.spec.nominal_dt_s) ** 2 / 2.0
        controls = np.zeros((10, 1))
        controls[:5, 0], controls[5:, 0] = u, -u
        return controls

    def task_tensor(self, tasks: list[Task]) -> torch.Tensor:
        import torch

        return torch.tensor([[float(t.params["goal"])] for t in tasks], dtype=torch.float64)

    def rollout(
        self, initial: torch.Tensor, controls: torch.Tensor, dt: torch.Tensor, active: torch.Tensor
    ) -> torch.Tensor:
        import torch

        state = initial
        states = [state]
        for k in range(controls.shape[1]):
            v = state[:, 1] + 2.0 * controls[:, k, 0] * dt
            x = state[:, 0] + dt * v
            new = torch.stack([x, v], -1)
            state = torch.where(active[:, k, None], new, state)
            states.append(state)
        return torch.stack(states, 1)

    def torch_success_error(self, final_states: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        return (final_states[:, 0] - task[:, 0]).abs() / 0.05 - 1.0

    def torch_base_cost(self, controls: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        weights = active.to(controls.dtype)
        return (controls.abs().sum(-1) * weights).sum(-1) / weights.sum(-1)

    def torch_features(self, states: torch.Tensor, dt: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        import torch

        steps = states.shape[1] - 1
        goal = task[:, None, :].expand(-1, steps, 1)
        return torch.cat([states[:, 1:], goal, dt[:, None, None].expand(-1, steps, 1)], -1)

    def features(self, trajectory: Trajectory) -> FloatArray:
        steps = trajectory.steps
        goal = np.full((steps, 1), float(trajectory.task.params["goal"]))
        return np.concatenate([trajectory.states[1:], goal, trajectory.dts[:, None]], axis=1)

    def success_error(self, trajectory: Trajectory) -> float:
        return abs(float(trajectory.states[-1, 0]) - float(trajectory.task.params["goal"])) / 0.05 - 1.0

    def perceive(self, trajectory: Trajectory) -> VAD:
        v = trajectory.states[1:, 1]
        values = np.array([np.mean(v) * 2.0 - 1.0, np.mean(np.abs(v)) * 2.0 - 1.0, np.max(np.abs(v)) - 1.0])
        return VAD.from_array(np.clip(values, -1.0, 1.0))
