"""The ``gear-dynamics`` command line: a thin layer of argparse over the engine and analysis.

Every error a user can cause ends in one line on stderr and a non-zero exit code, never a
traceback.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import contextlib
import csv
import dataclasses
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

from gear_dynamics import __version__
from gear_dynamics.bag.reader import RecordingError
from gear_dynamics.model.engine import DEFAULT_STEPS_PER_PERIOD, METHODS, simulate
from gear_dynamics.model.gear_pair import STATE_NAMES
from gear_dynamics.model.geometry import RPM
from gear_dynamics.model.params import DimensionlessParams, PHYSICAL_SPEC, with_overrides
from gear_dynamics.model.presets import OMEGA_N_READINGS, preset, PRESETS
from gear_dynamics.model.steady_state import Regime
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.study.periodic import NoConvergence, SHOOTING_STEPS
from gear_dynamics.study.sweep import DIRECTIONS, parse_range, RunSettings, sweep, SweepPoint


class UsageError(Exception):
    """A bad command line, reported in one line."""


def _output(path: str | None, kind: str = 'file') -> str | None:
    """Check an output path before any computation: create its folder, refuse what cannot be.

    A ``--plot`` path must end in a format matplotlib writes. Returns the path.
    """
    if not path:
        return path
    if kind == 'plot':
        suffix = os.path.splitext(path)[1].lstrip('.').lower()
        formats = ('png', 'pdf', 'svg', 'svgz', 'eps', 'ps', 'jpg', 'jpeg', 'tif', 'tiff',
                   'webp', 'pgf', 'raw', 'rgba')
        if suffix not in formats:
            raise UsageError(f'{path}: unknown plot format {suffix!r} (one of '
                             f"{', '.join(formats)})")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        raise UsageError(f'{path}: cannot create its folder: {e.strerror}') from None
    if os.path.isdir(path) and kind != 'dir':
        raise UsageError(f'{path}: is a directory')
    if not os.access(folder, os.W_OK):
        raise UsageError(f'{path}: the folder {folder} is not writable')
    return path


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage block
        raise UsageError(message)


def _params_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--preset', default='paper-light', choices=sorted(PRESETS),
                   help='dimensionless parameter preset (default: paper-light)')
    p.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                   help='override a parameter (repeatable); comma lists for harmonic series')


def _model_args(p: argparse.ArgumentParser) -> None:
    _params_args(p)
    p.add_argument('--transient-periods', type=int, default=300, metavar='N',
                   help='mesh periods discarded before the window (default 300)')
    p.add_argument('--periods', type=int, default=100, metavar='M',
                   help='mesh periods analysed (default 100)')
    p.add_argument('--method', choices=METHODS, default='fixed',
                   help='fixed: compiled RK4 with switch location; rk6: the same, sixth order; '
                   'reference: DOP853 + events')
    p.add_argument('--steps-per-period', type=int, default=DEFAULT_STEPS_PER_PERIOD,
                   metavar='N', help=f'fixed steps per mesh period (default '
                   f'{DEFAULT_STEPS_PER_PERIOD})')
    p.add_argument('--json', action='store_true', help='print the result as JSON on stdout')


def _sweep_args(p: argparse.ArgumentParser) -> None:
    _model_args(p)
    p.add_argument('--omega-h', required=True, metavar='START:STOP:STEP',
                   help='mesh frequency range, e.g. 0.5:1.5:0.005')
    p.add_argument('--direction', choices=DIRECTIONS, default='up')
    p.add_argument('--independent', action='store_true',
                   help='start every point from equilibrium (no continuation), on all cores')
    p.add_argument('--workers', type=int, default=None, help='local processes (default: cores)')
    p.add_argument('--out', metavar='FILE.csv', help='write the rows as CSV')
    p.add_argument('--plot', metavar='FILE.png', help='write a plot')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    _scheduler_arg(p)


def _scheduler_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='submit the work to a Dask (dask.distributed) scheduler, e.g. '
                   'tcp://10.0.0.5:8786, instead of the local cores')


def _unit_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--unit', choices=('rpm', 'rad/s'), default='rpm',
                   help='speed unit of --plot (default rpm; --json stays in SI, rad/s)')


def _orbit_args(p: argparse.ArgumentParser) -> None:
    _params_args(p)
    p.add_argument('--transient-periods', type=int, default=300, metavar='N',
                   help='brute-force mesh periods before the first Newton step (default 300)')
    p.add_argument('--steps-per-period', type=int, default=SHOOTING_STEPS, metavar='N',
                   help=f'fixed steps per mesh period of the shooting (default {SHOOTING_STEPS})')
    p.add_argument('--json', action='store_true', help='print the result as JSON on stdout')


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``gear-dynamics``."""
    parser = _Parser(prog='gear-dynamics', description='Spiral bevel gear pair dynamics '
                     '(Li, Li & Zheng 2010): simulation, sweeps, bifurcation diagrams.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    sim = sub.add_parser('simulate', help='one steady state')
    _model_args(sim)
    sim.add_argument('--omega-h', type=float, required=True, metavar='W',
                     help='dimensionless mesh frequency')
    sim.add_argument('--out', metavar='TRACE.csv', help='write the window as CSV')
    _sweep_args(sub.add_parser('sweep', help='A and regime against omega_h (Figures 2, 3)'))
    bif = sub.add_parser('bifurcation', help='Poincare samples against omega_h (Figure 4)')
    _sweep_args(bif)
    bif.add_argument('--lyapunov', action='store_true',
                     help='estimate the largest Lyapunov exponent per point (marks chaos)')
    rep = sub.add_parser('reproduce', help="the paper's Figures 2-7, data and comparison")
    rep.add_argument('--figure', default='all', choices=['2', '3', '4', '5', '6', '7', 'all'])
    rep.add_argument('--out', default='figures', metavar='DIR',
                     help='where the figures go (default figures; the repository keeps its own '
                     'in docs/figures)')
    rep.add_argument('--transient-periods', type=int, default=300, metavar='N')
    rep.add_argument('--periods', type=int, default=100, metavar='M')
    rep.add_argument('--workers', type=int, default=None)
    rep.add_argument('--no-progress', action='store_true')
    rep.add_argument('--fitted', action='store_true',
                     help="with the paper fit's presets (paper-light-fit, paper-heavy-fit)")
    rep.add_argument('--sensitivity', action='store_true',
                     help='also run every sweep panel over k_ij x zeta_h (sensitivity.md)')
    rep.add_argument('--orbits', action='store_true',
                     help='also draw the continued periodic orbits with their stability over '
                     'the sweeps of each sweep figure (orbits_figure<n>.png)')
    _scheduler_arg(rep)
    mp = sub.add_parser('map', help='regime over a stiffness key x omega_h, as an image')
    mp.add_argument('--preset', default='paper-light', choices=sorted(PRESETS))
    mp.add_argument('--key', default='k_hm1', help='the second axis (default k_hm1)')
    mp.add_argument('--values', default='0.5:2.0:0.05', metavar='START:STOP:STEP')
    mp.add_argument('--omega-h', default='0.5:1.5:0.01', metavar='START:STOP:STEP')
    mp.add_argument('--transient-periods', type=int, default=300, metavar='N')
    mp.add_argument('--periods', type=int, default=100, metavar='M')
    mp.add_argument('--out', metavar='MAP.npz', help='the arrays (regime, A, period)')
    mp.add_argument('--plot', metavar='MAP.png')
    mp.add_argument('--workers', type=int, default=None)
    mp.add_argument('--no-progress', action='store_true')
    _scheduler_arg(mp)
    po = sub.add_parser('periodic', help='a periodic orbit by shooting, with its Floquet '
                        'multipliers')
    _orbit_args(po)
    po.add_argument('--omega-h', type=float, required=True, metavar='W',
                    help='dimensionless mesh frequency')
    po.add_argument('--period-n', type=int, default=None, metavar='N',
                    help='period in mesh periods (default: what the brute-force start settles to)')
    po.add_argument('--from-sweep', nargs='?', const='up', choices=('up', 'down'),
                    help='start from the state an up (default) or down sweep reaches at W')
    po.add_argument('--max-iter', type=int, default=40, metavar='N',
                    help='Newton iterations allowed (default 40)')
    co = sub.add_parser('continue', help='follow a branch of periodic orbits through folds, '
                        'with stability and bifurcations')
    _orbit_args(co)
    co.add_argument('--omega-h', required=True, metavar='START:STOP or W',
                    help='the range of omega_h to continue over, or the fixed omega_h with '
                    '--param')
    co.add_argument('--param', metavar='KEY', help='continue in this parameter key instead')
    co.add_argument('--values', metavar='START:STOP', help='its range (with --param)')
    co.add_argument('--period-n', type=int, default=1, metavar='N')
    co.add_argument('--ds-max', type=float, default=0.02, metavar='DS',
                    help='largest arclength step (default 0.02: about 200 points on [0.5, 1.5])')
    co.add_argument('--switch', action='store_true',
                    help='also follow the period-doubled branches born on the branch')
    co.add_argument('--overlay-sweep', type=float, default=None, metavar='STEP',
                    help='with --plot: draw up and down brute-force sweeps at this omega_h step')
    co.add_argument('--out', metavar='FILE.csv', help='the branch points as CSV')
    co.add_argument('--plot', metavar='FILE.png', help='A against the parameter, stable solid, '
                    'unstable dashed, bifurcations marked')
    ba = sub.add_parser('basins', help='basins of attraction over two initial coordinates')
    _orbit_args(ba)
    ba.add_argument('--omega-h', type=float, required=True, metavar='W')
    ba.add_argument('--grid', default='41x41', metavar='NxM', help='grid points (default 41x41)')
    ba.add_argument('--coords', default='lambda,lambda_dot', metavar='A,B',
                    help='the two coordinates (default lambda,lambda_dot; the others at rest)')
    ba.add_argument('--range', default='-3:3,-3:3', metavar='A0:A1,B0:B1',
                    help='their ranges, in b and b per tau (default -3:3,-3:3)')
    ba.add_argument('--plot', metavar='FILE.png')
    ba.add_argument('--workers', type=int, default=None, help='local processes (default: cores)')
    ba.add_argument('--no-progress', action='store_true')
    _scheduler_arg(ba)
    ru = sub.add_parser('runup', help='a run-up or coast-down of the physical gear set on the '
                        'real-time core, recorded like a rig recording')
    ru.add_argument('--params-file', metavar='FILE.yaml',
                    help="the node's parameter file (gear.*, operating_point.torque)")
    ru.add_argument('--from', dest='speed_from', type=float, required=True, metavar='SPEED',
                    help='pinion speed at the start (in --unit)')
    ru.add_argument('--to', dest='speed_to', type=float, required=True, metavar='SPEED',
                    help='pinion speed at the end (in --unit)')
    ru.add_argument('--rate', type=float, required=True, metavar='RATE',
                    help='speed change per second (in --unit per s)')
    ru.add_argument('--unit', choices=('rpm', 'rad/s'), default='rpm',
                    help='unit of the speeds (default rpm)')
    ru.add_argument('--torque', type=float, default=None, metavar='N*m',
                    help='mean pinion torque at the start (default: the parameter file, 96.25)')
    ru.add_argument('--torque-to', type=float, default=None, metavar='N*m',
                    help='torque at the end of the ramp (default: constant)')
    ru.add_argument('--dwell', type=float, default=0.5, metavar='S',
                    help='seconds at the start and the end speed (default 0.5)')
    ru.add_argument('--out', default='recordings', metavar='DIR',
                    help='where the bag directory goes (default recordings)')
    ru.add_argument('--no-progress', action='store_true')
    an = sub.add_parser('analyze', help='summarise a recording (MCAP)')
    an.add_argument('file', metavar='FILE.mcap')
    an.add_argument('--json', action='store_true', help='print the result as JSON')
    an.add_argument('--plot', metavar='OUT.png', help='trace, spectrum, A against speed')
    an.add_argument('--window', type=float, default=0.1, metavar='S',
                    help='window of A and regime, s (default 0.1)')
    _unit_arg(an)
    pf = sub.add_parser('paper-fit', help="score the paper's unstated k_ij and zeta_h against "
                        'what its text states of Figures 2, 3, 5 and 6 (paper_fit.md)')
    pf.add_argument('--k-ij', metavar='LIST',
                    help='bearing stiffnesses to try (default 0.125,0.25,0.5,1,2,4)')
    pf.add_argument('--zeta-h', metavar='LIST',
                    help='lambda-equation dampings to try (default 0.00625,0.0125,0.025,0.05,'
                    '0.1)')
    pf.add_argument('--b', metavar='LIST',
                    help='dimensionless half backlashes b/l to try, the length reading '
                    '(default 0.5,1,2: l the whole backlash, the half backlash, a quarter)')
    pf.add_argument('--omega-n', metavar='LIST',
                    help='which stiffness defines omega_n on a panel that changes a flank: '
                    "'reference' (as stated), 'mean' (of the two flanks) (default both)")
    pf.add_argument('--out', default='figures', metavar='DIR',
                    help='where paper_fit.md and .json go (default figures)')
    pf.add_argument('--workers', type=int, default=None)
    pf.add_argument('--no-progress', action='store_true')
    _scheduler_arg(pf)
    ca = sub.add_parser('calibrate', help='fit gear parameters to a recording, with standard '
                        'errors; writes a parameter file sim_node runs')
    ca.add_argument('file', metavar='RECORDING', help='a bag directory or MCAP file')
    ca.add_argument('--fit', required=True, metavar='KEYS',
                    help='comma-separated gear.* keys, e.g. gear.khm1,gear.ch,gear.e_r[0]')
    ca.add_argument('--signal', default='dte', metavar='SIGNAL',
                    help="the measured transmission error: 'dte' (the node's own, full rate), "
                    'TOPIC.FIELD, e.g. /rig/te.data (m), or encoders:TOPIC[:PINION,GEAR], a '
                    'JointState of both angles (rad; joints pinion,gear by default)')
    ca.add_argument('--params-file', metavar='FILE.yaml',
                    help="starting values (default: the recording's gear set)")
    ca.add_argument('--out', required=True, metavar='FITTED.yaml',
                    help='the fitted parameter file')
    ca.add_argument('--skip', type=float, default=0.05, metavar='S',
                    help='seconds at the start left out (default 0.05)')
    ca.add_argument('--workers', type=int, default=None, help='processes (default: all cores)')
    ca.add_argument('--population', type=int, default=8,
                    help='global stage: candidates per fitted parameter (default 8)')
    ca.add_argument('--generations', type=int, default=25,
                    help='global stage: most generations (default 25)')
    ca.add_argument('--seed', type=int, default=0)
    ca.add_argument('--json', action='store_true', help='print the result as JSON')
    _scheduler_arg(ca)
    co = sub.add_parser('compare', help='order cuts of two recordings side by side (e.g. the '
                        'twin beside the rig against an offline run-up)')
    co.add_argument('file', metavar='A.mcap', help='the reference recording')
    co.add_argument('other', metavar='B.mcap', help='the recording compared with it')
    co.add_argument('--bins', type=int, default=40, help='speed bins (default 40)')
    co.add_argument('--json', action='store_true', help='print the result as JSON')
    co.add_argument('--plot', metavar='OUT.png', help='order cuts and A of both')
    _unit_arg(co)
    ex = sub.add_parser('export', help='a recording to CSV (and Parquet with pyarrow) per topic')
    ex.add_argument('file', metavar='FILE.mcap')
    ex.add_argument('--out', required=True, metavar='DIR')
    rs = sub.add_parser('resimulate', help='run a recording again, report the largest deviation')
    rs.add_argument('file', metavar='FILE.mcap')
    rs.add_argument('--json', action='store_true')
    rp = sub.add_parser('replay', help='republish a recording through rclpy')
    rp.add_argument('file', metavar='FILE.mcap')
    rp.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    rp.add_argument('--loop', action='store_true', help='start again at the end')
    rp.add_argument('--delay', type=float, default=0.5, metavar='S',
                    help='at least this long between the publishers and the first message '
                    '(default 0.5)')
    rp.add_argument('--wait', type=float, default=5.0, metavar='S',
                    help='wait up to this long for the subscribers there are to match the '
                    'publishers before the clock starts (default 5; 0: do not wait)')
    rp.add_argument('--topics', metavar='T1,T2', help='only these topics (names or suffixes; '
                    'default: all but the 20 kHz dte_full)')
    rp.add_argument('--clock', action='store_true',
                    help='also publish /clock with the recorded time (for use_sim_time nodes)')
    cm = sub.add_parser('command', help='command a running sim_node through its parameters '
                        'and services (needs only rclpy: no ros2 command line)')
    cm.add_argument('--node', default='/sim_node', metavar='NAME',
                    help='the node (default /sim_node; e.g. /rig1/sim_node)')
    cm.add_argument('--torque', type=float, metavar='N*m', help='pinion torque command')
    cm.add_argument('--speed', type=float, metavar='RAD_S', help='pinion speed command, rad/s')
    cm.add_argument('--set', dest='node_params', action='append', default=[],
                    metavar='NAME=VALUE', help='set a node parameter live (repeatable), e.g. '
                    'gear.khm1=3e8')
    cm.add_argument('--reset', action='store_true', help='back to the static equilibrium')
    cm.add_argument('--record', choices=('on', 'off'), help='start or stop the recording')
    cm.add_argument('--timeout', type=float, default=10.0, metavar='S',
                    help='longest wait for the node (default 10)')
    mo = sub.add_parser('monitor', help='a live terminal view of a running sim_node: speed, '
                        'torque, A, regime, orders, real-time factor')
    mo.add_argument('--node', default='/sim_node', metavar='NAME',
                    help='the node (default /sim_node)')
    mo.add_argument('--once', action='store_true', help='print one view and exit')
    mo.add_argument('--duration', type=float, default=math.inf, metavar='S',
                    help='exit after this long (default: until Ctrl-C)')
    mo.add_argument('--timeout', type=float, default=10.0, metavar='S',
                    help='give up when no status came in this long (default 10)')
    return parser


def _live(action: str, **kwargs: Any) -> Any:
    try:
        from gear_dynamics.ros import live
    except ImportError as e:
        raise UsageError(f'{action} needs rclpy: {e}') from None
    return live.run(action, **kwargs)


def cmd_command(args: argparse.Namespace) -> int:
    """``command``: torque, speed and parameters of a running sim_node; the node's answers."""
    from gear_dynamics.ros.live import parse_value
    params: dict[str, Any] = {}
    if args.torque is not None:
        params['operating_point.torque'] = args.torque
    if args.speed is not None:
        params['operating_point.speed'] = args.speed
    for item in args.node_params:
        name, sep, text = item.partition('=')
        if not sep or not name.strip():
            raise UsageError(f'--set {item!r}: expected NAME=VALUE')
        params[name.strip()] = parse_value(text)
    if not (params or args.reset or args.record):
        raise UsageError('nothing to do: give --torque, --speed, --set, --reset or --record')
    record = None if args.record is None else args.record == 'on'
    answers = _live('command', target=args.node, parameters=params, reset=args.reset,
                    record=record, timeout=args.timeout)
    for a in answers:
        print(a.line(), file=sys.stdout if a.ok else sys.stderr)
    return 0 if all(a.ok for a in answers) else 1


def cmd_monitor(args: argparse.Namespace) -> int:
    """``monitor``: the node's status, redrawn once per diagnostics message."""
    for name in ('duration', 'timeout'):
        if not getattr(args, name) > 0:
            raise UsageError(f'--{name} {getattr(args, name):g}: seconds, > 0')
    return _live('monitor', target=args.node, out=sys.stdout, once=args.once,
                 duration=args.duration, timeout=args.timeout,
                 clear=sys.stdout.isatty() and not args.once)


def _params(args: argparse.Namespace) -> DimensionlessParams:
    overrides = {}
    for item in args.overrides:
        key, sep, value = item.partition('=')
        if not sep:
            raise UsageError(f'--set {item!r}: expected KEY=VALUE')
        overrides[key.strip()] = value
    return with_overrides(preset(args.preset), overrides)


def _settings(args: argparse.Namespace) -> RunSettings:
    return RunSettings(args.transient_periods, args.periods, args.steps_per_period, args.method,
                       lyapunov=bool(getattr(args, 'lyapunov', False)))


def _executor(args: argparse.Namespace):  # noqa: ANN202 - a dask Client or None
    if not getattr(args, 'scheduler', None):
        return None
    try:
        from distributed import Client
    except ImportError:
        raise UsageError('--scheduler needs dask.distributed (pip install '
                         '"dask[distributed]")') from None
    try:
        return Client(args.scheduler, timeout=10)
    except (OSError, TimeoutError) as e:
        raise UsageError(f'cannot reach the Dask scheduler {args.scheduler}: {e}') from None


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in d.items()}


