"""The faults the emulated drive injects, seeded (``faults:`` in the emulator's settings)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from drive.settings.schema import Checked, Ranges


@dataclass(frozen=True)
class FaultSettings(Checked):
    """Seeded faults on the emulated drive's feedback path and state (``faults:``); each off
    by default, from ``start_s`` of plant time; rates are probabilities per feedback frame."""

    RANGES: ClassVar[Ranges] = {
        "start_s": (0.0, 10000000.0),
        "delay_samples": (0, 1000),
        "silence_s": (0.0, 10000000.0),
        "glitch_counts": (-2147483648, 2147483647),
        "applied_lag_statuses": (0, 1000),
        "drop_rate": (0.0, 1.0),
        "duplicate_rate": (0.0, 1.0),
        "corrupt_rate": (0.0, 1.0),
        "stale_rate": (0.0, 1.0),
        "reorder_rate": (0.0, 1.0),
        "foreign_torque": (-10000.0, 10000.0),
    }

    seed: int = 0
    start_s: float = 1.0
    drop_rate: float = 0.0  # feedback frame not sent
    duplicate_rate: float = 0.0  # feedback frame sent twice
    corrupt_rate: float = 0.0  # a copy with one bit flipped after the CRC, before the frame
    stale_rate: float = 0.0  # the previous frame (old counter) sent again before the frame
    reorder_rate: float = 0.0  # frame held back and sent after the next one
    delay_samples: int = 0  # from start_s, every frame sent this many samples late
    silence_s: float = 0.0  # from start_s, no feedback at all for this long
    glitch_counts: int = 0  # at start_s, the encoder jumps by this many counts
    drive_fault: bool = False  # at start_s, the drive faults by itself ("Injected")
    # at start_s, the drive disables itself with no error (an ODrive drops to IDLE, a CiA 402
    # drive to switch on disabled), as after a brown-out of its power stage
    drive_disable: bool = False
    # from the start, the drive's reports of the applied torque say what it applied this
    # many status periods before (its positions stay on time)
    applied_lag_statuses: int = 0
    # from start_s, the drive applies this torque (N m) on top of the commands, as from a
    # second sender the controller cannot see (behind a gateway): only its reports tell
    foreign_torque: float = 0.0

    @property
    def any(self) -> bool:
        return any(
            (
                self.drop_rate,
                self.duplicate_rate,
                self.corrupt_rate,
                self.stale_rate,
                self.reorder_rate,
                self.delay_samples,
                self.silence_s,
                self.glitch_counts,
                self.drive_fault,
                self.drive_disable,
                self.applied_lag_statuses,
                self.foreign_torque,
            )
        )
