"""The motor the emulated drive plays: its friction model and parameters, its inertia, and
what a real axis adds to the paper's plants (``emulator run``'s settings, and each axis's).

Units are absolute: the inertia in kg m^2, torques in N m, the viscous coefficient in
N m s/rad. The defaults are the paper's plants, whose inertia is 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from drive.core.hydraulic_observer import HydraulicCoefficients
from drive.settings.schema import Checked, FieldError, Ranges

Plant = Literal["coulomb", "lugre", "hydraulic"]

TORQUE: tuple[float, float] = (0.0, 1e6)  # N m
SLOPE: tuple[float, float] = (1e-3, 1e6)  # vartheta, s/rad


@dataclass(frozen=True)
class CoulombFriction(Checked):
    """Eq. (1): ``viscous x2 + coulomb tanh(vartheta x2)``."""

    RANGES: ClassVar[Ranges] = {"viscous": TORQUE, "coulomb": TORQUE, "vartheta": SLOPE}

    viscous: float = 0.4  # N m s/rad
    coulomb: float = 1.0  # N m
    vartheta: float = 100.0  # s/rad, the tanh's slope


@dataclass(frozen=True)
class LuGreFriction(Checked):
    """The LuGre model, by the names of the paper's Table 1 (its values the defaults)."""

    RANGES: ClassVar[Ranges] = {
        "sigma0": (1e-3, 1e9),
        "sigma1": TORQUE,
        "sigma2": TORQUE,
        "fc": TORQUE,
        "fs": TORQUE,
        "vs": (1e-9, 1e3),
    }

    sigma0: float = 1e5  # bristle stiffness, N m/rad
    sigma1: float = math.sqrt(1e5)  # bristle damping, N m s/rad
    sigma2: float = 0.4  # viscous, N m s/rad
    fc: float = 1.0  # Coulomb, N m
    fs: float = 1.5  # static (stiction), N m
    vs: float = 0.001  # Stribeck speed, rad/s

    def rules(self) -> None:
        """Stiction at least the Coulomb level: the Stribeck curve falls from one to the other."""
        if self.fs < self.fc:
            raise FieldError("fs", f"expected at least fc ({self.fc:g}), got {self.fs:g}")


@dataclass(frozen=True)
class HydraulicSystem(Checked):
    """Section 4: ``J x2' = a1 x3 - viscous x2 - coulomb tanh(vartheta x2)``,
    ``x3' = -a2 x2 - a3 x3 + u``."""

    RANGES: ClassVar[Ranges] = {"viscous": TORQUE, "coulomb": TORQUE, "vartheta": SLOPE}

    viscous: float = 0.4
    coulomb: float = 1.0
    vartheta: float = 100.0
    coefficients: HydraulicCoefficients = field(default_factory=HydraulicCoefficients)


@dataclass(frozen=True)
class Mechanics(Checked):
    """What a real axis adds to any plant: the encoder's direction, end stops, a load, cogging
    and a torque constant that is off. Each is off by default."""

    RANGES: ClassVar[Ranges] = {
        "travel": (-1e6, 1e6),
        "wall_stiffness": (1e-3, 1e9),
        "wall_damping": (0.0, 1e9),
        "load_torque": (-1e6, 1e6),
        "gravity_torque": (-1e6, 1e6),
        "cogging_torque": (0.0, 1e6),
        "cogging_periods": (0, 100000),
        "torque_gain": (1e-3, 1e3),
    }

    direction: Literal[1, -1] = 1  # -1: the encoder counts against positive torque
    travel: list[float] | None = None  # [low, high], rad as the encoder reads; walls beyond
    wall_stiffness: float = 1e4  # N m/rad, the end stops' spring
    wall_damping: float = 1.0  # N m s/rad, while the axis is in a wall
    load_torque: float = 0.0  # N m, constant, against positive torque
    gravity_torque: float = 0.0  # N m: m g l, the load's weight at its lever: m g l sin(x)
    cogging_torque: float = 0.0  # N m: Tc sin(N x)
    cogging_periods: int = 0  # N, cogging periods a revolution
    torque_gain: float = 1.0  # the drive applies k u (a torque constant off by k)

    def rules(self) -> None:
        """Travel is a low and a high end; cogging has its periods."""
        if self.travel is not None and not (len(self.travel) == 2 and self.travel[0] < self.travel[1]):
            raise FieldError("travel", f"expected [low, high] with low < high, got {self.travel}")
        if self.cogging_torque and not self.cogging_periods:
            raise FieldError("cogging_periods", "expected at least 1 with a cogging_torque, got 0")

    @property
    def ideal(self) -> bool:
        """Nothing added: the paper's plant as it is."""
        return self == Mechanics()


@dataclass(frozen=True)
class PlantFields(Checked):
    """The emulated motor: which plant, its parameters and inertia, what the axis adds, and
    its state at the start (as the encoder reads it)."""

    RANGES: ClassVar[Ranges] = {
        "inertia": (1e-9, 1e6),
        "initial_position": (-1000000.0, 1000000.0),
        "initial_velocity": (-10000.0, 10000.0),
    }

    plant: Plant = "lugre"
    inertia: float = 1.0  # kg m^2
    initial_position: float = 0.1
    initial_velocity: float = 0.5
    coulomb: CoulombFriction = field(default_factory=CoulombFriction)
    lugre: LuGreFriction = field(default_factory=LuGreFriction)
    hydraulic: HydraulicSystem = field(default_factory=HydraulicSystem)
    mechanics: Mechanics = field(default_factory=Mechanics)