def cmd_simulate(args: argparse.Namespace) -> int:
    """``simulate``: one steady state from the default initial condition."""
    params = _params(args)
    _output(args.out)
    r = simulate(params, args.omega_h, transient_periods=args.transient_periods,
                 periods=args.periods, method=args.method, steps_per_period=args.steps_per_period,
                 record=bool(args.out))
    if args.out:
        with open(args.out, 'w', newline='') as f:
            w = csv.writer(f)
            w.writerow(('tau',) + STATE_NAMES)
            w.writerows(r.trace.tolist())
    s = r.summary
    if args.json:
        print(json.dumps(_finite({**s.to_dict(), 'method': args.method})))
    else:
        print(f'omega_h = {s.omega_h:g}: A = {s.A:.6g}, regime = {s.regime.label}, '
              f'lambda in [{s.lambda_min:.6g}, {s.lambda_max:.6g}], period-{s.period or "?"}')
    return 0


def _progress(total: int, enabled: bool):  # noqa: ANN202
    if not enabled or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm
    bar = tqdm(total=total, unit='pt', file=sys.stderr, leave=False)
    return bar, bar.update


@contextlib.contextmanager
def _long_run(args: argparse.Namespace, total: int):  # noqa: ANN202
    """A progress callback (a bar on a terminal) and the Dask client, if any, for a long run."""
    bar, update = _progress(total, not args.no_progress)
    client = _executor(args)
    try:
        yield update, client
    finally:
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()


