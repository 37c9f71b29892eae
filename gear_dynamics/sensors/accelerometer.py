"""Virtual accelerometers on the bearing housings.

A channel sits on the housing of one body's bearings (``pinion`` or ``gear``) and measures
along a direction d of the paper's frame. Its signal is the force those bearings transmit to
the housing in that direction, F_d = d . F_b (N, ``PhysicalParams.bearing_forces``), through a
modal model of the housing: a sum of modes, each a mass-spring-damper driven by the force,

    A(s) = sum_k g_k s^2 / (s^2 + 2 zeta_k w_k s + w_k^2),      (m/s^2)/N,

with w_k = 2 pi f_k. The modal gain g_k is the mode's accelerance above its resonance (the
inverse of its modal mass, 1/kg); at the resonance |A| = g_k / (2 zeta_k). A channel without
modes gives the body's own acceleration d . A_i (m/s^2): the rigid housing limit.

After the housing come the sensor's parts, in this order: white noise of a given RMS (m/s^2,
at the sample rate), a second-order Butterworth low-pass at the sensor's bandwidth (Hz) and the
sensitivity (mV/g: the signal in volts; 0 keeps m/s^2).

The modes are stepped exactly on the full-rate grid for a force that is the cubic Hermite of
its sampled values and rates between samples (the force rate is exact, from the integrated
state). What that costs in accuracy was measured against the analytical FRF for a sinusoidal
force (``test/test_accelerometers.py``): within 0.15 % up to a tenth of the sample rate f_s and
0.8 % at f_s / 4 for a 5 kHz mode at 20 kHz; a tenth of that for a 1.5 kHz mode.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math
import re
from typing import Any

import numpy as np

from gear_dynamics.model.validation import check_real, ParameterError
from gear_dynamics.sensors.kernels import modal_response

#: Standard gravity, m/s^2: what ``sensitivity`` (mV/g) refers to.
STANDARD_GRAVITY = 9.80665
#: The bodies a channel can sit on, in the order of the bearing forces (pinion X, Y, Z, gear
#: X, Y, Z).
BODIES = ('pinion', 'gear')
_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*\Z')


@dataclass(frozen=True)
class HousingMode:
    """One mode of the housing's transfer path from a bearing force to an acceleration.

    Parameters
    ----------
    frequency : float
        Natural frequency f_k, Hz (> 0).
    damping : float
        Damping ratio zeta_k (0 < zeta_k <= 1).
    gain : float
        Modal gain g_k, (m/s^2)/N: the accelerance above the resonance (1 / modal mass).
    """

    frequency: float
    damping: float
    gain: float
    key: str = field(default='mode', compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'frequency',
                           check_real(f'{self.key}.frequency', self.frequency, lo=0.0,
                                      lo_open=True))
        object.__setattr__(self, 'damping',
                           check_real(f'{self.key}.damping', self.damping, lo=0.0, hi=1.0,
                                      lo_open=True))
        object.__setattr__(self, 'gain', check_real(f'{self.key}.gain', self.gain))

    def accelerance(self, f_hz: np.ndarray | float) -> np.ndarray:
        """G s^2 / (s^2 + 2 zeta w s + w^2) at s = 2 pi i f: (m/s^2)/N, complex."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        w = 2.0 * np.pi * self.frequency
        return self.gain * s * s / (s * s + 2.0 * self.damping * w * s + w * w)

    def to_dict(self) -> dict[str, float]:
        """JSON-ready: frequency Hz, damping ratio, gain (m/s^2)/N."""
        return {'frequency': self.frequency, 'damping': self.damping, 'gain': self.gain}


