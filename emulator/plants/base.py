"""The interface every plant implements."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol


class Plant(Protocol):
    """A friction plant stepped with a torque held over each step (zero-order hold)."""

    @property
    def position(self) -> float: ...

    @property
    def velocity(self) -> float: ...

    def reset(self, position: float = 0.0, velocity: float = 0.0) -> None: ...

    def step(self, torque: float, dt: float) -> None: ...

    def state(self) -> tuple[float, ...]:
        """Full state vector, position and velocity first."""
        ...

    def set_state(self, state: Sequence[float]) -> None: ...

    def derivative(self, state: Sequence[float], torque: float) -> list[float]:
        """Continuous-time right-hand side, for reference solutions."""
        ...

    def nominal_friction(self) -> tuple[float, float]:
        """The ``(theta1, theta2)`` of eq. (1) that this plant's friction corresponds to."""
        ...