def _run_sweep(args: argparse.Namespace) -> list[SweepPoint]:
    params = _params(args)
    _output(args.out)
    _output(args.plot, 'plot')
    omegas = parse_range(args.omega_h)
    n = len(omegas) * (2 if args.direction == 'both' else 1)
    with _long_run(args, n) as (update, client):
        return sweep(params, omegas, direction=args.direction,
                     continuation=not args.independent, settings=_settings(args),
                     workers=args.workers, executor=client, progress=update)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: A, regime and lambda extremes per mesh frequency."""
    points = _run_sweep(args)
    rows = [p.row() for p in points]
    if args.out:
        _write_rows(args.out, rows)
    if args.plot:
        from gear_dynamics.study.plots import draw_sweep, save
        save(draw_sweep, points, args.plot, f'{args.preset} {" ".join(args.overrides)}')
    if args.json:
        print(json.dumps({'points': [_finite(r) for r in rows]}))
    elif args.out or args.plot:
        _wrote(args, f'{len(rows)} points')
    else:
        print(f"{'omega_h':>7} {'dir':>4} {'A':>10} regime")
        for r in rows:
            print(f"{r['omega_h']:7.4f} {r['direction']:>4} {r['A']:10.5g} {r['regime']}")
    return 0


def _wrote(args: argparse.Namespace, what: str) -> None:
    """One line on what --out and --plot wrote."""
    print(', '.join(f'{path}: written' for path in (args.out, args.plot) if path)
          + f' ({what})')


def cmd_bifurcation(args: argparse.Namespace) -> int:
    """``bifurcation``: Poincare samples of lambda per mesh frequency."""
    points = _run_sweep(args)
    if args.out:
        with open(args.out, 'w', newline='') as f:
            w = csv.writer(f)
            w.writerow(('omega_h', 'lambda', 'direction', 'regime', 'period'))
            for p in points:
                for v in p.state.poincare:
                    w.writerow((p.state.omega_h, float(v), p.direction, p.state.regime.label,
                                p.state.period))
    if args.plot:
        from gear_dynamics.study.plots import draw_bifurcation, save
        save(draw_bifurcation, points, args.plot, f'{args.preset} {" ".join(args.overrides)}')
    if args.json:
        print(json.dumps({'points': [
            {**_finite(p.row()), 'poincare': [float(v) for v in p.state.poincare]}
            for p in points]}))
    elif args.out or args.plot:
        _wrote(args, f'{sum(len(p.state.poincare) for p in points)} Poincare samples of '
               f'{len(points)} points')
    else:
        print(f"{'omega_h':>7} {'dir':>4} {'period':>8}  last Poincare samples of lambda")
        for p in points:
            period = f'period-{p.state.period or "?"}'
            print(f'{p.state.omega_h:7.4f} {p.direction:>4} {period:>8}  '
                  f'{np.round(p.state.poincare[-4:], 4).tolist()}')
    return 0


def _read(path: str, topics: set[str] | None = None):  # noqa: ANN202
    from gear_dynamics import bag
    rec = bag.read(path, topics)
    if rec.damage:
        print(f'gear-dynamics: warning: {path}: {rec.damage}', file=sys.stderr)
    return rec


def cmd_analyze(args: argparse.Namespace) -> int:
    """``analyze``: durations, counts, rates, A and regime per window, spectrum."""
    from gear_dynamics import offline
    if not (math.isfinite(args.window) and args.window > 0):
        raise UsageError(f'--window {args.window:g}: a window length in seconds, > 0')
    _output(args.plot, 'plot')
    rec = _read(args.file)
    result = offline.analyze(rec, args.window)
    if rec.summary and not result['windows'] and result['samples']:
        raise UsageError(f"--window {args.window:g}: longer than the recording's full-rate "
                         f"samples ({result['duration_s']:.3g} s)")
    if args.plot:
        offline.plot_analysis(rec, result, args.plot, args.unit)
    result.pop('_spectrum', None)
    if args.json:
        print(json.dumps(result, default=float))
    else:
        print(f"{args.file}: {result['duration_s']:.3f} s, {result['samples']} full-rate samples"
              f"{'' if result['complete'] else ' (incomplete file)'}")
        for topic, c in result['topics'].items():
            rate = f"{c['rate_hz']:.1f} Hz" if c['rate_hz'] else '-'
            print(f"  {topic:<28} {c['type']:<34} {c['count']:>8} msgs  {rate}")
        spec = result.get('spectrum')
        if spec and spec['mesh_hz']:
            print(f"  mesh frequency {spec['mesh_hz']:.1f} Hz; orders: " + ', '.join(
                f"{o['order']}x {o['amplitude_m'] * 1e6:.3g} um" for o in spec['orders']))
        regimes = [w['regime'] for w in result['windows']]
        if regimes:
            print('  regimes per window: ' + ', '.join(
                f'{r} {regimes.count(r)}' for r in ('none', 'single', 'double')))
    return 0


def cmd_paper_fit(args: argparse.Namespace) -> int:
    """``paper-fit``: the (k_ij, zeta_h) grid scored against the paper's statements."""
    from gear_dynamics.study import paper_fit as F

    def floats(text: str, option: str) -> list[float]:
        values = [_float(v, option) for v in text.split(',') if v.strip()]
        if not values or not all(math.isfinite(v) and v > 0 for v in values):
            raise UsageError(f'{option} {text!r}: positive numbers separated by commas')
        return values

    k_ijs = F.FIT_K_IJ if args.k_ij is None else floats(args.k_ij, '--k-ij')
    zetas = F.FIT_ZETA_H if args.zeta_h is None else floats(args.zeta_h, '--zeta-h')
    bs = F.FIT_B if args.b is None else floats(args.b, '--b')
    omega_ns = F.FIT_OMEGA_N if args.omega_n is None else [
        w.strip() for w in args.omega_n.split(',') if w.strip()]
    if not omega_ns or any(w not in OMEGA_N_READINGS for w in omega_ns):
        raise UsageError(f'--omega-n {args.omega_n!r}: ' + ' and/or '.join(OMEGA_N_READINGS)
                         + ', separated by commas')
    _output(os.path.join(args.out, 'paper_fit.md'))
    grid = dict(bs=bs, omega_ns=omega_ns)
    with _long_run(args, F.points(k_ijs, zetas, **grid)) as (update, client):
        rows = F.paper_fit(k_ijs, zetas, workers=args.workers, executor=client,
                           progress=update, **grid)
    table = F.table_markdown(rows)
    with open(os.path.join(args.out, 'paper_fit.md'), 'w') as f:
        f.write('Scores (RMS error in reading accuracies; 1 = within the accuracy of the '
                'figures), best first:\n\n' + table + '\n\nEvery stated quantity (in '
                'brackets its error in reading accuracies, capped at 5):\n\n'
                + F.comparison_markdown(rows) + '\n')
    with open(os.path.join(args.out, 'paper_fit.json'), 'w') as f:
        json.dump(rows, f, indent=1)
    print(table)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``calibrate``: fit gear parameters to a recording; write the fitted parameter file."""
    from gear_dynamics.offline import calibrate as cal
    from gear_dynamics.offline import params_file
    from gear_dynamics.study.sweep import default_workers
    keys = cal.fit_keys(args.fit)
    if not (math.isfinite(args.skip) and args.skip >= 0):
        raise UsageError(f'--skip {args.skip:g}: seconds, >= 0')
    for name in ('population', 'generations'):
        if not 1 <= getattr(args, name) <= 1000:
            raise UsageError(f'--{name} {getattr(args, name)}: from 1 to 1000')
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise UsageError(f'--workers {workers}: at least 1')
    _output(args.out)
    rec = _read(args.file)
    meas = cal.measurement(rec, args.signal)
    problem = cal.problem_from(rec, meas, keys, skip=args.skip)
    if args.params_file:
        try:
            start = params_file.gear_set(params_file.load(args.params_file))
        except ValueError as e:
            raise UsageError(str(e)) from None
        problem = dataclasses.replace(problem, base=start)
    quiet = args.json
    t = time.perf_counter()
    client = _executor(args)
    try:
        result = cal.calibrate(problem, population=args.population,
                               generations=args.generations, workers=workers, seed=args.seed,
                               executor=client,
                               progress=None if quiet else lambda line: print(f'  {line}'))
    finally:
        if client is not None:
            client.close()
    wall = time.perf_counter() - t
    lines = [f'gear_dynamics calibrate: {args.file}, signal {meas.name}, '
             f'{problem.t_ns.size} samples; rms residual {result.rms_residual:.4g} m of a '
             f'{result.rms_signal:.4g} m signal']
    for p in result.parameters:
        unit = PHYSICAL_SPEC[p.key.removeprefix('gear.').split('[')[0]].unit
        lines.append(f'{p.key} = {p.value:.8g} +- {p.std_error:.3g} {unit} '
                     f'({100 * p.rel_std_error:.3g} %), from {p.start:.6g}' if p.identified
                     else f'{p.key}: NOT DETERMINED by this data')
    lines += result.warnings
    params_file.dump(result.phys, args.out, lines)
    if quiet:
        print(json.dumps({**result.to_dict(), 'out': args.out, 'seconds': wall}))
        return 0
    for line in lines[1:]:
        print(('  warning: ' if line in result.warnings else '  ') + line)
    print(f'{args.out}: written ({wall:.1f} s, {result.evaluations} model runs on {workers} '
          f"worker{'s' if workers > 1 else ''}); run it: sim_node --ros-args --params-file "
          f'{args.out}')
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """``compare``: order cuts and A of two recordings over the speeds both cover."""
    from gear_dynamics import offline
    if not 1 <= args.bins <= 10000:
        raise UsageError(f'--bins {args.bins}: a number of speed bins from 1 to 10000')
    _output(args.plot, 'plot')
    cuts = []
    for path in (args.file, args.other):
        result = offline.analyze(_read(path))
        if not result['orders']['speed_rad_s']:
            raise UsageError(f'{path}: no order cuts (no full-rate samples with joint_states '
                             'over whole mesh periods)')
        cuts.append(result['orders'])
    result = offline.compare_orders(*cuts, bins=args.bins)
    if result['overlap_rad_s'] is None:
        ranges = ', '.join(f"{min(c['speed_rad_s']):.4g}-{max(c['speed_rad_s']):.4g}"
                           for c in cuts)
        raise UsageError(f'the recordings cover no common speeds ({ranges} rad/s)')
    if args.plot:
        offline.plot_comparison(result, (os.path.basename(os.path.normpath(args.file)),
                                         os.path.basename(os.path.normpath(args.other))),
                                args.plot, args.unit)
    if args.json:
        print(json.dumps(result))
        return 0
    lo, hi = result['overlap_rad_s']
    print(f'common speeds {lo:.4g}-{hi:.4g} rad/s ({lo / RPM:.0f}-'
          f'{hi / RPM:.0f} rpm), {args.bins} bins; B against A:')
    for k, e in result['orders'].items():
        if not e['bins']:
            print(f"  {'A' if k == 'A' else 'order ' + k:<8} nothing to compare")
            continue
        print(f"  {'A' if k == 'A' else 'order ' + k:<8} rms {e['rms_db']:.2f} dB, max "
              f"{e['max_abs_db']:.2f} dB over {e['bins']} bins; peak at "
              f"{e['peak_a_rad_s']:.4g} / {e['peak_b_rad_s']:.4g} rad/s, "
              f"{e['peak_a_m'] * 1e6:.3g} / {e['peak_b_m'] * 1e6:.3g} um")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``export``: one CSV (and Parquet) per topic."""
    from gear_dynamics import offline
    for path in offline.export(_read(args.file), args.out, note=lambda line: print(
            f'gear-dynamics: note: {line}', file=sys.stderr)):
        print(path)
    return 0


