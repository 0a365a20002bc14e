"""MIT-mode motors by model and firmware: their ranges and what their firmware replies, each
row with its source.  A name is looked up as written or in lower case (``AK80-6`` as
``ak80-6``).

The firmware families differ in the reply (:data:`FAMILIES`):

- ``cubemars``: CubeMars/T-Motor AK firmware.  6 bytes on the V1/V1.1/V2 firmware DFKI's
  driver speaks; 8 on the firmware of the current manual (V1.0.18): temperature + 40 and an
  error code.  Some firmware replies on the motor's own id (``reply_on: motor``).
- ``katz``: Ben Katz's motorcontrol (bgkatz/motorcontrol), the Mini Cheetah's: on CAN_MASTER,
  7 bytes since July 2023 (byte 6 the bus voltage), 6 before; its ranges are the firmware's
  own settings, so it has no preset.
- ``damiao``: Damiao's MIT mode: the state in byte 0's high nibble, two temperatures in
  bytes 6 and 7, no error byte; clear-error is a special frame of its own.
"""

from __future__ import annotations

from typing import NamedTuple


class MitRanges(NamedTuple):
    """A motor's ranges: position, velocity and torque over [-max, max] (rad, rad/s, N m),
    kp over [0, kp_max] (N m/rad) and kd over [0, kd_max] (N m s/rad)."""

    p_max: float
    v_max: float
    t_max: float
    kp_max: float = 500.0
    kd_max: float = 5.0


class Family(NamedTuple):
    """A firmware family's defaults: the reply's length and the temperature's offset."""

    reply_length: int
    temperature_offset: int  # deg C added to the temperature byte's value (CubeMars: 40)


FAMILIES: dict[str, Family] = {
    "cubemars": Family(8, 40),
    "katz": Family(7, 0),
    "damiao": Family(8, 0),
}


class Preset(NamedTuple):
    ranges: MitRanges
    family: str
    reply_length: int
    source: str


MANUAL = "CubeMars AK Series Driver Manual V1.0.18, p. 63 (MIT mode ranges)"
DFKI = "DFKI mini-cheetah-motor-driver-socketcan 0.4.3, canmotorlib.py (parameters by firmware)"
DAMIAO = "damiao-motor 1.0.6 (jia-xie/python-damiao-driver), core/motor.py, its Limit_Param table"


def _manual(v_max: float, t_max: float) -> Preset:
    return Preset(MitRanges(12.5, v_max, t_max), "cubemars", 8, MANUAL)


def _dfki(p_max: float, v_max: float, t_max: float, reply_length: int = 6) -> Preset:
    return Preset(MitRanges(p_max, v_max, t_max), "cubemars", reply_length, DFKI)


def _damiao(p_max: float, v_max: float, t_max: float) -> Preset:
    return Preset(MitRanges(p_max, v_max, t_max), "damiao", 8, DAMIAO)


PRESETS: dict[str, Preset] = {
    # the current manual's ten models, P ±12.5 rad, Kp 0-500, Kd 0-5 (8-byte reply)
    "ak10-9": _manual(50.0, 65.0),
    "ak60-6": _manual(45.0, 15.0),
    "ak70-10": _manual(50.0, 25.0),
    "ak80-6": _manual(76.0, 12.0),
    "ak80-9": _manual(50.0, 18.0),
    "ak80-64": _manual(8.0, 144.0),
    "ak80-8": _manual(37.5, 32.0),
    "ak45-36": _manual(6.0, 34.0),
    "ak45-10": _manual(20.0, 8.0),
    "ak40-10": _manual(45.5, 5.0),
    # earlier firmware, by DFKI's table (6-byte reply; AK10-9 V1.1's has temperature and error)
    "ak80-6-v1": _dfki(95.5, 45.0, 18.0),
    "ak80-6-v1.1": _dfki(12.5, 22.5, 12.0),
    "ak80-6-v2": _dfki(12.5, 76.0, 12.0),
    "ak80-9-v1.1": _dfki(12.5, 22.5, 18.0),
    "ak80-9-v2": _dfki(12.5, 25.64, 18.0),
    "ak70-10-v1.1": _dfki(12.5, 50.0, 24.0),
    "ak10-9-v1.1": _dfki(12.5, 50.0, 65.0, 8),
    # Damiao's factory ranges (PMAX, VMAX, TMAX registers 21-23), Kp 0-500, Kd 0-5
    "dm-j3507": _damiao(12.566, 50.0, 5.0),
    "dm-j4310": _damiao(12.5, 30.0, 10.0),
    "dm-j4310p": _damiao(12.5, 50.0, 10.0),
    "dm-j4340": _damiao(12.5, 10.0, 28.0),
    "dm-j4340p": _damiao(12.5, 10.0, 28.0),
    "dm-j6006": _damiao(12.5, 45.0, 20.0),
    "dm-j8006": _damiao(12.5, 45.0, 40.0),
    "dm-j8009": _damiao(12.5, 45.0, 54.0),
    "dm-j10010l": _damiao(12.5, 25.0, 200.0),
}


def preset(name: str) -> Preset | None:
    """The preset ``name`` names, as written or in lower case; None if there is none."""
    return PRESETS.get(name) or PRESETS.get(name.lower())


def known() -> str:
    """The presets, as an error message names them (all of them would not fit a line)."""
    return f"one of docs/protocols.md's {len(PRESETS)} (ak80-9, dm-j4310 ...)"
