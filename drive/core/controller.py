"""One controller tick: observer update, tracking law, saturation.

The same object runs in the offline simulation, over the CAN bus and in replays of logged
traffic, so the three give the same numbers from the same positions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from mypy_extensions import mypyc_attr

from drive.core.encoder import CountCell
from drive.core.envelope import Envelope, EnvelopeConfig
from drive.core.excitation import ExcitationMonitor
from drive.core.hydraulic_observer import HydraulicCoefficients, HydraulicObserver
from drive.core.laws import HydraulicLaw, MechanicalLaw, TrackingGains
from drive.core.observer import FrictionObserver, ObserverParams, ObserverState, paper_initial_state
from drive.core.reference import Reference
from drive.core.terms import AxisTerms, PositionTerms
from drive.core.units import round_to_step
from drive.errors import ConfigError, SafetyFault

InitialConditions = Literal["paper", "estimates"]
Law = Literal["sampled", "paper"]


@dataclass(frozen=True)
class ControllerConfig:
    """Everything a controller tick needs besides the reference.

    Attributes:
        dt: Sample time in seconds.
        observer: Observer gain and ``vartheta``.
        gains: Target error dynamics of the tracking law.
        inertia: Known inertia ``J``; the command is ``J u`` (N m for a motor).
        torque_limit: Symmetric command limit in N m; ``inf`` for none.
        initial: ``"paper"``: integral states zero (large first command); ``"estimates"``:
            start from ``initial_estimates``.
        initial_estimates: Speed and parameter estimates used with ``initial="estimates"``.
        excitation_window: Window of the excitation monitor, seconds.
        hydraulic: Coefficients of the hydro-mechanical model; ``None`` for a motor.
        theta2_bound: Known upper bound of ``th2`` (Assumption 2), hydraulic only.
        pressure_gain: Pressure-loop gain of the hydraulic cascade.
        torque_resolution: Step of the command as the drive receives it (the scale of
            the DBC's torque signal); the observer is fed the command so rounded.
            ``None``: no rounding.
        speed_bound: An estimated speed beyond this (rad/s) is divergence: safe stop.
        theta_bound: A parameter estimate beyond this in magnitude is divergence too.
        law: ``"sampled"``: eq. (22) evaluated at the middle of the sample the command
            will be held over (``docs/sampled-law.md``); ``"paper"``: at the sample, as
            the paper's continuous-time law reads.
        position_quantum: The encoder's count, rad: the observer's position is then held
            within the inner half of each count's cell (:class:`~drive.core.encoder.CountCell`,
            ``docs/sampled-law.md``); ``None``: positions taken as exact.
        envelope: The window, speed and slew limits and the runaway check the command
            is kept within (:mod:`drive.core.envelope`); ``None``: none.
        terms: The position torques (load, gravity, cogging) the observer estimates and
            the law cancels (:mod:`drive.core.terms`); ``None``: the paper's model alone.
    """

    dt: float = 1e-3
    observer: ObserverParams = field(default_factory=ObserverParams)
    gains: TrackingGains = field(default_factory=TrackingGains)
    inertia: float = 1.0
    torque_limit: float = 100.0
    initial: InitialConditions = "paper"
    initial_estimates: ObserverState = field(default_factory=ObserverState)
    excitation_window: float = 2.0
    hydraulic: HydraulicCoefficients | None = None
    theta2_bound: float = 1.5
    pressure_gain: float = 300.0
    torque_resolution: float | None = None
    speed_bound: float = 1e3
    theta_bound: float = 1e4
    law: Law = "sampled"
    position_quantum: float | None = None
    envelope: EnvelopeConfig | None = None
    terms: AxisTerms | None = None

    def __post_init__(self) -> None:
        if not (self.dt > 0.0 and math.isfinite(self.dt)):
            raise ConfigError(f"dt must be a finite number > 0, got {self.dt!r}")
        if not (self.inertia > 0.0 and math.isfinite(self.inertia)):
            raise ConfigError(f"inertia must be a finite number > 0, got {self.inertia!r}")
        if not self.torque_limit > 0.0:
            raise ConfigError(f"torque_limit must be > 0, got {self.torque_limit!r}")
        if self.position_quantum is not None and not self.position_quantum > 0.0:
            raise ConfigError(f"position_quantum must be > 0 or None, got {self.position_quantum!r}")
        if self.torque_resolution is not None and not self.torque_resolution > 0.0:
            raise ConfigError(f"torque_resolution must be > 0 or None, got {self.torque_resolution!r}")
        if self.initial not in ("paper", "estimates"):
            raise ConfigError(f"initial must be 'paper' or 'estimates', got {self.initial!r}")
        if self.law not in ("sampled", "paper"):
            raise ConfigError(f"law must be 'sampled' or 'paper', got {self.law!r}")
        if self.terms is not None and self.terms.any and self.hydraulic is not None:
            raise ConfigError("terms: the hydro-mechanical observer takes no position terms")


@mypyc_attr(allow_interpreted_subclasses=True)  # subclassed by scripts and tests
class AdaptiveController:
    """Adaptive friction compensation from position alone, stepped on the drive's samples.

    Each position the drive reports is taken by :meth:`observe`, with the number of drive
    samples since the previous one and the torque the drive held over them; :meth:`command`
    then gives the torque to hold from that sample on.  :meth:`step` is both for one sample
    with the previous command held (the offline loop).
    """

    def __init__(
        self,
        config: ControllerConfig,
        reference: Reference,
        quantize: Callable[[float], float] | None = None,
    ) -> None:
        """``quantize``, if given, replaces the rounding to ``config.torque_resolution``: the
        command as the drive decodes it (a float32 signal, say)."""
        self.config = config
        self.reference = reference
        self.dt = config.dt
        self.inertia = config.inertia
        self.limit = config.torque_limit
        self.resolution = config.torque_resolution
        self.quantize = quantize
        self.observer: FrictionObserver
        terms = config.terms
        scale = config.torque_limit / config.inertia  # the input's scale, rad/s^2
        self.terms = PositionTerms(terms, scale) if terms is not None and terms.any else None
        if config.hydraulic is None:
            self.observer = FrictionObserver(config.observer, None, self.terms)
            self.law: MechanicalLaw | HydraulicLaw = MechanicalLaw(config.gains, self.terms is not None)
        else:
            self.observer = HydraulicObserver(config.observer, config.hydraulic, config.theta2_bound)
            self.law = HydraulicLaw(config.gains, config.hydraulic, config.pressure_gain)
        self.excitation = ExcitationMonitor(config.excitation_window, config.dt, config.observer.vartheta)
        q = config.position_quantum
        self.cell = None if q is None else CountCell(q)
        e = config.envelope
        self.envelope = None if e is None else Envelope(e, config.dt, config.inertia, config.torque_limit)
        # read on every sample: looked up once
        self._midpoint = config.law == "sampled"
        self._bounds = (config.speed_bound, config.theta_bound)
        self._rounds = quantize is not None or self.resolution is not None  # else as_sent is the identity
        self._integral = config.gains.alpha0 > 0.0
        self.z = 0.0  # the integral of the tracking error y - r (rad s), with an integral gain
        self._samples = 0  # drive samples the last position came after
        self.tick = 0  # positions observed
        self.sample = 0  # drive samples since the first position: the reference's time is sample * dt
        self.position = 0.0
        self.r = 0.0
        self.torque = 0.0
        self.saturated = False

    def as_sent(self, torque: float) -> float:
        """The command as the drive will decode it (the observer is fed this)."""
        if self.quantize is not None:
            return self.quantize(torque)
        if self.resolution is not None:
            return round_to_step(torque, self.resolution)
        return torque

    @property
    def tracking_error(self) -> float:
        """``r - x1`` at the last command (the paper's plotted sign)."""
        return self.r - self.position

    def observe(self, position: float, samples: int = 1, torque_sum: float | None = None) -> None:
        """Take the position measured ``samples`` drive samples after the previous one.

        Args:
            position: Position measured at that sample, in the plant's unit (rad).
            samples: Drive samples since the previous position (ignored on the first).
            torque_sum: Sum over those samples of the torque the drive applied in each;
                ``None``: the last command, held over all of them.

        Raises:
            SafetyFault: the observer state is no longer finite, or beyond its bounds; the
                position or the estimated speed outside the envelope (:class:`EnvelopeStop`).
        """
        obs = self.observer
        cell = self.cell
        if self.tick == 0:
            if self.config.initial == "paper":
                obs.reset(paper_initial_state(self.config.observer, position))
            else:
                obs.reset(self.config.initial_estimates)
            if cell is not None:
                cell.start(position)
        else:
            if torque_sum is None:
                torque_sum = self.torque * samples
            h = samples * self.dt
            dy = position - self.position if cell is None else cell.increment(position, h * obs.x2hat)
            terms = self.terms
            if terms is not None:  # held at the sample's start, as the input is
                terms.regress(self.position)
            # exact over any number of samples with x2hat held: u is the mean input
            obs.update(dy, torque_sum / (samples * self.inertia), h)
            self.sample += samples
            speed_bound, theta_bound = self._bounds
            # one chain of comparisons, false for NaN and inf too, so the tick pays for no
            # finiteness check (a non-finite hydraulic x3hat reaches x2hat the next sample)
            if not (
                -speed_bound <= obs.x2hat <= speed_bound
                and -theta_bound <= obs.theta1_hat <= theta_bound
                and -theta_bound <= obs.theta2_hat <= theta_bound
                and (terms is None or terms.largest() <= theta_bound)
            ):
                if not obs.is_finite():
                    raise SafetyFault(f"observer state is not finite at sample {self.sample}")
                raise SafetyFault(
                    f"observer diverging at sample {self.sample}: x2hat = {obs.x2hat:.3g}, "
                    f"th1hat = {obs.theta1_hat:.3g}, th2hat = {obs.theta2_hat:.3g}"
                    + ("" if terms is None else f", largest term {terms.largest():.3g}")
                    + f" (bounds {speed_bound:g}, {theta_bound:g})"
                )
        self._samples = samples if self.tick else 0
        env = self.envelope
        if env is not None and env.checks:
            env.check(position, obs.x2hat, self.sample, samples if self.tick else 0)
        self.excitation.update(obs.x2hat, obs.tanh_x2hat)
        self.position = position
        self.tick += 1

    def command(self) -> float:
        """The command to hold from the last observed sample on, within the torque limit.

        With the sampled law, eq. (22) is evaluated at the middle of the coming sample:
        the observer's speed already is the mean speed over the sample it is held for
        (its exact-increment update makes it so), and the position and the reference are
        taken there too, the position predicted with the model's acceleration under the
        torque held until now.

        Raises:
            SafetyFault: the law's output is not a number; a runaway (:class:`EnvelopeStop`).
        """
        obs = self.observer
        t = self.sample * self.dt
        r, rd, rdd = self.reference(t)
        self.r = r
        y = self.position
        if self._integral and not self.saturated:  # frozen while saturated: no wind-up
            self.z += (y - r) * self._samples * self.dt
        if self._midpoint:
            h = self.dt
            acc = obs.acceleration(self.torque / self.inertia)
            y = y + 0.5 * h * obs.x2hat - 0.125 * h * h * acc  # x1(t + h/2), x2hat(t) being x2(t + h/2)
            r, rd, rdd = self.reference(t + 0.5 * h)
        torque = self.inertia * self.law(obs, y, r, rd, rdd, self.z)
        if torque != torque:  # NaN would pass the clamp below as -limit
            raise SafetyFault(f"torque command is not finite at sample {self.sample}")
        limit = self.limit
        self.saturated = not -limit <= torque <= limit
        if self.saturated:
            torque = limit if torque > 0.0 else -limit
        env = self.envelope
        if env is not None:  # the default envelope's runaway check alone costs a comparison a sample
            if env.shapes:
                shaped = env.shape(torque, self.torque, self.position, obs.x2hat)
                # judged on the law's own torque, sent as it asked: the envelope's braking is no runaway
                sent = self.saturated and shaped == torque
                env.runaway(torque, sent, self.r - self.position, self.position, self.sample)
                torque = shaped
            elif self.saturated:
                env.runaway(torque, True, self.r - self.position, self.position, self.sample)
            else:
                env.stretch = 0
        if self._rounds:
            torque = self.as_sent(torque)
        self.torque = torque
        return torque

    def step(self, position: float, applied_torque: float | None = None) -> float:
        """One sample: :meth:`observe` with ``applied_torque`` (else the last command) held
        over it, then :meth:`command`."""
        self.observe(position, 1, applied_torque)
        return self.command()