@dataclass(frozen=True)
class Accelerometer:
    """One virtual accelerometer channel.

    Parameters
    ----------
    name : str
        Channel name: a field of ``accel_samples`` and a key of ``accel_rms`` (letters, digits,
        underscores; starts with a letter).
    bearing : str
        ``pinion`` or ``gear``: whose bearing housing it sits on.
    direction : tuple of float
        Measuring direction in the paper's frame (X, Y, Z); normalised here.
    modes : tuple of HousingMode
        The housing's modal transfer path; empty: the body acceleration itself.
    sensitivity : float
        mV/g; 0 (default) gives the signal in m/s^2, otherwise in V.
    noise : float
        RMS of white sensor noise, m/s^2 (before the bandwidth filter).
    bandwidth : float
        The sensor's -3 dB low-pass, Hz (second-order Butterworth); 0: none. Below half the
        sample rate.
    """

    name: str
    bearing: str = 'pinion'
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    modes: tuple[HousingMode, ...] = ()
    sensitivity: float = 0.0
    noise: float = 0.0
    bandwidth: float = 0.0

    def __post_init__(self) -> None:
        key = f'accelerometers.{self.name}'
        if not isinstance(self.name, str) or not _NAME.match(self.name) or self.name == 't':
            raise ParameterError('accelerometers.names', self.name,
                                 'letters, digits and underscores, starting with a letter, '
                                 "not 't'")
        if self.bearing not in BODIES:
            raise ParameterError(f'{key}.bearing', self.bearing, ' or '.join(BODIES))
        try:
            d = tuple(float(v) for v in self.direction)
        except (TypeError, ValueError):
            raise ParameterError(f'{key}.direction', self.direction,
                                 'three real numbers (X, Y, Z)') from None
        norm = math.sqrt(sum(v * v for v in d)) if len(d) == 3 else 0.0
        if not (math.isfinite(norm) and norm > 0.0):
            raise ParameterError(f'{key}.direction', self.direction,
                                 'three finite real numbers, not all 0 (X, Y, Z)')
        object.__setattr__(self, 'direction', tuple(v / norm for v in d))
        modes = tuple(m if isinstance(m, HousingMode) else HousingMode(**m, key=f'{key}.modes')
                      for m in self.modes)
        object.__setattr__(self, 'modes', modes)
        for name in ('sensitivity', 'noise', 'bandwidth'):
            object.__setattr__(self, name, check_real(f'{key}.{name}', getattr(self, name),
                                                      lo=0.0))

    @property
    def unit(self) -> str:
        """The unit of the channel's signal: ``m/s^2``, or ``V`` with a sensitivity."""
        return 'V' if self.sensitivity > 0.0 else 'm/s^2'

    @property
    def scale(self) -> float:
        """Signal per m/s^2: 1, or the sensitivity in V per m/s^2."""
        return self.sensitivity * 1e-3 / STANDARD_GRAVITY if self.sensitivity > 0.0 else 1.0

    def accelerance(self, f_hz: np.ndarray | float) -> np.ndarray:
        """The housing's transfer path at f (Hz), (m/s^2)/N: the sum of its modes."""
        f = np.asarray(f_hz, dtype=float)
        return sum((m.accelerance(f) for m in self.modes), np.zeros(f.shape, complex))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: what :func:`accelerometers_from` reads back."""
        out = asdict(self)
        out['direction'] = list(self.direction)
        out['modes'] = [m.to_dict() for m in self.modes]
        return out


#: One radial channel per bearing housing (Z: perpendicular to both shafts, the direction of
#: the largest mesh-force component), each with one housing mode: 5 kHz, 5 % damping, a
#: 4 kg modal mass (0.25 (m/s^2)/N). A placeholder to fit to the rig's FRF or impact test.
DEFAULT_ACCELEROMETERS = (
    Accelerometer('pinion_radial', 'pinion', (0.0, 0.0, 1.0),
                  (HousingMode(5000.0, 0.05, 0.25),)),
    Accelerometer('gear_radial', 'gear', (0.0, 0.0, 1.0),
                  (HousingMode(5000.0, 0.05, 0.25),)),
)


def accelerometers_from(value: Any) -> tuple[Accelerometer, ...]:
    """Channels from their dicts (:meth:`Accelerometer.to_dict`: metadata, parameter files).

    Raises :class:`ParameterError` naming the key of a value out of range.
    """
    if value is None:
        return ()
    out = []
    for item in value:
        if isinstance(item, Accelerometer):
            out.append(item)
            continue
        if not isinstance(item, dict) or 'name' not in item:
            raise ParameterError('accelerometers', item, 'a mapping with a name')
        known = {'name', 'bearing', 'direction', 'modes', 'sensitivity', 'noise', 'bandwidth'}
        if unknown := set(item) - known:
            raise ParameterError(f'accelerometers.{item["name"]}', sorted(unknown),
                                 f'keys among {sorted(known)}')
        out.append(Accelerometer(**{**item, 'modes': tuple(item.get('modes', ()))}))
    names = [a.name for a in out]
    if len(set(names)) != len(names):
        raise ParameterError('accelerometers.names', names, 'distinct names')
    return tuple(out)


class _Channel:
    """A channel's discretised filters and running state on one sample grid."""

    def __init__(self, channel: Accelerometer, h: float, seed: int, index: int) -> None:
        from scipy.linalg import expm
        self.spec = channel
        body = BODIES.index(channel.bearing)
        self.columns = slice(3 * body, 3 * body + 3)
        self.direction = np.array(channel.direction)
        n = len(channel.modes)
        self.phi = np.empty((n, 2, 2))
        self.gamma = np.empty((n, 4, 2))
        self.out_c = np.empty((n, 2))
        self.out_d = np.empty(n)
        for k, mode in enumerate(channel.modes):
            w = 2.0 * math.pi * mode.frequency
            z = mode.damping
            # The state (q, q') and a chain of four integrators whose first output is the
            # input polynomial's s^j / j!: one exponential gives phi and every gamma_j.
            aug = np.zeros((6, 6))
            aug[0, 1] = 1.0
            aug[1, 0], aug[1, 1], aug[1, 2] = -w * w, -2.0 * z * w, mode.gain
            aug[2, 3] = aug[3, 4] = aug[4, 5] = 1.0
            e = expm(aug * h)
            self.phi[k] = e[:2, :2]
            self.gamma[k] = e[:2, 2:6].T
            self.out_c[k] = (-w * w, -2.0 * z * w)
            self.out_d[k] = mode.gain
        self.state = np.zeros((n, 2))
        self.prev = np.zeros(3)
        self.rng = np.random.default_rng([seed, index])
        self.sos = None
        if channel.bandwidth > 0.0:
            from scipy.signal import butter
            fs = 1.0 / h
            if not channel.bandwidth < 0.5 * fs:
                raise ParameterError(f'accelerometers.{channel.name}.bandwidth',
                                     channel.bandwidth,
                                     f'0 (none) or below half the sample rate ({0.5 * fs:g} Hz)')
            self.sos = butter(2, channel.bandwidth, fs=fs, output='sos')
        self.zi: np.ndarray | None = None

    def restart(self) -> None:
        """Forget the past: modes at their static deflection, filter at the next value."""
        self.prev[:] = 0.0
        self.zi = None


