"""Calibration against synthetic ground truth: a run-up of a gear set the fit does not know.

The twin records a run-up (through single-sided impacts into permanent contact) with four
parameters changed by 20-40 % from MODEL.md's values; ``calibrate``, started from the shipped
parameter file, must recover every identifiable one (within 0.1 % without noise, 2 % with a
0.1 um measurement noise), flag the coast-flank stiffness (no back contact in the data), write a
parameter file that starts sim_node unchanged and reproduces the measurement within the noise.
"""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import types

from domains import domain  # noqa: E402
import numpy as np
import pytest

from gear_dynamics import bag
from gear_dynamics.bag.reader import RecordingError
from gear_dynamics.cli import main as cli
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline import calibrate as cal
from gear_dynamics.offline.measurement import measurement
from gear_dynamics.offline.runup import run_up, RunupProfile
from gear_dynamics.offline.twin import recorded_events
from gear_dynamics.settings import params_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(ROOT, 'config', 'sim_node.yaml')
BASE = PhysicalParams()
CHANGED = {'khm1': 1.3, 'ch': 0.6, 'backlash_half': 1.25, 'e_r[0]': 1.2}
FIT = ','.join(f'gear.{k}' for k in CHANGED) + ',gear.khm2'
#: The documented measurement noise of the noisy case: 0.1 um, 0.2 % of the signal's rms.
NOISE = 0.1e-6


@pytest.fixture(scope='module')
def hidden():
    return cal.with_values(BASE, list(CHANGED), [cal.value_of(BASE, k) * f
                                                 for k, f in CHANGED.items()])


@pytest.fixture(scope='module')
def runup(tmp_path_factory, hidden):
    """1 s of run-up, 280 -> 420 rad/s: single-sided impacts, then permanent contact."""
    d = tmp_path_factory.mktemp('calib')
    return run_up(hidden, RunupProfile(280.0, 420.0, 140.0, dwell=0.05), str(d))


def check(parameters, hidden, tol):
    """Every changed parameter identified within tol; khm2 flagged, with no value."""
    by_key = {p['key']: p for p in (q if isinstance(q, dict) else q.__dict__
                                    for q in parameters)}
    for key in CHANGED:
        p = by_key[f'gear.{key}']
        assert p['identified'], key
        assert abs(p['value'] / cal.value_of(hidden, key) - 1) < tol, (key, p['value'])
    assert not by_key['gear.khm2']['identified'] and by_key['gear.khm2']['value'] is None


