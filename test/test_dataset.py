"""``gear-dynamics dataset``: labelled cases of the twin with tooth faults, locally and on Dask."""

import csv
import json
import os

import numpy as np
import pytest

from gear_dynamics.cli import main as cli
from gear_dynamics.offline.dataset import Case, CaseSetup, DatasetSpec, write_dataset

Z = {'pinion': 36, 'gear': 40}
SHORT = dict(settle_s=0.3, seconds=0.3)


def test_the_grid_has_every_combination_and_one_healthy_case_per_point():
    spec = DatasetSpec(faults=('healthy', 'crack', 'pitch'), teeth=(3, 7),
                       severities={'crack': (0.1, 0.2, 0.3), 'pitch': (1e-6,)},
                       flanks=('drive', 'coast'), speeds_rpm=(3000.0, 3375.0))
    cases = spec.grid(Z)
    by = {f: [c for c in cases if c.fault == f] for f in spec.faults}
    assert len(by['healthy']) == 2                                  # one per speed
    assert len(by['crack']) == 2 * 2 * 3 * 2 * 2                    # members teeth sev flank spd
    assert len(by['pitch']) == 2 * 2                                # members, speeds
    assert [c.index for c in cases] == list(range(len(cases)))
    assert len({c.seed for c in cases}) == len(cases)
    every = DatasetSpec(faults=('crack',), teeth=(), members=('gear',)).grid(Z)
    assert sorted({c.tooth for c in every}) == list(range(1, 41))


def test_random_draws_are_reproducible_from_the_seed():
    spec = DatasetSpec(faults=('healthy', 'crack', 'spall'), teeth=(), speeds_rpm=(2000, 4000),
                       torques_nm=(50.0, 100.0), noises_m=(0.0, 1e-8), seed=4)
    a, b = spec.draws(50, Z), spec.draws(50, Z)
    assert a == b
    assert a != DatasetSpec(**{**spec.to_dict(), 'seed': 5}).draws(50, Z)
    assert all(2000 <= c.speed_rpm <= 4000 and 50 <= c.torque_nm <= 100 for c in a)
    assert all(1 <= c.tooth <= Z[c.member] for c in a if c.fault in ('crack', 'spall'))
    assert {c.fault for c in a} == {'healthy', 'crack', 'spall'}


def _rows(directory):
    with open(os.path.join(directory, 'index.csv')) as f:
        return list(csv.DictReader(f))


def test_the_cli_writes_labelled_cases_the_same_twice(tmp_path, capsys):
    args = ['dataset', '--faults', 'healthy,crack', '--members', 'pinion', '--crack', '0.3',
            '--noise', '0,2e-8', '--settle', '0.5', '--seconds', '0.6', '--workers', '2',
            '--no-progress', '--json']
    assert cli([*args, '--out', str(tmp_path / 'a')]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['cases'] == 4 and summary['faults'] == {'healthy': 2, 'crack': 2}
    assert cli([*args, '--out', str(tmp_path / 'b')]) == 0
    rows = _rows(tmp_path / 'a')
    assert rows == _rows(tmp_path / 'b')
    for row in rows:
        with np.load(tmp_path / 'a' / row['file']) as a, \
                np.load(tmp_path / 'b' / row['file']) as b:
            assert set(a.files) >= {'t', 'dte', 'mesh_phase', 'pinion_angle', 'gear_angle',
                                    'accel_pinion_radial', 'label'}
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k])      # bit for bit from the seed
            label = json.loads(str(a['label']))
            assert label['fault'] == row['fault'] and label['seed'] == int(row['seed'])
            assert a['t'][0] == 0.0 and a['t'][-1] == pytest.approx(0.6, abs=1e-4)
    crack = [r for r in rows if r['fault'] == 'crack']
    assert all(r['pinion_tsa_peak_tooth'] == '7' for r in crack)
    healthy = [r for r in rows if r['fault'] == 'healthy']
    assert all(float(r['pinion_ser']) < 1e-2 < float(c['pinion_ser'])
               for r in healthy for c in crack)
    # The noise is on the DTE alone: the clean and the noisy case differ by it.
    with np.load(tmp_path / 'a' / healthy[0]['file']) as clean, \
            np.load(tmp_path / 'a' / healthy[1]['file']) as noisy:
        assert np.std(noisy['dte'] - clean['dte']) == pytest.approx(2e-8, rel=0.05)
        np.testing.assert_array_equal(noisy['mesh_phase'], clean['mesh_phase'])
    pq = pytest.importorskip('pyarrow.parquet')
    table = pq.read_table(tmp_path / 'a' / 'index.parquet').to_pylist()
    assert [t['file'] for t in table] == [r['file'] for r in rows]
    assert table[1]['pinion_ser'] == pytest.approx(float(rows[1]['pinion_ser']), rel=1e-15)


def test_a_tooth_beyond_the_member_is_one_line(tmp_path, capsys):
    assert cli(['dataset', '--out', str(tmp_path), '--faults', 'crack', '--members', 'pinion',
                '--teeth', '37', '--no-progress']) == 2
    err = capsys.readouterr().err
    assert 'faults.pinion.tooth = 37' in err and len(err.strip().splitlines()) == 1


def test_a_dask_cluster_writes_the_same_dataset(tmp_path):
    distributed = pytest.importorskip('distributed')
    cases = DatasetSpec(faults=('healthy', 'spall'), members=('gear',),
                        severities={'spall': (3e-6,)}, **SHORT).grid(Z)
    setup = CaseSetup({}, **SHORT)
    local = write_dataset(cases, setup, str(tmp_path / 'local'), workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host='127.0.0.1',
                                  dashboard_address=':0', processes=True) as cluster, \
            distributed.Client(cluster) as client:
        remote = write_dataset(cases, setup, str(tmp_path / 'dask'), executor=client)
    assert remote == local
    for row in local:
        with np.load(tmp_path / 'local' / row['file']) as a, \
                np.load(tmp_path / 'dask' / row['file']) as b:
            np.testing.assert_array_equal(a['dte'], b['dte'])
    assert isinstance(cases[0], Case)
