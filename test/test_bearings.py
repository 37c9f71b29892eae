"""Bearing forces: what each body's bearings transmit to the housing, F = K x + C dx/dt (N).

At static equilibrium they balance the mesh force on the body; at every integrated step they
satisfy Newton's law with the body accelerations of the integrated state (central differences
of its velocities); the twin's batches, ticks and recordings carry them.
"""

import os

import numpy as np
import pytest

from gear_dynamics import bag
from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import Engine, EngineState
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline.runup import run_up, RunupProfile
from gear_dynamics.offline.twin import recorded_events as offline_events
from gear_dynamics.realtime import VirtualGearPair


def _mesh_components(phys, force):
    a1, a2, a3 = phys.geometry.directions
    return np.stack([a1 * force, -a2 * force, -a3 * force], axis=-1)


@pytest.mark.parametrize('torque', [96.25, -60.0, 300.0])
def test_at_static_equilibrium_the_bearings_carry_the_mesh_force(torque):
    """At standstill the twin settles to the static equilibrium of the load (either flank)."""
    phys = PhysicalParams()
    v = VirtualGearPair(phys, 0.0, torque=torque)
    v.advance_to_index(int(1.0 * v.config.sample_rate), catch_up=False)   # transients decay
    b = v.advance_to_index(int(1.01 * v.config.sample_rate), catch_up=False)
    on_pinion = _mesh_components(phys, b.mesh_force)
    scale = np.abs(on_pinion).max()
    assert scale > 100.0                                      # a real load, N
    assert np.abs(b.bearing_force[:, :3] - on_pinion).max() <= 1e-9 * scale
    assert np.abs(b.bearing_force[:, 3:] + on_pinion).max() <= 1e-9 * scale
    acc = phys.body_accelerations(b.bearing_force, b.mesh_force)
    assert np.abs(acc).max() * max(phys.m1, phys.m2) <= 1e-9 * scale


def test_every_step_satisfies_newtons_law_with_the_integrated_accelerations():
    """m a (central differences of the integrated velocities) + F_bearing = F_mesh on each
    body, to the differences' accuracy, through impacts on both flanks."""
    phys = PhysicalParams()
    d = phys.to_dimensionless(96.25).replace(F_e=(2.0,))      # a TE of 2 b: impacts
    phys = PhysicalParams.from_dimensionless(d, omega_n=phys.scaling.omega_n,
                                             m_e=phys.scaling.m_e,
                                             backlash_half=phys.backlash_half, rm1=phys.rm1)
    engine = Engine(d)
    state = EngineState.at_rest(d, 1.1)
    h = 0.002
    engine.advance(state, h, 20_000)                          # past the start
    rows = engine.advance(state, h, 20_000, stride=1)
    y = rows[:, K.T_STATE:K.T_STATE + K.N_STATE]
    s = phys.scaling
    force = s.k_hm * s.length * (rows[:, K.T_LOAD] + 2.0 * d.zeta_h * y[:, K.Y_LAMBDA_DOT])
    bearing = phys.bearing_forces(y)
    velocity = y[:, 7:13] * s.length * s.omega_n                 # m/s
    fd = (velocity[2:] - velocity[:-2]) / (2.0 * h / s.omega_n)   # m/s^2
    newton = phys.body_accelerations(bearing, force)[1:-1]
    # Away from the flank switches, where the acceleration jumps inside a step.
    contact = np.abs(y[:, K.Y_LAMBDA]) > 1.0
    smooth = contact[:-2] & contact[1:-1] & contact[2:]
    assert smooth.mean() > 0.5 and (~contact).any()            # impacts happen
    err = np.abs(fd[smooth] - newton[smooth]).max(axis=0)
    assert np.all(err <= 1e-5 * np.abs(newton[smooth]).max(axis=0))      # measured: 1.1e-6
    # Fine enough to see the damping term alone (a tenth of it would be 100x this).
    damping = np.array([getattr(phys, f'C_{a}') for a in ('1x', '1y', '1z', '2x', '2y', '2z')])
    c_v = (damping * velocity / np.repeat([phys.m1, phys.m2], 3))[1:-1]
    assert np.all(err <= 1e-3 * np.abs(c_v[smooth]).max(axis=0))       # measured: 6.6e-5


def test_the_twins_ticks_and_recordings_carry_the_bearing_forces(tmp_path):
    phys = PhysicalParams()
    v = VirtualGearPair(phys, 300.0)
    batch = v.advance_to_index(400)
    assert batch.bearing_force.shape == (batch.index.size, 6)
    tick = v.tick_outputs(batch)
    assert np.allclose(tick.bearings[0], batch.bearing_force[:, :3].mean(axis=0), rtol=1e-12)
    assert np.allclose(tick.bearings[1], batch.bearing_force[:, 3:].mean(axis=0), rtol=1e-12)
    path = run_up(phys, RunupProfile(300.0, 310.0, 100.0, dwell=0.0), str(tmp_path))
    rec = bag.read(path)
    pinion, gear = (rec.messages[rec.topic_of(k)] for k in ('pinion_bearing', 'gear_bearing'))
    ticks = rec.messages[rec.topic_of('mesh_force')]
    assert len(pinion) == len(gear) == len(ticks) > 5
    assert {m.header.frame_id for _, _, m in pinion} == {'pinion'}
    assert {m.header.frame_id for _, _, m in gear} == {'gear'}
    for (_, _, p), (_, _, g), (_, _, f) in zip(pinion, gear, ticks):
        mesh = np.array([f.wrench.force.x, f.wrench.force.y, f.wrench.force.z])
        bp = np.array([p.wrench.force.x, p.wrench.force.y, p.wrench.force.z])
        bg = np.array([g.wrench.force.x, g.wrench.force.y, g.wrench.force.z])
        # A tick's mean: the bearings carry the mesh force but for the bodies' m a.
        assert np.abs(bp - mesh).max() < 0.2 * np.abs(mesh).max()
        assert np.abs(bg + mesh).max() < 0.2 * np.abs(mesh).max()
    # Full rate: every sample's bearing forces, at the samples' stamps, as the batch had them.
    full = rec.bearing_samples()
    samples = rec.samples()
    assert np.array_equal(full['t_ns'], samples['t_ns'])
    replayed = rec.twin()
    again = replayed.replay(offline_events(rec), replayed.grid.nearest(int(full['t_ns'][-1])))
    names = ('pinion_x', 'pinion_y', 'pinion_z', 'gear_x', 'gear_y', 'gear_z')
    got = np.column_stack([full[n] for n in names])
    assert np.array_equal(again.t_ns, full['t_ns'])
    assert np.array_equal(got, again.bearing_force)            # exact: resimulated
    assert os.path.isdir(path)
