"""The twin as a co-simulation FMU: built by ``gear-dynamics fmu``, run by FMPy in this process.

What must hold for a bench model outside ROS: FMPy's validation finds nothing in either FMI
version; ``simulate_fmu`` with a torque step and a speed ramp gives the DTE of
``VirtualGearPair`` driven by the same inputs bit for bit (the same engine, the same samples:
the FMU steps it exactly as the reference does); variable steps shorter than a sample and
longer than ten mesh periods; reset, a second instance and a saved FMU state repeat a run;
a bad parameter is an error status with its one line in the log; terminate frees the twin.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

fmpy = pytest.importorskip('fmpy')
pytest.importorskip('pythonfmu3')
pytest.importorskip('pythonfmu')

from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi3 import FMU3Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from gear_dynamics.fmu import CoSimulationUnit, interface  # noqa: E402
from gear_dynamics.fmu.build import build_fmu  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.realtime import VirtualGearPair  # noqa: E402
from gear_dynamics.settings import params_file  # noqa: E402
from gear_dynamics.settings.gear_parameters import GEAR_PARAMETERS  # noqa: E402
from gear_dynamics.settings.params_file import realtime_config  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'sim_node.yaml')
#: The issue's operating point: 3 000 rpm.
SPEED = 3000 * 2 * np.pi / 60


@pytest.fixture(scope='module')
def fmus(tmp_path_factory):
    """The FMUs of the shipped parameter file, both versions, as the README's command builds."""
    out = tmp_path_factory.mktemp('fmu')
    paths = {}
    for fmi in (3, 2):
        path = str(out / f'gear_pair{fmi}.fmu')
        run = subprocess.run([sys.executable, '-m', 'gear_dynamics', 'fmu', '--params-file',
                              CONFIG, '--out', path, '--fmi', str(fmi)],
                             capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        paths[fmi] = path
    return paths


@pytest.fixture(scope='module')
def unzipped(fmus):
    """The FMI 3.0 FMU extracted once, with its model description (removed afterwards)."""
    folder = fmpy.extract(fmus[3])
    try:
        yield folder, read_model_description(fmus[3])
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class Slave:
    """An FMI 3.0 instance of the FMU through FMPy's low-level API, its log collected."""

    def __init__(self, unzipped, name='gear_pair'):
        folder, md = unzipped
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def log(env, status, category, message):
            self.messages.append((status, message.decode()))

        self._log = log
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=folder,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=True, logMessage=log)

    def start(self, t0=0.0, **values):
        self.fmu.enterInitializationMode(startTime=t0)
        self.set(**values)
        self.fmu.exitInitializationMode()

    def set(self, **values):
        for name, value in values.items():
            self.fmu.setFloat64([self.vr[name]], [float(value)])

    def get(self, *names):
        return self.fmu.getFloat64([self.vr[n] for n in names])

    def run(self, t, steps, *names):
        out = []
        for h in steps:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            t += h
            out.append(self.get(*names))
        return t, np.array(out)

    def close(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


def reference(values, speed0, torque0, t0=0.0):
    """VirtualGearPair as the FMU builds it from a parameter file's values."""
    return VirtualGearPair(params_file.gear_set(values), speed0, torque=torque0,
                           config=realtime_config(values), t0=t0)


def test_both_versions_validate(fmus):
    for fmi, path in fmus.items():
        assert validate_fmu(path) == [], fmi
        md = read_model_description(path)
        assert md.fmiVersion == f'{fmi}.0'
        assert md.coSimulation.canHandleVariableCommunicationStepSize
        assert md.defaultExperiment.stepSize == '0.001'
        names = {v.name: v for v in md.modelVariables}
        # Every gear.* and faults.* key of the parameter file, with its unit and range.
        for p in GEAR_PARAMETERS:
            v = names.get(p.name) or names[f'{p.name}[1]']
            assert v.causality == 'parameter' and v.description
            if p.unit not in ('', '1'):
                assert v.unit == p.unit, p.name
            if p.kind == 'real' and p.hi is not None:
                assert float(v.max) == p.hi, p.name
        assert names['gear.z1'].variability == 'fixed'
        assert names['gear.khm1'].variability == 'tunable'
        assert names['pinion_speed'].causality == names['pinion_torque'].causality == 'input'
        for out in ('dte', 'mesh_force', 'impact_state', 'bearing_force.gear.z',
                    'accel.pinion_radial', 'dte_order[1]'):
            assert names[out].causality == 'output'
        # FMI 2.0: Real, as fmi_adapter reads every output.
        assert names['impact_state'].type == ('Int32' if fmi == 3 else 'Real')
        assert names['dte'].unit == 'm' and names['mesh_force'].unit == 'N'


def test_start_values_come_from_the_parameter_file(tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text('/**:\n  ros__parameters:\n    gear:\n      khm1: 1.5e+8\n'
                    '      khr1: [3.0e+7, 1.0e+6]\n    faults:\n      pinion:\n'
                    '        tooth: 3\n        stiffness_loss: 0.2'
                    '\n    operating_point:\n      speed: 314.0\n')
    out = str(tmp_path / 'rig.fmu')
    build_fmu(params_file.load(str(path)), out, fmi=3)
    names = {v.name: v for v in read_model_description(out).modelVariables}
    assert float(names['gear.khm1'].start) == 1.5e8
    assert float(names['gear.khr1[2]'].start) == 1e6 and 'gear.khr1[3]' not in names
    assert int(names['faults.pinion.tooth'].start) == 3
    assert float(names['pinion_speed'].start) == 314.0


def test_simulate_fmu_torque_step_and_speed_ramp_bit_identical(fmus):
    values = params_file.load(CONFIG)
    t = np.array([0.0, 0.02, 0.05005, 0.05005, 0.08, 0.1])
    # The speed ramps by 15 rad/s from 20 ms to 80 ms; the torque steps at 50.05 ms.
    speed = SPEED + np.array([0.0, 0.0, 7.5, 7.5, 15.0, 15.0])
    torque = np.array([96.25, 96.25, 96.25, 150.0, 150.0, 150.0])
    signals = np.array(list(zip(t, speed, torque)),
                       dtype=[('time', float), ('pinion_speed', float), ('pinion_torque', float)])
    results = {}
    for fmi, path in fmus.items():
        r = simulate_fmu(path, start_time=0.0, stop_time=0.1, output_interval=1e-3,
                         input=signals, output=['dte', 'mesh_force', 'pinion_speed',
                                                'pinion_torque', 'applied_torque'])
        results[fmi] = r
        # The torque step between two points is a point of its own (variable steps).
        assert np.any(np.isclose(r['time'], 0.05005)) and len(r) == 102
        v = reference(values, r['pinion_speed'][0], r['pinion_torque'][0])
        dte, force = [r['dte'][0]], [r['mesh_force'][0]]
        for k in range(len(r) - 1):
            # Row k + 1 holds the inputs FMPy set at row k's time, before that step.
            s, q = float(r['pinion_speed'][k + 1]), float(r['pinion_torque'][k + 1])
            if s != v.speed_target:
                v.command_speed(s)
            if q != v.torque_target:
                v.command_torque(q)
            b = v.advance_to_index(v.sample_index_at(r['time'][k + 1]), catch_up=False)
            dte.append(b.dte[-1] if b.index.size else dte[-1])
            force.append(b.mesh_force[-1] if b.index.size else force[-1])
        np.testing.assert_array_equal(r['dte'][1:], np.array(dte[1:]))
        np.testing.assert_array_equal(r['mesh_force'][1:], np.array(force[1:]))
        assert r['applied_torque'][-1] == 150.0
        # Not a constant: the ramp and the step move the DTE.
        assert np.ptp(r['dte']) > 1e-6
    np.testing.assert_array_equal(results[3]['dte'], results[2]['dte'])


def test_variable_steps_short_and_long(unzipped):
    """Steps of a fifth of a sample and of 22 mesh periods give the samples of 1 ms steps."""
    a, b = Slave(unzipped, 'a'), Slave(unzipped, 'b')
    try:
        a.start(pinion_speed=SPEED)
        b.start(pinion_speed=SPEED)
        _, ref = a.run(0.0, [1e-3] * 40, 'dte', 'mesh_force')
        t, short = b.run(0.0, [1e-5] * 4, 'dte')
        assert np.all(short == short[0])              # under a sample: nothing integrated
        t, _ = b.run(t, [1e-3 - 4e-5] + [1e-3] * 9, 'dte')
        t, long = b.run(t, [0.02, 0.01], 'dte', 'mesh_force')    # 22 and 11 mesh periods
        assert t == pytest.approx(0.04)
        np.testing.assert_array_equal(long[-1], ref[-1])
        np.testing.assert_array_equal(long[0], ref[29])
    finally:
        a.close()
        b.close()


def test_reset_second_instance_and_fmu_state_repeat_the_run(unzipped):
    a, b = Slave(unzipped, 'a'), Slave(unzipped, 'b')
    try:
        a.start(pinion_speed=SPEED)
        b.start(pinion_speed=SPEED)
        steps = [1e-3] * 30
        _, first = a.run(0.0, steps[:15], 'dte')
        state = a.fmu.getFMUState()
        _, first_rest = a.run(0.015, steps[15:], 'dte')
        # Interleaved: b runs while a holds its state.
        _, second = b.run(0.0, steps, 'dte')
        np.testing.assert_array_equal(np.vstack([first, first_rest]), second)
        a.fmu.setFMUState(state)
        _, again = a.run(0.015, steps[15:], 'dte')
        np.testing.assert_array_equal(again, first_rest)
        a.fmu.freeFMUState(state)
        a.fmu.reset()
        a.start(pinion_speed=SPEED)
        _, after_reset = a.run(0.0, steps, 'dte')
        np.testing.assert_array_equal(after_reset, second)
    finally:
        a.close()
        b.close()


def test_bad_parameter_is_an_error_status_with_its_line_in_the_log(unzipped):
    s = Slave(unzipped)
    try:
        s.start(**{'gear.khm1': -1.0})
        with pytest.raises(FMICallException) as err:
            s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
        assert err.value.status == 3                                  # fmi3Error
        lines = [m for status, m in s.messages if status == 3]
        assert any('gear.khm1 = -1.0 is not allowed: a finite real number > 0' in m
                   for m in lines), s.messages
        assert not any('Traceback' in m or 'exception' in m for _, m in s.messages)
    finally:
        s.close()


def test_a_tunable_parameter_changes_on_the_fly_and_a_bad_one_is_refused(unzipped):
    s = Slave(unzipped)
    try:
        s.start(pinion_speed=SPEED)
        t, before = s.run(0.0, [1e-3] * 20, 'dte')
        s.set(**{'gear.khm1': 1.6e8})
        t, after = s.run(t, [1e-3] * 20, 'dte')
        assert after.mean() > before.mean() * 1.1             # a softer drive flank deflects
        s.set(**{'gear.backlash_half': 0.5})                   # beyond 0.01 m
        with pytest.raises(FMICallException):
            s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
        assert any('gear.backlash_half = 0.5 is not allowed' in m for _, m in s.messages)
        s.set(**{'gear.backlash_half': 35e-6})
        s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)   # goes on
    finally:
        s.close()


def test_fmi2_refusal_is_a_discard_that_stops_the_run(fmus):
    messages = []

    def log(env, name, status, category, message):
        messages.append((status, message.decode()))

    r = simulate_fmu(fmus[2], stop_time=0.01, output_interval=1e-3, debug_logging=True,
                     logger=log, start_values={'gear.khm1': -1.0}, output=['dte'])
    assert r['time'][-1] == 0.0                          # stopped at the start, no crash
    assert any('gear.khm1 = -1.0 is not allowed' in m for _, m in messages), messages


def test_fmi2_instances_one_after_another(fmus):
    """pythonfmu 0.7's export frees its module's namespace at a second instance without the
    build's fix (the script takes a reference back at every instantiation)."""
    runs = [simulate_fmu(fmus[2], stop_time=0.005, output_interval=1e-3, output=['dte'])
            for _ in range(4)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r['dte'], runs[0]['dte'])


def test_a_python_without_gear_dynamics_fails_to_instantiate_with_one_line(fmus):
    """No crash of the importer (pythonfmu3 0.3.4 dereferences the missing module when the
    script's import fails): instantiating fails, and the log says what to install where."""
    code = ('import sys\n'
            "sys.modules['gear_dynamics'] = None      # this Python has none\n"
            'import fmpy\n'
            'for path in sys.argv[1:]:\n'
            '    try:\n'
            '        fmpy.simulate_fmu(path, stop_time=0.01, debug_logging=True)\n'
            '    except Exception as e:\n'
            "        print('refused:', e)\n")
    run = subprocess.run([sys.executable, '-c', code, fmus[3], fmus[2]], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    out = run.stdout + run.stderr
    assert out.count('refused: Failed to instantiate') == 2, out[-2000:]
    assert out.count('install gear_dynamics there') == 2, out[-2000:]


def test_cli_bad_value_is_one_line(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('/**:\n  ros__parameters:\n    gear:\n      khm1: -3.0\n')
    run = subprocess.run([sys.executable, '-m', 'gear_dynamics', 'fmu', '--params-file',
                          str(path), '--out', str(tmp_path / 'x.fmu')],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        'gear-dynamics: error: khm1 = -3.0 is not allowed: a finite real number > 0 and <= 1e+13']
    assert not (tmp_path / 'x.fmu').exists()


# ---------------------------------------------------------------------- the unit, no FMU


def test_unit_refusals_name_the_variable_value_and_range():
    u = CoSimulationUnit(interface({}))
    u.set('gear.khr1[1]', float('nan'))
    assert 'gear.khr1[1] = nan is not allowed' in u.start(0.0)
    u.set('gear.khr1[1]', 4e7)
    assert u.start(0.0) is None
    u.set('pinion_speed', -5.0)
    assert u.step(0.0, 1e-3).startswith('pinion_speed = -5.0 is not allowed')
    u.set('pinion_speed', 300.0)
    u.set('faults.gear.flank', 'sideways')
    assert "faults.gear.flank = 'sideways' is not allowed: one of drive, coast, both" \
        in u.step(0.0, 1e-3)


def test_unit_terminate_frees_and_memory_stays_flat_over_a_long_run():
    """A run of an hour of 1 ms steps keeps no history: the event log, the window bounded."""
    import tracemalloc
    u = CoSimulationUnit(interface({}))
    u.start(0.0)
    t = 0.0
    for k in range(2000):
        u.set('pinion_torque', 96.25 + (k % 7))      # a command every step
        u.step(t, 1e-3)
        t += 1e-3
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for k in range(3000):
        u.set('pinion_torque', 96.25 + (k % 7))
        u.step(t, 1e-3)
        t += 1e-3
    grown = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    assert grown < 200_000, grown
    assert u.twin.events == []


def test_unit_fixed_start_outputs_are_the_static_equilibrium():
    u = CoSimulationUnit(interface({}))
    u.start(0.0)
    phys = PhysicalParams()
    assert u.get('mesh_force') > 0 and u.get('contact') == 1
    assert u.get('dte') > phys.backlash_half
    assert u.get('applied_torque') == 96.25


def test_unit_outputs_read_late_equal_outputs_read_every_step():
    """Outputs are computed when read: a reader of every step and one of the last step alone
    see the same values, through a gear change and more samples than the accelerometers
    wait for unread."""
    every, late = (CoSimulationUnit(interface({})) for _ in range(2))
    names = [v.name for v in every.interface.of('output')]
    seen = []
    for u in (every, late):
        u.start(0.0)
        t = 0.0
        for k in range(150):
            if k == 60:
                u.set('gear.khm1', 1.8e8)
            u.step(t, 1e-3)
            t += 1e-3
            if u is every:
                [u.get(n) for n in names]
        seen.append([u.get(n) for n in names])
    assert seen[0] == seen[1]
    assert every.get('accel.pinion_radial') != 0.0


def test_terminate_frees_the_twin_in_both_adapters():
    from gear_dynamics.fmu.fmi2 import GearPairFmi2
    from gear_dynamics.fmu.fmi3 import GearPairFmi3
    for cls in (GearPairFmi3, GearPairFmi2):
        slave = cls(instance_name='x', resources=None)
        slave.exit_initialization_mode()
        result = slave.do_step(0.0, 1e-3)
        assert result is True or result.status == 0        # fmi2OK, fmi3OK
        assert slave.unit.twin is not None and slave.unit.get('dte') > 0
        slave.terminate()
        assert slave.unit.twin is None and slave.unit.accelerometers is None
        result = slave.do_step(1e-3, 1e-3)                  # after terminate: refused
        assert result is False or result.status == 3


def test_the_readmes_fmpy_lines_run(fmus, tmp_path):
    """The README's FMPy example, verbatim, on the FMU its build command makes."""
    import re
    with open(os.path.join(ROOT, 'README.md')) as f:
        readme = f.read()
    section = readme[readme.index('In Python (FMPy'):]
    code = re.search(r'```python\n(.*?)```', section, re.S).group(1)
    shutil.copy(fmus[3], tmp_path / 'gear_pair.fmu')
    # Three processes: the packager's double release at exit (gear_dynamics.fmu.pin) aborted
    # about every other one of them before the pin.
    for _ in range(3):
        run = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120)
        assert run.returncode == 0, run.stderr[-2000:]
        t, dte, impact = run.stdout.split()
        assert float(t) == pytest.approx(0.2) and 0 < float(dte) < 1e-3 and impact in '012'


def test_the_library_stays_pinned_after_the_importer_frees_it(fmus):
    """One empty instance of the FMU's own library outlives the importer's free and dlclose.

    Without it the packager's global guard is released twice when the library goes (a write
    into freed heap: "corrupted double-linked list" at exit, see gear_dynamics.fmu.pin).
    """
    import ctypes
    import glob

    from gear_dynamics.fmu import pin
    folder = fmpy.extract(fmus[3])
    try:
        md = read_model_description(fmus[3])
        binary = os.path.realpath(glob.glob(os.path.join(folder, 'binaries', '*',
                                                         'GearPair.so'))[0])
        fmu = FMU3Slave(guid=md.guid, unzipDirectory=folder, instanceName='pinned',
                        modelIdentifier=md.coSimulation.modelIdentifier)
        fmu.instantiate()
        assert binary in pin.pinned()
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
        fmu.terminate()
        fmu.freeInstance()      # FMPy unloads the library here
        ctypes.CDLL(binary, mode=os.RTLD_NOLOAD)    # raises if it was unloaded
        assert pin.pinned().count(binary) == 1
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_fmi2_state_and_reset_repeat_the_run(fmus):
    """FMI 2.0 through pythonfmu: get/set FMU state and reset, as in 3.0."""
    from fmpy.fmi2 import FMU2Slave
    folder = fmpy.extract(fmus[2])
    md = read_model_description(fmus[2])
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName='s2')

    def run(t, n):
        out = []
        for _ in range(n):
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
            t += 1e-3
            out.append(fmu.getReal([vr['dte']])[0])
        return t, out

    try:
        fmu.instantiate()
        for attempt in range(2):
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            t, first = run(0.0, 10)
            state = fmu.getFMUstate()
            _, rest = run(t, 10)
            fmu.setFMUstate(state)
            _, again = run(t, 10)
            fmu.freeFMUstate(state)
            assert again == rest
            if attempt == 0:
                whole = first + rest
                fmu.reset()
            else:
                assert first + rest == whole
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)
