"""The run record beside a traffic log: what a replay needs that the bus does not carry.

``runs/x.blf`` gets ``runs/x.blf.run.json``, written before the first frame and again at
the end: the settings as the run read them (file and command-line keys), each CiA 402
drive's rated torque as its set-up read it (0x6076), and, at the end, each axis's final
estimates.  Nothing of it goes on the bus, where the ids belong to the drives; the log
stays a pure record of the bus, which a player replays as it is.  ``drive tune`` and
``drive report`` read the log with these settings, and the online candidate is checked
against the final estimates.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drive.errors import ConfigError
from drive.files import read_capped

if TYPE_CHECKING:
    from drive.runtime.axis import Axis
    from drive.settings.controller import DriveSettings

SUFFIX = ".run.json"
FORMAT = 1
MAX_BYTES = 1 << 20


def record_path(log: str | Path) -> Path:
    p = Path(log)
    return p.with_name(p.name + SUFFIX)


@dataclass
class RunRecord:
    """``settings``: the settings' keys as the run read them; ``rated_torque`` and
    ``estimates`` by axis name."""

    settings: dict[str, Any]
    source: str = ""  # the settings file, or "defaults"
    rated_torque: dict[str, float] = field(default_factory=dict)
    estimates: dict[str, dict[str, float | int | None]] = field(default_factory=dict)
    stop_reason: str = ""

    def write(self, log: str | Path) -> Path:
        """Written whole or not at all (a run killed mid-write leaves the previous one)."""
        path = record_path(log)
        body = {"format": FORMAT, **self.__dict__}
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(body, indent=2, default=str) + "\n")
        os.replace(tmp, path)
        return path


def read_record(log: str | Path) -> RunRecord | None:
    """The record beside ``log``, if there is one."""
    path = record_path(log)
    if not path.exists():
        return None
    try:
        body = json.loads(read_capped(path, "a run record", MAX_BYTES))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not a run record (JSON): {exc}") from None
    settings = body.get("settings") if isinstance(body, dict) else None
    if not isinstance(settings, dict) or body.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a run record of format {FORMAT} (expected a settings mapping)")
    try:
        return RunRecord(
            dict(body["settings"]),
            str(body.get("source", "")),
            {str(k): float(v) for k, v in (body.get("rated_torque") or {}).items()},
            {str(k): dict(v) for k, v in (body.get("estimates") or {}).items()},
            str(body.get("stop_reason", "")),
        )
    except (TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{path}: a run record with a malformed field: {exc}") from None


class Recorder:
    """Keeps the record of one run beside its log: at the start (the settings, the rated
    torques the set-up read) and at the end (the final estimates)."""

    def __init__(
        self, log: str | Path, settings: DriveSettings, source: str, keys: dict[str, Any] | None = None
    ) -> None:
        """``keys``: the settings as the record keeps them, where not ``settings``'s own (a
        run on several buses: :func:`drive.settings.buses.recorded`)."""
        self.log = Path(log)
        self.record = RunRecord(keys if keys is not None else dataclasses.asdict(settings), source)
        self.error: str | None = None  # a record that could not be written (the run goes on)

    def _write(self) -> None:
        try:
            self.record.write(self.log)
        except OSError as exc:
            self.error = f"{record_path(self.log)}: not written: {exc.strerror or exc}"

    def started(self, axes: list[Axis]) -> None:
        self.record.rated_torque = {
            a.name: rated for a in axes if (rated := getattr(a.profile, "rated", None)) is not None
        }
        self._write()

    def ended(self, axes: list[Axis], reason: str) -> None:
        self.record.estimates = {
            a.name: {
                "x2hat": a.ctrl.observer.x2hat,
                "theta1_hat": a.ctrl.observer.theta1_hat,
                "theta2_hat": a.ctrl.observer.theta2_hat,
                "last_sample": a.sample,
            }
            for a in axes
        }
        self.record.stop_reason = reason
        self._write()