def cmd_resimulate(args: argparse.Namespace) -> int:
    """``resimulate``: the recorded run again; the largest deviation from what was recorded."""
    from gear_dynamics import offline
    result = offline.resimulate(_read(args.file, {'dte_samples', 'events'}))
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{result['samples_compared']} samples, {result['commands_replayed']} commands: "
              f"max |DTE deviation| = {result['max_abs_dte_deviation_m']:.3g} m, "
              f"max |force deviation| = {result['max_abs_force_deviation_n']:.3g} N")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """``replay``: republish through rclpy with the original timing."""
    from gear_dynamics import bag
    bag.read(args.file, set())     # a clear error for a file that cannot be read at all
    try:
        from gear_dynamics.ros import replay
    except ImportError as e:
        raise UsageError(f'replay needs rclpy: {e}') from None
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise UsageError(f'--rate {args.rate:g}: a speed factor > 0')
    topics = [t.strip() for t in args.topics.split(',') if t.strip()] if args.topics else None
    for name in ('delay', 'wait'):
        value = getattr(args, name)
        if not (math.isfinite(value) and 0 <= value <= 3600):
            raise UsageError(f'--{name} {value:g}: seconds from 0 to 3600')
    stats = replay.run(args.file, rate=args.rate, loop=args.loop, delay=args.delay,
                       topics=topics, clock=args.clock, wait=args.wait)
    print(f'{stats.matched} of {stats.publishers} topics matched by a subscriber after '
          f'{stats.waited_s:.2f} s')
    print(f'{stats.sent} messages republished, {stats.recorded_s:.3f} s of recording in '
          f'{stats.wall_s:.3f} s: rate {stats.achieved_rate:.4g} (asked {args.rate:g})'
          + (' (interrupted)' if stats.interrupted else ''))
    if stats.sent > 1 and not stats.held:
        print(f'gear-dynamics: warning: could not hold --rate {args.rate:g}: achieved '
              f'{stats.achieved_rate:.4g}; select fewer topics with --topics', file=sys.stderr)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``reproduce``: the paper's figures as PNG + CSV + JSON, and the comparison table."""
    from gear_dynamics.study import reproduce as R
    numbers = sorted(R.FIGURES) if args.figure == 'all' else [int(args.figure)]
    settings = RunSettings(args.transient_periods, args.periods)
    with _long_run(args, R.points(numbers, args.sensitivity)) as (update, client):
        results = [R.run_figure(n, args.out, settings, workers=args.workers, executor=client,
                                progress=update, fitted=args.fitted) for n in numbers]
        if args.orbits:
            for n in numbers:
                if R.FIGURES[n].kind == 'sweep':
                    R.orbit_figure(n, args.out, settings, workers=args.workers,
                                   executor=client)
        if args.sensitivity:
            with open(os.path.join(args.out, 'sensitivity.md'), 'w') as f:
                f.write(R.sensitivity(settings=settings, workers=args.workers,
                                      executor=client, progress=update) + '\n')
    with open(os.path.join(args.out, 'statements.json'), 'w') as f:
        json.dump(R.nan_to_none(results), f, indent=1)
    table = R.comparison_table(results)
    with open(os.path.join(args.out, 'comparison.md'), 'w') as f:
        f.write(table + '\n')
    print(table)
    return 0


