"""The tick's CDR payloads (bag/payloads.py) decode to the messages rclpy would have sent.

The node publishes and records these bytes instead of building rclpy messages: every output topic,
tick after tick (the accelerometer filters and the tachometer carrying state across ticks),
deserialised by rclpy equals the message built field by field, and differs in length by CDR's
trailing padding at most.
"""

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import Float64, UInt8  # noqa: E402

from gear_dynamics.bag.layout import (  # noqa: E402
    accel_layout,
    BEARING_TOPICS,
    ENCODERS,
    FRAME_ID,
    JOINT_NAMES,
    TACHOMETER,
    TOPICS,
)
from gear_dynamics.bag.payloads import per_sample_payloads, TickPayloads  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.realtime import VirtualGearPair  # noqa: E402
from gear_dynamics.ros import messages as M  # noqa: E402
from gear_dynamics.sensors import (  # noqa: E402
    AccelerometerBank,
    DEFAULT_ACCELEROMETERS,
    DEFAULT_TACHOMETER,
    shaft_angles,
    Tachometer,
)

pytestmark = pytest.mark.ros


def _twin():
    sim = VirtualGearPair(PhysicalParams(), 392.7, torque=96.25)
    sim.anchor(10**18)
    return (sim, AccelerometerBank(DEFAULT_ACCELEROMETERS, sim.phys, sim.config.sample_rate, 3),
            Tachometer(DEFAULT_TACHOMETER, sim.phys))


def _messages(sim, bank, tach, batch):
    """The node's messages of a tick as it built them before (rclpy objects)."""
    tick = sim.tick_outputs(batch, 'mean')
    t, t_ns = tick.t_ns, batch.t_ns
    out = {'dte': Float64(data=tick.dte), 'dte_peak_to_peak': Float64(data=tick.dte_peak_to_peak),
           'mesh_force': M.wrench(t, tick.force_xyz, tick.moment_x),
           'impact_state': UInt8(data=tick.regime), 'joint_states': M.joint_state(t, *tick.joints),
           'dte_samples': M.samples_cloud(t_ns, batch.dte, batch.dte_rate, batch.mesh_force),
           'bearing_samples': M.bearing_cloud(t_ns, batch.bearing_force)}
    for key, force, frame in zip(BEARING_TOPICS, tick.bearings, JOINT_NAMES):
        out[key] = M.wrench(t, force, 0.0, frame)
    accel = bank.respond(batch)
    out['accel_samples'] = M.cloud(accel_layout(bank.names), FRAME_ID, t_ns, *accel.T)
    out['accel_rms'] = M.channel_levels(t, bank.names, accel)
    pulses, number = tach.pulses(batch)
    if pulses.size:
        out['tachometer'] = M.cloud(TACHOMETER, tach.spec.shaft, pulses, number.astype(float))
    out['encoder_samples'] = M.cloud(ENCODERS, FRAME_ID, t_ns, *shaft_angles(
        sim.phys, batch.mesh_phase, batch.rotation_te))
    return out


def test_every_output_payload_decodes_to_the_message_rclpy_would_have_sent():
    sim, bank, tach = _twin()
    ref_sim, ref_bank, ref_tach = _twin()
    payloads = TickPayloads(set(TOPICS), bank, tach)
    seen = set()
    for _ in range(25):                   # a tachometer pulse in some ticks, not in others
        batch = sim.advance_to(sim.time + 0.01)
        ref_batch = ref_sim.advance_to(ref_sim.time + 0.01)
        got = {key: data for key, data, _ in payloads.of(sim, batch)}
        ref = _messages(ref_sim, ref_bank, ref_tach, ref_batch)
        assert set(got) == set(ref)
        for key, msg in ref.items():
            assert deserialize_message(got[key], type(msg)) == msg, key
            assert abs(len(got[key]) - len(serialize_message(msg))) <= 3, key
        seen |= set(got)
    assert 'tachometer' in seen and 'accel_samples' in seen


def test_a_topic_left_out_is_not_built():
    sim, bank, tach = _twin()
    keys = {'dte', 'mesh_force', 'impact_state', 'joint_states', 'dte_samples'}
    got = [key for key, _, _ in TickPayloads(keys, bank, tach).of(
        sim, sim.advance_to(sim.time + 0.05))]
    assert got == ['dte', 'mesh_force', 'impact_state', 'joint_states', 'dte_samples']


def test_the_per_sample_payloads_are_the_samples():
    from geometry_msgs.msg import Vector3Stamped
    sim, _, _ = _twin()
    batch = sim.advance_to(sim.time + 0.01)
    rows = per_sample_payloads(batch)
    assert rows.shape[0] == batch.index.size
    for i in (0, rows.shape[0] - 1):
        msg = deserialize_message(rows[i].tobytes(), Vector3Stamped)
        assert (msg.vector.x, msg.vector.y, msg.vector.z) == (
            batch.dte[i], batch.dte_rate[i], batch.mesh_force[i])
        assert M.nanoseconds(msg.header.stamp) == batch.t_ns[i]
