"""What a real axis adds to a plant: the encoder's direction, end stops, a load, cogging, a
torque constant that is off.

:class:`MechanicalAxis` wraps any plant. The drive applies ``k u``; the axis adds
``- load - m g l sin(x) - Tc sin(N x)`` and, beyond its travel, a spring-damper wall that
only pushes; the encoder reads ``direction * x``. The added torques are held over a step
from its start, as the drive holds its own. While the axis is in a wall the step is cut
into sub-steps short against the wall's stiffness and damping, so that a stiff stop stays
stable on a light axis (a held spring force is stable for ``omega h`` well below 2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from emulator.plants.base import Plant

SUB_STEP = 0.2  # omega h (and damping rate h) of each sub-step in a wall
MAX_SUB_STEPS = 10000


class MechanicalAxis:
    """``plant`` (its state in the axis's own frame) with the axis's additions; position and
    velocity as the encoder reads them."""

    def __init__(
        self,
        plant: Plant,
        inertia: float,
        direction: int = 1,
        travel: tuple[float, float] | None = None,
        wall: tuple[float, float] = (1e4, 1.0),
        load: float = 0.0,
        gravity: float = 0.0,
        cogging: tuple[float, int] = (0.0, 0),
        gain: float = 1.0,
    ) -> None:
        """``travel``: as the encoder reads it; ``wall``: stiffness (N m/rad) and damping
        (N m s/rad); ``gravity``: m g l, N m; ``cogging``: Tc (N m) and its periods N."""
        self.plant = plant
        self.direction = float(direction)
        if travel is None:
            self.low, self.high = -math.inf, math.inf
        else:
            ends = sorted((direction * travel[0], direction * travel[1]))
            self.low, self.high = ends[0], ends[1]
        self.stiffness, self.damping = wall
        self.load = load
        self.gravity = gravity
        self.cogging, self.periods = cogging[0], float(cogging[1])
        self.gain = gain
        self.walled = travel is not None
        # the wall's rate (its natural frequency, or its damping's): sets the sub-steps
        self.wall_rate = max(math.sqrt(self.stiffness / inertia), self.damping / inertia)

    @property
    def position(self) -> float:
        return self.direction * self.plant.position

    @property
    def velocity(self) -> float:
        return self.direction * self.plant.velocity

    @property
    def bristle(self) -> float:
        """The LuGre plant's bristle deflection, else 0."""
        value: float = getattr(self.plant, "bristle", 0.0)
        return value

    def nominal_friction(self) -> tuple[float, float]:
        return self.plant.nominal_friction()

    def reset(self, position: float = 0.0, velocity: float = 0.0) -> None:
        self.plant.reset(self.direction * position, self.direction * velocity)

    def state(self) -> tuple[float, ...]:
        """The plant's state in the axis's own frame."""
        return self.plant.state()

    def set_state(self, state: Sequence[float]) -> None:
        self.plant.set_state(state)

    def added(self, x: float, v: float) -> float:
        """The torque the axis adds at position ``x`` and speed ``v`` (its own frame)."""
        torque = -self.load
        if self.gravity:
            torque -= self.gravity * math.sin(x)
        if self.cogging:
            torque -= self.cogging * math.sin(self.periods * x)
        if x > self.high:
            torque += min(0.0, -self.stiffness * (x - self.high) - self.damping * v)
        elif x < self.low:
            torque += max(0.0, -self.stiffness * (x - self.low) - self.damping * v)
        return torque

    def derivative(self, state: Sequence[float], torque: float) -> list[float]:
        return self.plant.derivative(state, self.gain * torque + self.added(state[0], state[1]))

    def step(self, torque: float, dt: float) -> None:
        plant = self.plant
        u = self.gain * torque
        x = plant.position
        if not self.walled:
            plant.step(u + self.added(x, plant.velocity), dt)
            return
        if self.low <= x <= self.high:  # free of the walls at the step's start
            before = plant.state()
            plant.step(u + self.added(x, plant.velocity), dt)
            if self.low <= plant.position <= self.high:
                return
            plant.set_state(before)  # it reached a wall within the step: again, cut short
        n = min(MAX_SUB_STEPS, max(1, math.ceil(dt * self.wall_rate / SUB_STEP)))
        h = dt / n
        for _ in range(n):
            plant.step(u + self.added(plant.position, plant.velocity), h)