def cmd_map(args: argparse.Namespace) -> int:
    """``map``: regime over a stiffness key x omega_h."""
    from gear_dynamics.study import reproduce as R
    values, omegas = parse_range(args.values, 'values'), parse_range(args.omega_h)
    with_overrides(preset(args.preset), {args.key: float(values[0])})   # a clear error early
    _output(args.out)
    _output(args.plot, 'plot')
    with _long_run(args, values.size * omegas.size) as (update, client):
        m = R.regime_map(args.preset, args.key, values, omegas,
                         RunSettings(args.transient_periods, args.periods),
                         workers=args.workers, executor=client, progress=update)
    if args.out:
        np.savez(args.out, **m)
    if args.plot:
        R.plot_map(m, args.key, args.plot, f'{args.preset}: regime over {args.key} x omega_h')
    counts = {r.label: int((m['regime'] == int(r)).sum()) for r in Regime}
    print(json.dumps({'points': int(m['regime'].size), 'regimes': counts}))
    return 0


def cmd_periodic(args: argparse.Namespace) -> int:
    """``periodic``: one periodic orbit, its multipliers and stability."""
    from gear_dynamics.study.periodic import initial_state, shoot
    params = _params(args)
    y0 = None
    if args.from_sweep:
        y0 = initial_state(params, args.omega_h, transient_periods=args.transient_periods,
                           from_sweep=args.from_sweep)
        if args.period_n is None:
            args.period_n = 1
    orbit = shoot(params, args.omega_h, y0, period_n=args.period_n,
                  steps_per_period=args.steps_per_period, max_iter=args.max_iter,
                  transient_periods=args.transient_periods)
    if args.json:
        print(json.dumps(orbit.to_dict()))
    else:
        mu = np.abs(orbit.multipliers).max()
        print(f'omega_h = {orbit.omega_h:g}: period-{orbit.period_n} orbit, A = {orbit.A:.6g}, '
              f'regime = {orbit.regime.label}, lambda in [{orbit.lambda_min:.6g}, '
              f'{orbit.lambda_max:.6g}], {"stable" if orbit.stable else "unstable"} '
              f'(max |multiplier| {mu:.6g}), {orbit.iterations} Newton iterations, '
              f'residual {orbit.residual:.2e}')
    return 0


