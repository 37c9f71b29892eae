"""Tooth faults as parameters of the running node: set live, recorded, resimulated exactly."""

import glob
import json
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))
from ros_harness import Harness  # noqa: E402

from gear_dynamics import bag as bag_format  # noqa: E402
from gear_dynamics.cli import main as cli  # noqa: E402
from gear_dynamics.model.faults import MemberFaults  # noqa: E402

pytestmark = pytest.mark.ros


def test_a_crack_set_live_is_an_event_and_the_recording_resimulates_exactly(tmp_path, capsys):
    h = Harness({'record.enabled': True, 'record.path': str(tmp_path)})
    try:
        h.step(0.2)
        # A tooth beyond the pinion's 36 is refused, naming the parameter and its range.
        res = h.set_parameters({'faults.pinion.tooth': 37})
        assert not res[0].successful and 'faults.pinion.tooth' in res[0].reason
        assert 'Z = 36' in res[0].reason
        res = h.set_parameters({'faults.pinion.stiffness_loss': 0.3})      # no tooth yet
        assert not res[0].successful
        assert res[0].reason.startswith('faults.pinion.stiffness_loss')
        assert 'set the tooth (1..Z) before' in res[0].reason
        # One call sets the crack: the tooth and its loss together.
        res = h.set_parameters({'faults.pinion.tooth': 7, 'faults.pinion.stiffness_loss': 0.3,
                                'faults.pinion.flank': 'drive'})
        assert all(r.successful for r in res)
        assert h.node.sim.phys.faults.pinion == MemberFaults(7, 0.3, 'drive')
        h.step(0.3)
        assert all(r.successful for r in h.set_parameters({'faults.gear.runout': 2e-6}))
        h.step(0.2)
        # One parameter at a time (as `ros2 param set` does): the loss goes before its tooth.
        res = h.set_parameters({'faults.pinion.tooth': 0})
        assert not res[0].successful and 'clear them before the tooth' in res[0].reason
        for name in ('faults.pinion.stiffness_loss', 'faults.pinion.tooth', 'faults.gear.runout'):
            res = h.set_parameters({name: 0 if name.endswith('tooth') else 0.0})
            assert res[0].successful, res[0].reason
        assert h.node.sim.phys.faults.healthy
        h.step(0.2)
    finally:
        h.close()
    path, = glob.glob(str(tmp_path / '*'))
    rec = bag_format.read(path)
    settings = [e['settings'] for e in (json.loads(m.data) for _, _, m in rec.stream('events'))
                if e['kind'] == 'gear']
    assert any(s.get('faults.pinion.stiffness_loss') == 0.3 for s in settings)
    assert any(s.get('faults.gear.runout') == 2e-6 for s in settings)
    assert 'faults.pinion.tooth' not in settings[-1]           # healthy again
    assert cli(['resimulate', path, '--json']) == 0
    r = json.loads(capsys.readouterr().out)
    assert r['samples_compared'] == r['samples_recorded'] > 0
    assert r['max_abs_dte_deviation_m'] == 0.0 and r['max_abs_force_deviation_n'] == 0.0


def test_the_node_publishes_what_the_cores_condition_monitor_computes():
    from gear_dynamics.model.faults import ToothFaults
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.realtime import VirtualGearPair
    from gear_dynamics.realtime.condition import ConditionMonitor
    overrides = {'faults.pinion.tooth': 7, 'faults.pinion.stiffness_loss': 0.3,
                 'operating_point.speed': 353.4, 'condition.record_s': 0.4,
                 'rates.diagnostics_rate': 10.0}
    h = Harness(overrides)
    try:
        h.step(1.5)
        widths = [m.width for m in h.got['samples']]
        t0 = h.node.sim.t0_ns
    finally:
        h.close()
    # /diagnostics: the node's status first (as before), then the last condition record's.
    arrays = [m for m in h.got['diag'] if len(m.status) == 2]
    assert arrays and all(m.status[0].name.endswith(': gear model') for m in h.got['diag'])
    got = {}
    for m in arrays:
        assert m.status[1].name.endswith(': condition')
        values = {kv.key: kv.value for kv in m.status[1].values}
        got[int(values['t_ns']) - t0] = values
    assert len(got) >= 2
    assert all(v['pinion.tsa_peak_tooth'] == '7' for v in got.values())
    assert all(float(v['pinion.ser']) > 10 * float(v['gear.ser']) for v in got.values())
    # The core, fed the same ticks (the node's batch sizes), gives the same records.
    phys = PhysicalParams(faults=ToothFaults(pinion=MemberFaults(7, 0.3)))
    sim = VirtualGearPair(phys, 353.4)
    monitor = ConditionMonitor(phys, 0.4)
    records, end = {}, 0
    for w in widths:
        end += w
        if (r := monitor.feed(sim.advance_to_index(end, catch_up=False))) is not None:
            records[r.t_ns - sim.t0_ns] = r.key_values()
    assert set(got) <= set(records)
    for t, node in got.items():
        for key in ('pinion.ser', 'pinion.fm4', 'gear.na4', 'pinion.rms'):
            assert float(node[key]) == pytest.approx(records[t][key], rel=1e-5), key
