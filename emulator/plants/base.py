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


class PlantState:
    """State storage shared by the plants: ``_x1``, ``_x2`` and, per plant, ``_x3``.

    ``_x3`` is the LuGre bristle deflection or the hydraulic load pressure; the Coulomb
    plant has none (``STATES = 2``).
    """

    STATES = 3

    def __init__(self) -> None:
        self._x1 = 0.0
        self._x2 = 0.0
        self._x3 = 0.0

    @property
    def position(self) -> float:
        return self._x1

    @property
    def velocity(self) -> float:
        return self._x2

    def reset(self, position: float = 0.0, velocity: float = 0.0, third: float = 0.0) -> None:
        self._x1 = position
        self._x2 = velocity
        self._x3 = third

    def state(self) -> tuple[float, ...]:
        return (self._x1, self._x2, self._x3)[: self.STATES]

    def set_state(self, state: Sequence[float]) -> None:
        self.reset(*(float(v) for v in state[: self.STATES]))
