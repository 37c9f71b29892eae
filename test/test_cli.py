import csv
import json
import os
import subprocess
import sys

import pytest

from gear_dynamics.cli import main
from gear_dynamics.model.engine import DEFAULT_STEPS_PER_PERIOD

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_cli(*args):
    """Run ``python -m gear_dynamics`` as a user would (a fresh process)."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, '-m', 'gear_dynamics', *args], capture_output=True,
                          text=True, env=env, timeout=300)


def test_simulate_json_and_csv(tmp_path):
    out = tmp_path / 'trace.csv'
    r = run_cli('simulate', '--preset', 'paper-light', '--omega-h', '1.2', '--periods', '20',
                '--json', '--out', str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {'omega_h', 'A', 'regime', 'lambda_min', 'lambda_max'} <= set(d)
    assert d['regime'] == 'single' and d['omega_h'] == 1.2
    with open(out) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ['tau', 'x1', 'y1', 'z1', 'x2', 'y2', 'z2', 'lambda']
    assert len(rows) == 1 + 20 * DEFAULT_STEPS_PER_PERIOD
    lam = [float(r[-1]) for r in rows[1:]]
    # Extremes refined between grid points can only widen the grid's peak-to-peak, by < 0.5 %.
    assert max(lam) - min(lam) <= d['A'] + 1e-12
    assert max(lam) - min(lam) == pytest.approx(d['A'], rel=1e-2)


def test_simulate_reference_method(capsys):
    assert main(['simulate', '--omega-h', '1.0', '--method', 'reference', '--transient-periods',
                 '100', '--periods', '10', '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert d['method'] == 'reference' and d['regime'] == 'none'


def test_set_overrides_change_the_result(capsys):
    main(['simulate', '--omega-h', '0.5', '--json', '--periods', '10'])
    a = json.loads(capsys.readouterr().out)
    main(['simulate', '--omega-h', '0.5', '--json', '--periods', '10', '--set', 'k_hm1=2'])
    b = json.loads(capsys.readouterr().out)
    assert a['regime'] == 'single' and b['regime'] == 'double'


def test_sweep_csv_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / 'curve.csv', tmp_path / 'curve.png'
    assert main(['sweep', '--omega-h', '0.9:1.2:0.1', '--direction', 'both', '--periods', '20',
                 '--transient-periods', '100', '--out', str(out), '--plot', str(png),
                 '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d['points']) == 8
    assert [p['direction'] for p in d['points']] == ['up'] * 4 + ['down'] * 4
    assert [p['omega_h'] for p in d['points'][:4]] == pytest.approx([0.9, 1.0, 1.1, 1.2])
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert {'omega_h', 'A', 'regime', 'lambda_min', 'lambda_max', 'direction'} <= set(rows[0])
    assert png.stat().st_size > 10000 and png.read_bytes()[:4] == b'\x89PNG'


def test_bifurcation_outputs(tmp_path, capsys):
    out = tmp_path / 'bif.csv'
    assert main(['bifurcation', '--omega-h', '1.0:1.2:0.1', '--periods', '16',
                 '--transient-periods', '100', '--out', str(out), '--plot',
                 str(tmp_path / 'b.png'), '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert all(len(p['poincare']) == 16 for p in d['points'])
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 16 and set(rows[0]) >= {'omega_h', 'lambda'}


@pytest.mark.parametrize('args,needle', [
    (['simulate', '--omega-h', '1', '--set', 'k_hm1=-1'], 'k_hm1 = -1.0'),
    (['simulate', '--omega-h', '1', '--set', 'nonsense=1'], 'nonsense'),
    (['simulate', '--omega-h', '1', '--set', 'k_hm1'], 'KEY=VALUE'),
    (['simulate', '--omega-h', 'fast'], 'invalid float'),
    (['simulate', '--omega-h', '-2'], 'omega_h'),
    (['sweep', '--omega-h', '1.5:0.5:0.1'], 'START <= STOP'),
    (['sweep', '--omega-h', '1:2'], 'START:STOP:STEP'),
    (['simulate', '--omega-h', '1', '--preset', 'nope'], 'invalid choice'),
    (['simulate', '--omega-h', '1', '--out', '/dev/null/dir/x.csv'], 'cannot create'),
    (['sweep', '--omega-h', '1:1.1:0.1', '--plot', 'curve.pnx'], "unknown plot format 'pnx'"),
    (['map', '--values', '1:0.5:0.1', '--omega-h', '1:1.1:0.1'], 'values = '),
    ([], 'required'),
])
def test_bad_arguments_give_one_line_and_nonzero_exit(args, needle):
    r = run_cli(*args)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in r.stderr, r.stderr


def test_console_script_is_installed_next_to_python():
    exe = os.path.join(os.path.dirname(sys.executable), 'gear-dynamics')
    if not os.path.exists(exe):
        pytest.skip('package not installed in this interpreter (run through make test)')
    r = subprocess.run([exe, '--version'], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith('gear-dynamics ')


def test_outputs_are_checked_and_their_folders_made_before_computing(tmp_path, monkeypatch,
                                                                     capsys):
    # A missing folder is created (as reproduce does), before anything is computed.
    out = tmp_path / 'new' / 'deeper' / 'map.npz'
    r = run_cli('map', '--values', '1.0:1.0:0.1', '--omega-h', '1.0:1.0:0.1', '--periods', '5',
                '--transient-periods', '5', '--out', str(out))
    assert r.returncode == 0, r.stderr
    assert out.exists()
    # An output that cannot be written fails at once, with one line and no computation.
    import gear_dynamics.cli.model as cli_module
    computed = []
    monkeypatch.setattr(cli_module, 'sweep', lambda *a, **k: computed.append(a) or [])
    assert main(['sweep', '--omega-h', '0.5:1.5:0.001', '--out', '/dev/null/x/curve.csv']) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and '/dev/null/x/curve.csv' in err
    assert 'ValueError' not in err and 'Traceback' not in err
    assert computed == []                                        # 1001 points were not run


def test_sweep_into_a_closed_pipe_exits_cleanly():
    r = subprocess.run(f'{sys.executable} -m gear_dynamics sweep --omega-h 0.5:1.5:0.01 '
                       '--periods 5 --transient-periods 5 --independent | head -n 1',
                       shell=True, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=ROOT), executable='/bin/bash')
    assert r.stdout.count('\n') == 1
    assert 'Traceback' not in r.stderr and 'Error' not in r.stderr, r.stderr


def test_python_m_from_the_folder_that_holds_the_clone(tmp_path):
    """The README's ~/ws/src: a folder named gear_dynamics (the clone) in the working directory
    must not hide the package."""
    (tmp_path / 'gear_dynamics').mkdir()                   # the clone's root: no __init__.py
    r = subprocess.run([sys.executable, '-m', 'gear_dynamics', '--version'], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith('gear-dynamics ')


NODE_RECORDING = os.path.join(ROOT, 'test', 'data', 'node_recording.mcap')


def test_export_gives_a_column_per_joint_and_field_and_the_samples_once(tmp_path, capsys):
    assert main(['export', NODE_RECORDING, '--out', str(tmp_path)]) == 0
    out = capsys.readouterr()
    files = out.out.split()
    with open(tmp_path / 'order_amplitudes.csv') as f:
        header = next(csv.reader(f))
    assert {'order_1.position', 'order_5.velocity', 'A.position', 'order_2.effort'} <= set(header)
    assert 'name' not in header and 'position' not in header
    with open(tmp_path / 'diagnostics.csv') as f:
        header = next(csv.reader(f))
    assert 'status.sim_node: gear model.values.lag_ms' in header
    assert not any(f.endswith('dte_full.csv') for f in files)       # dte_samples.csv has them
    assert 'dte_full left out' in out.err
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        assert 'no Parquet files: pyarrow is not installed' in out.err


def test_runup_answers_in_the_unit_typed(tmp_path):
    r = run_cli('runup', '--from', '-100', '--to', '3000', '--rate', '1000', '--out',
                str(tmp_path))
    assert r.returncode == 2
    assert r.stderr.strip() == ('gear-dynamics: error: --from -100 rpm: a speed > 0 and <= '
                                '954930 rpm')
    r = run_cli('runup', '--from', '100', '--to', '3000', '--rate', '0', '--unit', 'rad/s',
                '--out', str(tmp_path))
    assert 'rad/s/s' in r.stderr and '--rate 0 rad/s/s' in r.stderr


def test_sweep_and_bifurcation_say_what_they_wrote_and_head_their_rows(tmp_path):
    base = ('--omega-h', '1.0:1.02:0.01', '--periods', '5', '--transient-periods', '5')
    r = run_cli('sweep', *base, '--out', str(tmp_path / 's.csv'))
    assert r.returncode == 0 and r.stdout.strip() == f"{tmp_path / 's.csv'}: written (3 points)"
    r = run_cli('sweep', *base)
    assert r.stdout.splitlines()[0].split() == ['omega_h', 'dir', 'A', 'regime']
    r = run_cli('bifurcation', *base)
    assert r.stdout.splitlines()[0].split()[:3] == ['omega_h', 'dir', 'period']
    with open(tmp_path / 's.csv') as f:
        assert {'lyapunov', 'diverged'} <= set(next(csv.reader(f)))


def test_setup_py_declares_nothing_setuptools_warns_about():
    r = subprocess.run([sys.executable, 'setup.py', '--name'], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == 'gear_dynamics'
    assert 'Unknown distribution option' not in r.stderr, r.stderr


def test_the_tree_passes_ruff_with_blind_excepts_checked():
    ruff = os.path.join(os.path.dirname(sys.executable), 'ruff')
    if not os.path.exists(ruff):
        pytest.skip('ruff is not installed next to this interpreter (make test installs it)')
    with open(os.path.join(ROOT, 'ruff.toml')) as f:
        assert "'BLE'" in f.read()                    # a `noqa: BLE001` means something
    r = subprocess.run([ruff, 'check', 'gear_dynamics', 'test', 'bench', 'launch', 'setup.py'],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout


def test_make_venv_leaves_the_kernel_cache_warm():
    """`make run` publishes within a second or two: make venv compiled the kernels already."""
    stamp = os.path.join(os.path.dirname(os.path.dirname(sys.executable)), '.installed')
    if not os.path.exists(stamp) or os.environ.get('GEAR_DYNAMICS_NO_JIT'):
        pytest.skip('not run through make (no .venv/.installed), or without JIT')
    r = subprocess.run([sys.executable, '-c', 'from gear_dynamics.realtime import '
                        'compile_kernels; print(compile_kernels().from_cache)'],
                       capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 0 and r.stdout.strip() == 'True', r.stdout + r.stderr


# Arrays of growing size made and freed, as a streamed recording's blocks and joins are: the
# page faults they cost (glibc hands arrays past its mmap threshold back to the kernel).
_GROWING_ARRAYS = """
import resource, sys
from gear_dynamics.cli.common import keep_freed_memory
if sys.argv[1] == 'keep':
    assert keep_freed_memory()
import numpy as np
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    for mb in (1, 2, 4, 8, 16, 24, 31):
        a = np.ones(mb << 17)
        del a
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc mallopt')
def test_the_command_keeps_freed_memory_for_the_next_arrays():
    """What ``gear-dynamics`` does at its start (keep_freed_memory, glibc's mallopt): the same
    arrays made and freed fault in about half the pages (measured 5 900-7 000 against
    2 800-3 300; a fresh analyze of a 120 s bag spent 1.8 s of ~5 s in them)."""
    faults = {how: int(subprocess.run([sys.executable, '-c', _GROWING_ARRAYS, how], check=True,
                                      capture_output=True, text=True, timeout=60).stdout)
              for how in ('default', 'keep')}
    assert faults['keep'] < 0.7 * faults['default']
