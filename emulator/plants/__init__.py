"""Friction plants: pure numerics, one interface (:class:`emulator.plants.base.Plant`)."""

from __future__ import annotations

from drive.errors import ConfigError
from emulator.plants.base import Plant
from emulator.plants.coulomb import CoulombParams, CoulombPlant
from emulator.plants.hydraulic import HydraulicParams, HydraulicPlant
from emulator.plants.lugre import LuGreParams, LuGrePlant

PLANTS = ("coulomb", "lugre", "hydraulic")

__all__ = [
    "PLANTS",
    "CoulombParams",
    "CoulombPlant",
    "HydraulicParams",
    "HydraulicPlant",
    "LuGreParams",
    "LuGrePlant",
    "Plant",
    "make_plant",
]


def make_plant(name: str) -> Plant:
    """A plant with the paper's parameters, by name."""
    if name == "coulomb":
        return CoulombPlant()
    if name == "lugre":
        return LuGrePlant()
    if name == "hydraulic":
        return HydraulicPlant()
    raise ConfigError(f"unknown plant {name!r}; expected one of {', '.join(PLANTS)}")