def test_noise_free_calibration_recovers_the_hidden_set_and_flags_khm2(runup, hidden, tmp_path,
                                                                       capsys):
    out = tmp_path / 'fitted.yaml'
    assert cli(['calibrate', runup, '--fit', FIT, '--params-file', SHIPPED, '--out', str(out),
                '--workers', '2', '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    check(result['parameters'], hidden, 1e-3)
    assert any('gear.khm2 is not determined' in w for w in result['warnings'])
    corr = np.array(result['correlation']['matrix'])
    assert corr.shape == (4, 4) and np.allclose(np.diag(corr), 1.0)
    # The file holds the fitted set, khm2 at its start; it reproduces the measurement.
    fitted = params_file.gear_set(params_file.load(str(out)))
    assert fitted.khm2 == BASE.khm2
    for key in CHANGED:
        assert cal.value_of(fitted, key) == pytest.approx(cal.value_of(hidden, key), rel=1e-3)
    rec = bag.read(runup)
    meas = measurement(rec)
    problem = cal.problem_from(rec, meas, ['khm1'])
    again = problem.run(fitted)[0]
    assert np.sqrt(np.mean((again - problem.measured) ** 2)) < 1e-4 * result['rms_signal_m']
    assert 'NOT DETERMINED' in out.read_text()


def test_noisy_calibration_is_within_two_percent(runup, hidden):
    rec = bag.read(runup)
    rec.metadata['params_si'] = BASE.as_dict()          # start from MODEL.md's values
    meas = measurement(rec)
    meas.values = meas.values + NOISE * np.random.default_rng(5).standard_normal(meas.values.size)
    problem = cal.problem_from(rec, meas, cal.fit_keys(FIT))
    lines: list[str] = []
    result = cal.calibrate(problem, workers=2, progress=lines.append)
    check(result.parameters, hidden, 0.02)
    # From MODEL.md's values the least squares alone end in another basin (khm1 9 % off, their
    # residual four times the noise and correlated): the global stage ran after them.
    assert any(line.startswith('global stage') for line in lines), lines
    # The residual is the noise: the fitted set gives the measurement back within it.
    assert result.rms_residual == pytest.approx(NOISE, rel=0.1)
    for p in result.parameters:
        if p.identified:
            assert p.std_error > 0 and abs(p.value - cal.value_of(hidden, p.key[5:])) \
                < 4 * p.std_error + 1e-3 * p.value, p


def test_the_global_stage_runs_only_where_the_start_does_not_explain_the_signal(runup, hidden):
    """search='fallback': the least squares from the start; differential evolution only where
    their residual is not the sensor's noise (over LOCAL_FIT of the signal's rms, or
    correlated), then the least squares again from its best (where the global stage is dear
    against the least squares; else it runs first). A start 5 % off in khm1 and ch with the
    documented noise: no global stage; with a 37 Hz hum of 3 % of the signal's rms on
    the measurement as well (small, but not white): the global stage."""
    rec = bag.read(runup)
    near = cal.with_values(hidden, ['khm1', 'ch'], [hidden.khm1 * 1.05, hidden.ch * 0.95])
    rec.metadata['params_si'] = near.as_dict()
    meas = measurement(rec)
    rms = float(np.sqrt(np.mean(meas.values ** 2)))
    t = (meas.t_ns - meas.t_ns[0]) * 1e-9
    noise = NOISE * np.random.default_rng(3).standard_normal(meas.values.size)
    runs = {}
    for hum in (0.0, 0.03 * rms):
        noisy = measurement(rec)
        noisy.values = meas.values + noise + hum * math.sqrt(2) * np.sin(2 * np.pi * 37 * t)
        problem = cal.problem_from(rec, noisy, ['khm1', 'ch'])
        # The global stage plans 2.5x the least squares here (3 x 2 candidates for 26
        # generations of a 1 s recording): the least squares go first. With 3 generations it
        # is cheap, and first.
        assert not cal.global_first(problem, 3, 25) and cal.global_first(problem, 3, 2)
        lines: list[str] = []
        result = cal.calibrate(problem, workers=2, population=3, generations=25,
                               progress=lines.append)
        runs[hum] = lines
        by_key = {p.key: p for p in result.parameters}
        assert by_key['gear.khm1'].value == pytest.approx(hidden.khm1, rel=0.02), lines
    quiet, hummed = runs[0.0], runs[0.03 * rms]
    assert not any(line.startswith('global stage') for line in quiet), quiet
    assert any('of the signal rms unexplained' in line for line in hummed), hummed
    # The global stage, then both least squares again.
    at = next(i for i, line in enumerate(hummed) if line.startswith('global stage'))
    assert [line.split(':')[0] for line in hummed[at + 1:]] == [
        'order features', 'time-domain points', 'time domain'], hummed
    with pytest.raises(ParameterError, match='search'):
        cal.calibrate(problem, search='always')


def test_the_fitted_file_starts_sim_node_unchanged(tmp_path, hidden):
    pytest.importorskip('rclpy')
    out = tmp_path / 'fitted.yaml'
    params_file.dump(hidden, str(out), ['a fitted set'])
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(21)))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args',
                             '--params-file', str(out)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and proc.poll() is None and \
                'publishing at' not in ''.join(lines):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=5)
    err = ''.join(lines)
    assert 'publishing at' in err and 'WARN' not in err and 'error' not in err, err


