"""A rig run simulated by the twin: what a rig's accelerometer and tachometer would record.

The real-time core driven through a speed ramp and then a slow +-``drift`` sine about
``speed`` (rad/s), a housing accelerometer (one mode, sensor noise, the sensor's band) on
the pinion bearing sampled on the core's grid, the 10-per-rev tachometer of the pinion's
exact angle (with its vibration), that angle itself and the twin's own, the mesh phase over Z1
(the rigid rotation, what the twin's own TSA takes): the reference a rig's tachometer is
checked against. An as-manufactured pair (random pitch errors of 1 um rms on
both members, 1 um of runout: what makes a real healthy pair's TSA residual more than noise),
healthy or with a crack of ``loss`` on pinion tooth ``tooth``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gear_dynamics.model.faults import MemberFaults, ToothFaults
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import VirtualGearPair
from gear_dynamics.realtime.config import RealtimeConfig
from gear_dynamics.sensors.accelerometer import Accelerometer, AccelerometerBank, HousingMode
from gear_dynamics.sensors.encoders import shaft_angles, Tachometer, TachometerSpec


def housing(sample_rate: float) -> Accelerometer:
    """The rig's accelerometer: on the pinion housing, one 6 kHz mode, 2 m/s^2 rms of noise
    before the sensor's band (12 kHz, or 0.4 of a lower sample rate)."""
    return Accelerometer('housing', 'pinion', (0.0, 0.0, 1.0), (HousingMode(6000.0, 0.05, 0.25),),
                         noise=2.0, bandwidth=min(12000.0, 0.4 * sample_rate))
#: Its stamps start here, ns (a rig's clock).
T0_NS = 1_700_000_000_000_000_000
PER_REV = 10


@dataclass
class RigRun:
    """One run: the accelerometer's samples, the pinion's exact angle, the tachometer."""

    t_ns: np.ndarray           # the samples' stamps, int ns
    accel: np.ndarray          # m/s^2
    angle: np.ndarray          # the pinion's exact angle at t_ns, with its vibration, rad
    phase: np.ndarray          # the mesh phase phi at t_ns (the twin's own angle, Z1 times), rad
    dte: np.ndarray            # the twin's DTE lambda_n at t_ns, m
    pulses_ns: np.ndarray      # the tachometer's exact pulse times, int ns
    pulse_number: np.ndarray   # each pulse's number k (angle 2 pi k / N)
    speed: np.ndarray          # the commanded pinion speed at t_ns, rad/s
    torque: float              # N*m
    phys: PhysicalParams


_rng = np.random.default_rng(11)
#: The as-manufactured errors of both members (the ``test_fault_signatures`` pair's).
AS_MADE = {m: MemberFaults(pitch_errors=tuple(1e-6 * _rng.standard_normal(z)), runout=1e-6)
           for m, z in PhysicalParams().geometry.teeth.items()}


def crack(loss: float, tooth: int = 7) -> ToothFaults:
    """The as-made pair with a crack of ``loss`` on pinion tooth ``tooth`` (none for 0)."""
    base = AS_MADE['pinion']
    pinion = MemberFaults(tooth, loss, 'drive', 0.0, base.pitch_errors, base.runout) \
        if loss else base
    return ToothFaults(pinion=pinion, gear=AS_MADE['gear'])


def rig_run(loss: float = 0.0, *, seconds: float = 6.0, ramp_s: float = 1.0,
            speed: float = 350.0, drift: float = 0.03, drift_period_s: float = 4.0,
            sample_rate: float = 40000.0, seed: int = 3, torque: float = 96.25,
            chunk_s: float = 0.01) -> RigRun:
    """Simulate a rig run (see the module docstring); the ramp from 0.8 ``speed`` to it."""
    phys = PhysicalParams(faults=crack(loss))
    start = 0.8 * speed
    sim = VirtualGearPair(phys, start, torque=torque,
                          config=RealtimeConfig(sample_rate=sample_rate))
    bank = AccelerometerBank((housing(sample_rate),), phys, sample_rate, seed=seed)
    tach = Tachometer(TachometerSpec('pinion', PER_REV), phys)
    parts: dict[str, list] = {k: [] for k in ('t', 'a', 'angle', 'phase', 'dte', 'speed', 'p',
                                              'k')}
    chunk = int(round(sample_rate * chunk_s))
    n = int(round(seconds * sample_rate))
    i = 0
    while i < n:
        t = i / sample_rate
        w = start + (speed - start) * t / ramp_s if t < ramp_s else speed * (
            1.0 + drift * np.sin(2 * np.pi * (t - ramp_s) / drift_period_s))
        sim.command_speed(w)
        b = sim.advance_to_index(min(i + chunk, n), catch_up=False)
        sim.take_events()
        pulses, numbers = tach.pulses(b)
        parts['t'].append(b.t_ns)
        parts['a'].append(bank.respond(b)[:, 0])
        parts['angle'].append(shaft_angles(phys, b.mesh_phase, b.rotation_te)[0])
        parts['phase'].append(b.mesh_phase)
        parts['dte'].append(b.dte)
        parts['speed'].append(np.full(b.t_ns.size, b.pinion_speed))
        parts['p'].append(pulses)
        parts['k'].append(numbers)
        i = min(i + chunk, n)
    c = {k: np.concatenate(v) for k, v in parts.items()}
    return RigRun(c['t'] + T0_NS, c['a'], c['angle'], c['phase'], c['dte'], c['p'] + T0_NS,
                  c['k'], c['speed'], torque, phys)


def jittered(pulses_ns: np.ndarray, rms_s: float = 2e-6, seed: int = 0) -> np.ndarray:
    """Pulse times with a tachometer's timing jitter (Gaussian, ``rms_s`` s)."""
    rng = np.random.default_rng(seed)
    return pulses_ns + np.round(rng.normal(0.0, rms_s, pulses_ns.size) * 1e9).astype(np.int64)