def cmd_continue(args: argparse.Namespace) -> int:
    """``continue``: pseudo-arclength continuation of a branch of periodic orbits."""
    from gear_dynamics.study.periodic import branch_family
    params = _params(args)
    _output(args.out)
    _output(args.plot, 'plot')
    if args.param:
        if not args.values:
            raise UsageError('--param needs --values START:STOP')
        start, stop = _pair(args.values, '--values')
        omega = _float(args.omega_h, '--omega-h')
        key = args.param
    else:
        start, stop = _pair(args.omega_h, '--omega-h')
        omega, key = None, 'omega_h'
    branches = branch_family(
        params, start, stop, key=key, omega_h=omega, period_n=args.period_n,
        steps_per_period=args.steps_per_period, ds_max=args.ds_max, switch=args.switch,
        warn=lambda line: print(f'gear-dynamics: warning: {line}', file=sys.stderr))
    rows = [{'branch': i, **r} for i, br in enumerate(branches) for r in br.rows()]
    if args.out:
        _write_rows(args.out, rows)
    if args.plot:
        from gear_dynamics.study.plots import save_branches
        points = []
        if args.overlay_sweep and key == 'omega_h':
            lo, hi = sorted((start, stop))
            points = sweep(params, np.arange(lo, hi + 1e-12, args.overlay_sweep),
                           direction='both', settings=RunSettings(args.transient_periods, 100))
        save_branches(args.plot, branches, points,
                      f'{args.preset} {" ".join(args.overrides)}'.strip())
    if args.json:
        print(json.dumps({'branches': [
            {'key': br.key, 'period_n': br.points[0].period_n, 'stopped': br.stopped,
             'points': [_finite(r) for r in br.rows()],
             'bifurcations': [_finite(b.to_dict()) for b in br.bifurcations]}
            for br in branches]}))
    else:
        for i, br in enumerate(branches):
            n_stable = sum(p.stable for p in br.points)
            print(f'branch {i}: period-{br.points[0].period_n}, {len(br.points)} points '
                  f'({n_stable} stable), {br.stopped}')
            for b in br.bifurcations:
                print(f'  {b.kind:<16} {key} = {b.value:.6g} {b.detail}')
    return 0