class AccelerometerBank:
    """The channels of one twin, stepped batch by batch on its full-rate grid.

    Parameters
    ----------
    channels : sequence of Accelerometer
        The channels, in output order.
    phys : PhysicalParams
        The gear set (bearing stiffness and damping, masses) the batches come from.
    sample_rate : float
        The full-rate grid, Hz.
    seed : int
        Seed of the sensor noise (each channel its own stream): the same seed, the same noise,
        however the samples are cut into batches.
    """

    def __init__(self, channels: tuple[Accelerometer, ...], phys: Any, sample_rate: float,
                 seed: int = 0) -> None:
        self.channels = tuple(channels)
        self.phys = phys
        self.sample_rate = float(sample_rate)
        self.seed = int(seed)
        h = 1.0 / self.sample_rate
        self._h = h
        self._state = [_Channel(c, h, self.seed, i) for i, c in enumerate(self.channels)]
        self._next_index: int | None = None

    @property
    def names(self) -> tuple[str, ...]:
        """The channel names, in output order."""
        return tuple(c.name for c in self.channels)

    def respond(self, batch: Any) -> np.ndarray:
        """The channels' signals at the batch's samples: shape (n, channels), m/s^2 or V.

        ``batch``: a :class:`gear_dynamics.realtime.Batch` (its ``index``, ``state``,
        ``bearing_force`` and ``mesh_force``); see :meth:`respond_to`.
        """
        phys = self.phys
        body_acc = phys.body_accelerations(batch.bearing_force, batch.mesh_force)
        rate = (phys.bearing_force_rates(batch.state, body_acc)
                if any(ch.phi.shape[0] for ch in self._state) else None)
        return self.respond_to(batch.index, batch.bearing_force, rate, body_acc)

    def respond_to(self, index: np.ndarray, bearing_force: np.ndarray,
                   bearing_force_rate: np.ndarray | None,
                   body_acceleration: np.ndarray) -> np.ndarray:
        """The channels' signals from the bearing forces and the body accelerations.

        Parameters
        ----------
        index : numpy.ndarray
            Sample indices on the grid (int). Samples that do not follow the last call's
            (skipped samples) restart the channels there.
        bearing_force, bearing_force_rate : numpy.ndarray
            Shape (n, 6): pinion X, Y, Z, gear X, Y, Z; N and N/s (the rate may be None when
            no channel has modes).
        body_acceleration : numpy.ndarray
            Shape (n, 6), m/s^2, in the same order.

        Returns
        -------
        numpy.ndarray
            Shape (n, channels): m/s^2, or V for a channel with a sensitivity.
        """
        n = index.size
        out = np.zeros((n, len(self.channels)))
        if n == 0 or not self.channels:
            return out
        if self._next_index is not None and int(index[0]) != self._next_index:
            for ch in self._state:
                ch.restart()
        self._next_index = int(index[-1]) + 1
        for j, ch in enumerate(self._state):
            col = out[:, j]
            d = ch.direction
            if ch.phi.shape[0] == 0:
                col += body_acceleration[:, ch.columns] @ d
            else:
                u = np.ascontiguousarray(bearing_force[:, ch.columns] @ d)
                du = np.ascontiguousarray(bearing_force_rate[:, ch.columns] @ d)
                modal_response(u, du, self._h, ch.phi, ch.gamma, ch.out_c, ch.out_d,
                               ch.state, ch.prev, col)
            spec = ch.spec
            if spec.noise > 0.0:
                col += spec.noise * ch.rng.standard_normal(n)
            if ch.sos is not None:
                from scipy.signal import sosfilt, sosfilt_zi
                if ch.zi is None:
                    ch.zi = sosfilt_zi(ch.sos) * col[0]
                col[:], ch.zi = sosfilt(ch.sos, col, zi=ch.zi)
            if spec.sensitivity > 0.0:
                col *= spec.scale
        return out


def levels(signals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each channel's RMS, largest absolute value and mean over a tick (``accel_rms``).

    ``signals`` shape (n, channels), n > 0: what :meth:`AccelerometerBank.respond` gives.
    """
    n = signals.shape[0]
    return (np.sqrt(np.einsum('ij,ij->j', signals, signals) / n), np.abs(signals).max(axis=0),
            signals.sum(axis=0) / n)