def test_what_cannot_be_fitted_is_one_clear_line(runup, tmp_path, capsys):
    out = str(tmp_path / 'f.yaml')

    def fails(*args):
        assert cli(['calibrate', runup, '--out', out, *args]) in (1, 2)
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith('gear-dynamics: error: '), err
        return err[0]

    assert "no topic '/rig/te'" in fails('--fit', 'gear.khm1', '--signal', '/rig/te.data')
    assert "no topic '/rig/enc'" in fails('--fit', 'gear.khm1', '--signal', 'encoders:/rig/enc')
    assert 'no position of both joints' in fails('--fit', 'gear.khm1', '--signal',
                                                 'encoders:/joint_states:pinion,shaft')
    assert 'has no numeric field' in fails('--fit', 'gear.khm1', '--signal', '/dte.value')
    assert '--fit' in fails('--fit', 'gear.z1')
    assert '--fit' in fails('--fit', 'gear.khm1,gear.khm1')
    assert 'too short' in fails('--fit', 'gear.khm1', '--skip', '1.2')
    steady = run_up(BASE, RunupProfile(300.0, 301.0, 10.0, dwell=0.2), str(tmp_path))
    assert cli(['calibrate', steady, '--fit', 'gear.khm1', '--out', out]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'no speed variation' in err[0]


def test_a_scalar_topic_is_a_measured_signal(runup):
    rec = bag.read(runup)
    meas = measurement(rec, '/dte.data')           # the 100 Hz tick means, log times
    ticks = rec.messages[rec.topic_of('dte')]
    assert meas.values.size == len(ticks) and meas.name == '/dte.data'
    np.testing.assert_array_equal(meas.values, [m[2].data for m in ticks])
    with pytest.raises(RecordingError, match='no topic'):
        measurement(rec, 'nothing.data')


def test_fit_keys_name_what_they_refuse():
    assert cal.fit_keys('gear.khm1, ch,e_r[0]') == ['khm1', 'ch', 'e_r[0]']
    for bad in ('gear.phi_e[0]', 'gear.khr1', 'gear.khm1[0]', 'gear.z1', 'khm'):
        with pytest.raises(ParameterError, match='--fit'):
            cal.fit_keys(bad)
    assert math.isclose(cal.value_of(cal.with_values(BASE, ['khr1[1]'], [5e6]), 'khr1[1]'), 5e6)


def test_a_long_run_up_gets_a_fast_proxy_for_the_global_stage(tmp_path, hidden):
    path = run_up(hidden, RunupProfile(280.0, 420.0, 28.0, dwell=0.05), str(tmp_path))
    rec = bag.read(path)
    problem = cal.problem_from(rec, measurement(rec), list(CHANGED))
    proxy = cal.proxy_of(problem)
    assert proxy is not None and abs(proxy.duration - cal.PROXY_SECONDS) < 0.1
    assert proxy.events[-1].sample_index < problem.events[-1].sample_index
    # The proxy sweeps the same speeds: most of its windows have a measured counterpart, and
    # the hidden set matches them far better than MODEL.md's.
    target = proxy.target('features')
    assert np.isfinite(target[:, 0]).mean() > 0.9
    x_true = np.log([cal.value_of(hidden, k) for k in CHANGED])
    x_base = np.log([cal.value_of(BASE, k) for k in CHANGED])

    def cost(x):
        return float(np.sum(proxy.residual(proxy.signal(x), 'features', target) ** 2))

    assert cost(x_true) < 0.3 * cost(x_base)
    # A short recording needs none.
    short = cal.problem_from(rec, measurement(rec), ['khm1'])
    assert cal.proxy_of(short, seconds=3.0) is None


def test_a_dask_cluster_gives_the_same_fit_as_the_local_pool(runup):
    distributed = pytest.importorskip('distributed')
    rec = bag.read(runup)
    rec.metadata['params_si'] = BASE.as_dict()
    problem = cal.problem_from(rec, measurement(rec), ['khm1', 'e_r[0]'])
    kw = dict(population=3, generations=3, stages=('global', 'time'), search='first')
    local = cal.calibrate(problem, workers=2, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host='127.0.0.1',
                                  dashboard_address=':0', processes=True) as cluster, \
            distributed.Client(cluster) as client:
        remote = cal.calibrate(problem, executor=client, **kw)
    assert [p.value for p in remote.parameters] == [p.value for p in local.parameters]
    assert remote.evaluations == local.evaluations


def encoder_messages(angles, t_ns, names=('pinion', 'gear')):
    """JointState-like messages of two encoder angles (what the reader decodes)."""
    ns = types.SimpleNamespace
    return [(int(t), int(t), ns(header=ns(stamp=ns(sec=int(t) // 10**9, nanosec=int(t) % 10**9)),
                                name=list(names), position=list(a)))
            for t, a in zip(t_ns, angles)]


def with_encoders(rec, topic='/rig/encoders', offset=0.3, names=('pinion', 'gear')):
    """The recording plus what two encoders on the hidden pair would read: its replay's
    rotations on top of the rigid kinematics, wrapped to [0, 2 pi), the pinion zero offset."""
    v = rec.twin()
    last = int(round((int(rec.samples()['t_ns'][-1]) - int(rec.metadata['snapshot']['t0_ns']))
                     * v.config.sample_rate * 1e-9))
    out = v.replay(recorded_events(rec), last)
    g = v.phys.geometry
    theta = np.column_stack([out.mesh_phase / g.z1 + out.rotation_te / v.phys.rm1 + offset,
                             out.mesh_phase / g.z2])
    order = [0, 1] if names[0] == 'pinion' else [1, 0]
    rec.messages[topic] = encoder_messages(np.mod(theta, 2 * np.pi)[:, order], out.t_ns, names)
    rec.topics[topic] = 'sensor_msgs/msg/JointState'
    return out


def test_encoder_angles_give_the_transmission_error_at_the_pinion_radius(runup):
    rec = bag.read(runup)
    out = with_encoders(rec, names=('gear_enc', 'pinion_enc'))
    with pytest.raises(RecordingError, match="no position of both joints 'pinion' and 'gear'"):
        measurement(rec, 'encoders:/rig/encoders')
    meas = measurement(rec, 'encoders:/rig/encoders:pinion_enc,gear_enc')
    assert meas.quantity == 'rotation_te' and meas.offset_free
    # Unwrapped through about 60 pinion turns, the encoders' TE is the model's rotation TE
    # plus the zero offset (0.3 rad at the pinion's mean radius).
    rm1 = rec.gear_set().rm1
    np.testing.assert_array_equal(meas.t_ns, out.t_ns)
    np.testing.assert_allclose(meas.values - out.rotation_te, 0.3 * rm1, atol=1e-11)
    for bad in ('encoders:/rig/encoders:pinion_enc', 'encoders:/rig/none'):
        with pytest.raises(RecordingError):
            measurement(rec, bad)


def test_calibration_from_two_encoders(runup, hidden):
    """Noise-free encoders on the hidden pair: the stiffness, damping and TE come back within
    0.1 %; the half backlash, like the coast-flank stiffness, is flagged: without back contact
    the dynamics do not change when lambda and b move together, and the encoders' unknown zero
    takes the shift."""
    rec = bag.read(runup)
    with_encoders(rec)
    rec.metadata['params_si'] = BASE.as_dict()
    meas = measurement(rec, 'encoders:/rig/encoders')
    problem = cal.problem_from(rec, meas, cal.fit_keys(FIT))
    done = []
    plans = [cal.planned_seconds(problem, 8, 25)]
    result = cal.calibrate(problem, workers=2, model_time=done.append, replan=plans.append)
    # The progress bar's count: every run's model time; the plan (its total, as replanned
    # when the global stage is added) within a factor of 1.5 of it, so that the time left it
    # shows means something.
    assert sum(done) == pytest.approx(result.evaluations * problem.duration)
    assert 1 / 1.5 < sum(done) / plans[-1] < 1.5
    by_key = {p.key: p for p in result.parameters}
    for key in ('khm1', 'ch', 'e_r[0]'):
        p = by_key[f'gear.{key}']
        assert p.identified and abs(p.value / cal.value_of(hidden, key) - 1) < 1e-3, p
    for key in ('backlash_half', 'khm2'):
        assert not by_key[f'gear.{key}'].identified and by_key[f'gear.{key}'].value is None


def test_the_time_stage_stops_where_the_gauss_newton_step_is_within_the_noise():
    """Stopped when the rest of the way (the Gauss-Newton step) is a small fraction of every
    standard error, or a larger one where the last accepted step crept; a direction the data
    does not see (a zero column) does not hold it up."""
    rng = np.random.default_rng(3)
    J = rng.standard_normal((2000, 3))
    J[:, 2] = 0.0                                      # a parameter the points do not see
    e = 0.01 * rng.standard_normal(2000)
    e -= J[:, :2] @ np.linalg.lstsq(J[:, :2], e, rcond=None)[0]   # the fit is at x = 0
    se = 0.01 * np.sqrt(np.diag(np.linalg.inv(J[:, :2].T @ J[:, :2])))

    def at(dx):
        return e + J @ dx
    assert cal.negligible_step(J, at(np.array([0.5, -0.5, 40.0]) * cal.STEP_TOL
                                      * np.append(se, 1)))
    assert not cal.negligible_step(J, at(np.array([0.0, 2.0, 0.0]) * cal.STEP_TOL
                                          * np.append(se, 1)))
    # Without noise the errors are those of the noise floor, not zero: a fit on exact data
    # stops too.
    assert cal.negligible_step(J, J @ (np.array([0.5, 0.5, 0.0]) * cal.STEP_TOL
                                        * cal.NOISE_FLOOR * np.append(se, 1) / 0.01))
    # Where the residual is rough (the last accepted step crept: within STEP_TOL), a step of
    # up to ROUGH_STEP errors is the noise's as well; after a real step, or for a longer one,
    # it goes on.
    errors = np.append(se, 1)
    mid = at(np.array([0.0, 0.6, 0.0]) * cal.ROUGH_STEP * errors)
    crept = np.array([0.5, -0.5, 0.0]) * cal.STEP_TOL * errors
    assert not cal.negligible_step(J, mid)
    assert cal.negligible_step(J, mid, crept)
    assert not cal.negligible_step(J, mid, 3 * crept)
    far = at(np.array([0.0, 1.5, 0.0]) * cal.ROUGH_STEP * errors)
    assert not cal.negligible_step(J, far, crept)