def cmd_basins(args: argparse.Namespace) -> int:
    """``basins``: which initial states end on which attractor."""
    from gear_dynamics.study.basins import basins
    params = _params(args)
    _output(args.plot, 'plot')
    try:
        n, m = (int(v) for v in args.grid.lower().split('x'))
        coords = tuple(c.strip() for c in args.coords.split(','))
        ranges = tuple(_pair(r, '--range') for r in args.range.split(','))
    except ValueError:
        raise UsageError(f'--grid {args.grid!r} / --coords {args.coords!r} / --range '
                         f'{args.range!r}: expected NxM, A,B and A0:A1,B0:B1') from None
    if len(coords) != 2 or len(ranges) != 2:
        raise UsageError('--coords and --range take two entries each')
    with _long_run(args, n * m) as (update, client):
        result = basins(params, args.omega_h, coordinates=coords, ranges=ranges, grid=(n, m),
                        transient_periods=args.transient_periods, workers=args.workers,
                        executor=client, progress=update)
    if args.plot:
        from gear_dynamics.study.plots import save_basins
        save_basins(args.plot, result)
    if args.json:
        print(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v)
                          for k, v in result.items()}))
    else:
        for a in result['attractors']:
            print(f"period-{a['period']} {a['regime']:<6} A = {a['A']:.5g}: "
                  f"{100 * a['fraction']:.1f} % of initial states")
        if result['not_periodic_fraction']:
            print(f"not periodic: {100 * result['not_periodic_fraction']:.1f} %")
        print('regimes: ' + ', '.join(f'{k} {100 * v:.1f} %'
                                      for k, v in result['regime_fractions'].items()))
    return 0


