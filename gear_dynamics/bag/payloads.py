"""A tick's outputs as the CDR payloads of the node's topics, built once with numpy and struct.

One owner for what each output topic carries per tick (the node publishes these bytes and
records them as they are; the offline twin and run-up record the same): the 100 Hz values, the
sample batches, the bearing forces, the sensors. No message objects, no second serialisation:
the bytes are what rclpy would have serialised (tested field for field against it).
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from gear_dynamics.bag import cdr
from gear_dynamics.bag.layout import (
    accel_layout,
    BEARING_TOPICS,
    BEARINGS,
    ENCODERS,
    FRAME_ID,
    JOINT_NAMES,
    pack_samples,
    TACHOMETER,
)
from gear_dynamics.realtime import Batch, VirtualGearPair
from gear_dynamics.sensors import AccelerometerBank, levels, shaft_angles, Tachometer


class TickPayloads:
    """The payloads of one tick of output topics ``keys`` (keys of ``bag.layout.TOPICS``).

    Parameters
    ----------
    keys : collection of str
        The output topics to build (a topic not listed costs nothing).
    accelerometers : AccelerometerBank, optional
        The channels of ``accel_samples`` / ``accel_rms`` (their filter states advance with
        each batch).
    tachometer : Tachometer, optional
        The pulses of ``tachometer``.
    """

    def __init__(self, keys: Collection[str], accelerometers: AccelerometerBank | None = None,
                 tachometer: Tachometer | None = None) -> None:
        self.keys = frozenset(keys)
        self.accelerometers = accelerometers if accelerometers and accelerometers.channels \
            else None
        self.tachometer = tachometer
        self._accel_layout = (accel_layout(self.accelerometers.names) if self.accelerometers
                              else None)

    def of(self, sim: VirtualGearPair, batch: Batch,
           reduction: str = 'mean') -> list[tuple[str, bytes, int]]:
        """(topic key, CDR payload, log time ns) of a non-empty batch's outputs, in order.

        Per tick at the last sample's stamp; each batch at its first sample's (a tachometer
        batch at its first pulse; none without a pulse).
        """
        keys = self.keys
        tick = sim.tick_outputs(batch, reduction)
        t = tick.t_ns
        first = int(batch.t_ns[0])
        n = batch.index.size
        out = [('dte', cdr.float64(tick.dte), t)]
        if 'dte_peak_to_peak' in keys:
            out.append(('dte_peak_to_peak', cdr.float64(tick.dte_peak_to_peak), t))
        out.append(('mesh_force', cdr.wrench_stamped(t, FRAME_ID, tick.force_xyz,
                                                     (tick.moment_x, 0.0, 0.0)), t))
        for key, force, frame in zip(BEARING_TOPICS, tick.bearings, JOINT_NAMES):
            if key in keys:
                out.append((key, cdr.wrench_stamped(t, frame, force, (0.0, 0.0, 0.0)), t))
        out += [('impact_state', cdr.uint8(tick.regime), t),
                ('joint_states', cdr.joint_state(t, JOINT_NAMES, *tick.joints), t)]
        stamp, data = pack_samples(batch.t_ns, batch.dte, batch.dte_rate, batch.mesh_force)
        out.append(('dte_samples', cdr.point_cloud(stamp, FRAME_ID, n, data), first))
        if 'bearing_samples' in keys:
            _, forces = BEARINGS.pack(batch.t_ns, *batch.bearing_force.T)
            out.append(('bearing_samples',
                        cdr.point_cloud(stamp, FRAME_ID, n, forces, BEARINGS), first))
        if self.accelerometers is not None and 'accel_samples' in keys:
            bank = self.accelerometers
            bank.phys = sim.phys
            accel = bank.respond(batch)
            _, data = self._accel_layout.pack(batch.t_ns, *accel.T)
            out += [('accel_samples', cdr.point_cloud(stamp, FRAME_ID, n, data,
                                                      self._accel_layout), first),
                    ('accel_rms', cdr.joint_state(t, bank.names, *levels(accel)), t)]
        if self.tachometer is not None and 'tachometer' in keys:
            self.tachometer.phys = sim.phys
            pulses, number = self.tachometer.pulses(batch)
            if pulses.size:
                p0, data = TACHOMETER.pack(pulses, number.astype(float))
                out.append(('tachometer', cdr.point_cloud(p0, self.tachometer.spec.shaft,
                                                          pulses.size, data, TACHOMETER),
                            int(pulses[0])))
        if 'encoder_samples' in keys:
            _, angles = ENCODERS.pack(batch.t_ns, *shaft_angles(sim.phys, batch.mesh_phase,
                                                                batch.rotation_te))
            out.append(('encoder_samples', cdr.point_cloud(stamp, FRAME_ID, n, angles, ENCODERS),
                        first))
        return out


def per_sample_payloads(batch: Batch) -> np.ndarray:
    """Every sample of a batch as its own ``dte_full`` payload (rows of uint8, one a message)."""
    return cdr.vector3_stamped_batch(batch.t_ns, batch.dte, batch.dte_rate, batch.mesh_force,
                                     FRAME_ID)
