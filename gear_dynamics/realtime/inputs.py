"""Measured inputs: stamped speed and torque from a rig, filtered and placed on the sample grid.

A rig's drive reports its speed (an encoder, ``sensor_msgs/JointState``) and a torque flange its
torque (``geometry_msgs/WrenchStamped``), each with the time it was measured. The twin applies a
measurement at the sample of its stamp plus a transport delay ``d``, never at its arrival, so
network jitter does not reach the model.

The speed filter
----------------
Encoder noise must not become steps in the mesh frequency. The speed applied at time t is

    omega(t) = y(t - d),  y = first-order low-pass (time constant T) of the measured speed x,

with x taken as the straight line between consecutive stamps. The filter is evaluated exactly at
each stamp (the ramp-invariant discretisation of ``T y' + y = x``, exact for the interpolated
input whatever the stamp spacing) and the applied speed is the straight line between those
values: a chain of speed ramps, so the mesh phase and the speed stay continuous. Its documented
errors against the true speed s(t):

* a steady ramp s = r t is followed with the lag ``r * T`` (after a few T), exactly;
* white measurement noise of standard deviation sigma, sampled every Delta, reaches the applied
  speed with the standard deviation ``sigma * sqrt(Delta / (2 T))`` for Delta << T;
* T = 0 applies the measurements as they are (linear between stamps).

A measurement whose sample ``stamp + d`` is already past when it arrives (d shorter than the
transport latency) is applied at the next sample boundary and counted as late.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from gear_dynamics.model.validation import check_real

#: What can drive the speed and the torque: the command topics, or a measured signal.
SPEED_SOURCES = ('command', 'joint_state')
TORQUE_SOURCES = ('command', 'wrench')


@dataclass(frozen=True)
class InputConfig:
    """How measured inputs are applied.

    Parameters
    ----------
    delay : float
        Transport delay d added to every stamp, s: a measurement acts at ``stamp + delay``.
    stale_after : float
        A measured input older than this (stamp + delay behind the model's time) is stale: the
        last value holds and the node counts it on /diagnostics, s.
    speed_time_constant : float
        Time constant T of the speed filter, s (0: no filtering).
    """

    delay: float = 0.02
    stale_after: float = 0.5
    speed_time_constant: float = 0.01

    def __post_init__(self) -> None:
        check_real('delay', self.delay, lo=0.0, hi=10.0)
        check_real('stale_after', self.stale_after, lo=1e-3, hi=3600.0)
        check_real('speed_time_constant', self.speed_time_constant, lo=0.0, hi=100.0)


@dataclass
class SpeedFilter:
    """First-order low-pass of a piecewise-linear input, exact at irregular stamps.

    Parameters
    ----------
    time_constant : float
        T, s (0: the output is the input).
    """

    time_constant: float
    stamp_ns: int | None = None
    x: float = 0.0
    y: float = 0.0

    def update(self, stamp_ns: int, x: float) -> float:
        """Add a measurement x (any unit) at ``stamp_ns``; returns the filter output there.

        The first measurement starts the filter at rest on it. Stamps must increase.
        """
        if self.stamp_ns is None or self.time_constant == 0.0:
            self.stamp_ns, self.x, self.y = stamp_ns, x, x
            return x
        dt = (stamp_ns - self.stamp_ns) * 1e-9
        q = dt / self.time_constant
        e = math.exp(-q)
        # Exact response of T y' + y = x over one linear piece of x (ramp invariance):
        # y1 = e y0 + (1 - g) x1 + (g - e) x0 with g = (1 - e) / q.
        g = -math.expm1(-q) / q if q > 1e-12 else 1.0 - 0.5 * q
        self.y = e * self.y + (1.0 - g) * x + (g - e) * self.x
        self.stamp_ns, self.x = stamp_ns, x
        return self.y


#: Intervals of a measured stream its period is the median of (renewed each as many).
PERIOD_WINDOW = 64
#: An interval beyond this many periods is a gap: measurements the node did not take.
GAP_PERIODS = 1.5


@dataclass
class MeasuredInput:
    """One measured input stream: ordering, staleness, and the counts /diagnostics shows.

    Attributes
    ----------
    last_stamp_ns : int or None
        Stamp of the newest accepted measurement, ns.
    first_stamp_ns : int or None
        Stamp of the first, ns: with ``period_ns`` the slots of a regular stream, every one
        ``received`` or ``missing``.
    received, late, out_of_order, stale_episodes : int
        Accepted measurements; those applied after their sample; those older than the newest
        (dropped); times the input went stale.
    stale : bool
        Whether the input is stale now.
    missing : int
        Measurements a regular stream skipped, estimated from its stamps: a gap of k periods
        (k >= 2, to the nearest period) counts k - 1. A rig's DAQ bridge publishes every channel
        at a fixed rate, so this is what the node did not take (lost in transport or to a full
        history) though no message names its sequence number; 0 for an irregular stream.
    period_ns : int or None
        The stream's period, ns: the median of :data:`PERIOD_WINDOW` intervals, renewed by
        every regular window of :data:`PERIOD_WINDOW` (None until one is: an irregular stream
        has none).
    """

    last_stamp_ns: int | None = None
    first_stamp_ns: int | None = None
    received: int = 0
    late: int = 0
    out_of_order: int = 0
    stale_episodes: int = 0
    stale: bool = False
    missing: int = 0
    period_ns: int | None = None
    _intervals: list[int] = field(default_factory=list, repr=False)

    def accept(self, stamp_ns: int) -> bool:
        """Whether a measurement at ``stamp_ns`` is newer than the last (counted either way)."""
        last = self.last_stamp_ns
        if last is not None and stamp_ns <= last:
            self.out_of_order += 1
            return False
        if last is not None:
            self._count_gap(stamp_ns - last)
        else:
            self.first_stamp_ns = stamp_ns
        self.last_stamp_ns = stamp_ns
        self.received += 1
        self.stale = False
        return True

    def _count_gap(self, interval: int) -> None:
        period = self.period_ns
        # A stream whose intervals scatter by more than a third of the period is not regular:
        # its gaps say nothing of what was lost.
        if period is not None and interval > GAP_PERIODS * period:
            self.missing += int(round(interval / period)) - 1
        else:
            self._intervals.append(interval)
            if len(self._intervals) == PERIOD_WINDOW:
                ordered = sorted(self._intervals)
                median = ordered[PERIOD_WINDOW // 2]
                spread = ordered[3 * PERIOD_WINDOW // 4] - ordered[PERIOD_WINDOW // 4]
                # A regular window sets the period; an irregular one (a burst of losses, a
                # stalled sender) keeps the one known, whose gaps it still counts.
                if spread <= median / 3:
                    if self.period_ns is None:      # the gaps before the period was known
                        self.missing += sum(int(round(i / median)) - 1 for i in ordered
                                            if i > GAP_PERIODS * median)
                    self.period_ns = median
                self._intervals.clear()

    def check_stale(self, now_ns: int, config: InputConfig) -> bool:
        """Mark the input stale if its newest measurement acts more than ``stale_after`` ago.

        Returns True when it has just gone stale (one episode counted).
        """
        if self.last_stamp_ns is None or self.stale:
            return False
        age = (now_ns - self.last_stamp_ns) * 1e-9 - config.delay
        if age > config.stale_after:
            self.stale = True
            self.stale_episodes += 1
            return True
        return False