def cmd_runup(args: argparse.Namespace) -> int:
    """``runup``: the physical gear set through a speed profile, recorded as a bag."""
    from gear_dynamics.offline import params_file
    from gear_dynamics.offline.runup import RATE_MAX, run_up, RunupProfile, SPEED_MAX
    values = {}
    if args.params_file:
        try:
            values = params_file.load(args.params_file)
        except ValueError as e:
            raise UsageError(str(e)) from None
    phys = params_file.gear_set(values)
    scale = RPM if args.unit == 'rpm' else 1.0
    torque = params_file.operating_torque(values) if args.torque is None else args.torque
    # Speeds are checked in the unit they were typed in, so the answer reads in it too.
    for option, value, hi in (('--from', args.speed_from, SPEED_MAX),
                              ('--to', args.speed_to, SPEED_MAX), ('--rate', args.rate, RATE_MAX)):
        rate = option == '--rate'
        unit = args.unit + ('/s' if rate else '')
        if not (math.isfinite(value) and 0.0 < value <= hi / scale):
            raise UsageError(f"{option} {value:g} {unit}: a speed{' change' if rate else ''} "
                             f'> 0 and <= {hi / scale:.6g} {unit}')
    profile = RunupProfile(args.speed_from * scale, args.speed_to * scale, args.rate * scale,
                           torque_start=torque, torque_end=args.torque_to, dwell=args.dwell)
    _output(os.path.join(args.out, 'x'))       # the folder is made, and writable, up front
    bar, update = _progress(int(math.ceil(profile.duration * 100)), not args.no_progress)
    t = time.perf_counter()
    try:
        path = run_up(phys, profile, args.out,
                      progress=None if update is None else lambda s: update(round(s * 100)))
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t
    hz = phys.scaling.mesh_hz
    print(f'{path}: {profile.duration:.3g} s of physical time in {wall:.3g} s '
          f'({profile.duration / wall:.1f}x real time); pinion {profile.speed_start:.6g} -> '
          f'{profile.speed_end:.6g} rad/s, mesh {hz(profile.speed_start):.5g} -> '
          f'{hz(profile.speed_end):.5g} Hz')
    return 0


def _write_rows(path: str, rows: list[dict[str, Any]]) -> None:
    """Rows of equal keys as CSV (the header from the first)."""
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _float(text: str, option: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f'{option} {text!r}: expected a number') from None


def _pair(text: str, option: str) -> tuple[float, float]:
    parts = text.split(':')
    if len(parts) != 2:
        raise UsageError(f'{option} {text!r}: expected START:STOP')
    return _float(parts[0], option), _float(parts[1], option)


COMMANDS = {'simulate': cmd_simulate, 'sweep': cmd_sweep, 'bifurcation': cmd_bifurcation,
            'analyze': cmd_analyze, 'calibrate': cmd_calibrate, 'compare': cmd_compare,
            'paper-fit': cmd_paper_fit,
            'export': cmd_export,
            'resimulate': cmd_resimulate,
            'replay': cmd_replay, 'reproduce': cmd_reproduce, 'map': cmd_map,
            'periodic': cmd_periodic, 'continue': cmd_continue, 'basins': cmd_basins,
            'runup': cmd_runup, 'command': cmd_command, 'monitor': cmd_monitor}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gear-dynamics``; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except (UsageError, ParameterError, RecordingError, NoConvergence, TimeoutError) as e:
        # Bad input from the user (2), or an unreadable recording, an orbit Newton did not
        # find or a node that did not answer (1): one line, no traceback.
        print(f'gear-dynamics: error: {e}', file=sys.stderr)
        return 2 if isinstance(e, (UsageError, ParameterError)) else 1
    except BrokenPipeError:  # stdout closed early (| head): not an error of ours
        # Point stdout at devnull so that the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:
        print(f'gear-dynamics: error: {e.strerror or e}: {e.filename or ""}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('gear-dynamics: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
