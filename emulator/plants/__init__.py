"""Friction plants: pure numerics, one interface (:class:`emulator.plants.base.Plant`)."""

from __future__ import annotations

from drive.errors import ConfigError
from drive.settings.plant import PlantFields
from emulator.plants.axis import MechanicalAxis
from emulator.plants.base import Plant
from emulator.plants.coulomb import CoulombPlant
from emulator.plants.hydraulic import HydraulicPlant
from emulator.plants.lugre import LuGrePlant

PLANTS = ("coulomb", "lugre", "hydraulic")

__all__ = [
    "PLANTS",
    "CoulombPlant",
    "HydraulicPlant",
    "LuGrePlant",
    "MechanicalAxis",
    "Plant",
    "make_plant",
    "plant_of",
]


def plant_of(model: PlantFields, name: str | None = None) -> Plant:
    """The plant ``model`` describes (``name``: another of its plants): its parameters and
    inertia, and, where the axis adds anything, wrapped in a :class:`MechanicalAxis` (the
    paper's plant stays bare)."""
    kind = model.plant if name is None else name
    j = model.inertia
    plant: Plant
    if kind == "coulomb":
        plant = CoulombPlant(model.coulomb, j)
    elif kind == "lugre":
        plant = LuGrePlant(model.lugre, j)
    elif kind == "hydraulic":
        plant = HydraulicPlant(model.hydraulic, j)
    else:
        raise ConfigError(f"unknown plant {kind!r}; expected one of {', '.join(PLANTS)}")
    m = model.mechanics
    if m.ideal:
        return plant
    return MechanicalAxis(
        plant,
        j,
        m.direction,
        None if m.travel is None else (m.travel[0], m.travel[1]),
        (m.wall_stiffness, m.wall_damping),
        m.load_torque,
        m.gravity_torque,
        (m.cogging_torque, m.cogging_periods),
        m.torque_gain,
    )


def make_plant(name: str) -> Plant:
    """A plant with the paper's parameters, by name."""
    if name == "coulomb":
        return CoulombPlant()
    if name == "lugre":
        return LuGrePlant()
    if name == "hydraulic":
        return HydraulicPlant()
    raise ConfigError(f"unknown plant {name!r}; expected one of {', '.join(PLANTS)}")
