"""Model studies on the dimensionless set.

One steady state, sweeps and bifurcation diagrams, periodic orbits and their continuation,
basins, regime maps, the paper's figures and the paper fit.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys

import numpy as np

from gear_dynamics.cli.common import (
    Commands,
    finite,
    long_run,
    model_args,
    output_path,
    params_args,
    params_from,
    parse_float,
    parse_pair,
    scheduler_arg,
    settings_from,
    sweep_args,
    UsageError,
    write_rows,
    wrote,
)
from gear_dynamics.model.engine import simulate
from gear_dynamics.model.gear_pair import STATE_NAMES
from gear_dynamics.model.params import with_overrides
from gear_dynamics.model.presets import OMEGA_N_READINGS, preset, PRESETS
from gear_dynamics.model.steady_state import Regime
from gear_dynamics.study.periodic import SHOOTING_STEPS
from gear_dynamics.study.sweep import parse_range, RunSettings, sweep, SweepPoint


def register(sub: argparse._SubParsersAction) -> Commands:
    """Add this group's subcommands to ``sub``; returns name -> the function that runs it."""
    sim = sub.add_parser('simulate', help='one steady state')
    model_args(sim)
    sim.add_argument('--omega-h', type=float, required=True, metavar='W',
                     help='dimensionless mesh frequency')
    sim.add_argument('--out', metavar='TRACE.csv', help='write the window as CSV')
    sw = sub.add_parser('sweep', help='A and regime against omega_h (Figures 2, 3)')
    sweep_args(sw)
    bif = sub.add_parser('bifurcation', help='Poincare samples against omega_h (Figure 4)')
    sweep_args(bif)
    bif.add_argument('--lyapunov', action='store_true',
                     help='estimate the largest Lyapunov exponent per point (marks chaos)')
    rep = sub.add_parser('reproduce', help="the paper's Figures 2-7, data and comparison")
    rep.add_argument('--figure', default='all', choices=['2', '3', '4', '5', '6', '7', 'all'])
    rep.add_argument('--out', default='figures', metavar='DIR',
                     help='where the figures go (default figures; the repository keeps its own '
                     'in docs/figures)')
    rep.add_argument('--transient-periods', type=int, default=300, metavar='N',
                     help='mesh periods run before each sweep point is recorded (default 300)')
    rep.add_argument('--periods', type=int, default=100, metavar='M',
                     help='mesh periods recorded per sweep point (default 100)')
    rep.add_argument('--workers', type=int, default=None,
                     help='processes (default: all cores)')
    rep.add_argument('--no-progress', action='store_true', help='no progress bar')
    rep.add_argument('--fitted', action='store_true',
                     help="with the paper fit's presets (paper-light-fit, paper-heavy-fit)")
    rep.add_argument('--sensitivity', action='store_true',
                     help='also run every sweep panel over k_ij x zeta_h (sensitivity.md)')
    rep.add_argument('--orbits', action='store_true',
                     help='also draw the continued periodic orbits with their stability over '
                     'the sweeps of each sweep figure (orbits_figure<n>.png)')
    scheduler_arg(rep)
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
    scheduler_arg(mp)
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
    scheduler_arg(ba)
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
    scheduler_arg(pf)
    return {'simulate': cmd_simulate, 'sweep': cmd_sweep, 'bifurcation': cmd_bifurcation,
            'reproduce': cmd_reproduce, 'map': cmd_map, 'periodic': cmd_periodic,
            'continue': cmd_continue, 'basins': cmd_basins, 'paper-fit': cmd_paper_fit}


def _orbit_args(p: argparse.ArgumentParser) -> None:
    params_args(p)
    p.add_argument('--transient-periods', type=int, default=300, metavar='N',
                   help='brute-force mesh periods before the first Newton step (default 300)')
    p.add_argument('--steps-per-period', type=int, default=SHOOTING_STEPS, metavar='N',
                   help=f'fixed steps per mesh period of the shooting (default {SHOOTING_STEPS})')
    p.add_argument('--json', action='store_true', help='print the result as JSON on stdout')


def cmd_simulate(args: argparse.Namespace) -> int:
    """``simulate``: one steady state from the default initial condition."""
    params = params_from(args)
    output_path(args.out)
    r = simulate(params, args.omega_h, transient_periods=args.transient_periods,
                 periods=args.periods, method=args.method, steps_per_period=args.steps_per_period,
                 record=bool(args.out))
    if args.out:
        with open(args.out, 'w', newline='') as f:
            w = csv.writer(f)
            w.writerow(('tau',) + STATE_NAMES)
            w.writerows(r.trace.tolist())
    s = r.summary
    if args.out:
        print(f'{args.out}: written ({len(r.trace)} rows of tau and the state)',
              file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(finite({**s.to_dict(), 'method': args.method})))
    else:
        print(f'omega_h = {s.omega_h:g}: A = {s.A:.6g}, regime = {s.regime.label}, '
              f'lambda in [{s.lambda_min:.6g}, {s.lambda_max:.6g}], period-{s.period or "?"}')
    return 0


def _run_sweep(args: argparse.Namespace) -> list[SweepPoint]:
    params = params_from(args)
    output_path(args.out)
    output_path(args.plot, 'plot')
    omegas = parse_range(args.omega_h)
    n = len(omegas) * (2 if args.direction == 'both' else 1)
    with long_run(args, n) as (update, client):
        return sweep(params, omegas, direction=args.direction,
                     continuation=not args.independent, settings=settings_from(args),
                     workers=args.workers, executor=client, progress=update)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: A, regime and lambda extremes per mesh frequency."""
    points = _run_sweep(args)
    rows = [p.row() for p in points]
    if args.out:
        write_rows(args.out, rows)
    if args.plot:
        from gear_dynamics.study.plots import draw_sweep, save
        save(draw_sweep, points, args.plot, f'{args.preset} {" ".join(args.overrides)}')
    if args.json:
        print(json.dumps({'points': [finite(r) for r in rows]}))
    elif args.out or args.plot:
        wrote(args, f'{len(rows)} points')
    else:
        print(f"{'omega_h':>7} {'dir':>4} {'A':>10} regime")
        for r in rows:
            print(f"{r['omega_h']:7.4f} {r['direction']:>4} {r['A']:10.5g} {r['regime']}")
    return 0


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
            {**finite(p.row()), 'poincare': [float(v) for v in p.state.poincare]}
            for p in points]}))
    elif args.out or args.plot:
        wrote(args, f'{sum(len(p.state.poincare) for p in points)} Poincare samples of '
               f'{len(points)} points')
    else:
        print(f"{'omega_h':>7} {'dir':>4} {'period':>8}  last Poincare samples of lambda")
        for p in points:
            period = f'period-{p.state.period or "?"}'
            print(f'{p.state.omega_h:7.4f} {p.direction:>4} {period:>8}  '
                  f'{np.round(p.state.poincare[-4:], 4).tolist()}')
    return 0


def cmd_paper_fit(args: argparse.Namespace) -> int:
    """``paper-fit``: the (k_ij, zeta_h) grid scored against the paper's statements."""
    from gear_dynamics.study import paper_fit as F

    def floats(text: str, option: str) -> list[float]:
        values = [parse_float(v, option) for v in text.split(',') if v.strip()]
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
    output_path(os.path.join(args.out, 'paper_fit.md'))
    grid = dict(bs=bs, omega_ns=omega_ns)
    with long_run(args, F.points(k_ijs, zetas, **grid)) as (update, client):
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


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``reproduce``: the paper's figures as PNG + CSV + JSON, and the comparison table."""
    from gear_dynamics.study import reproduce as R
    numbers = sorted(R.FIGURES) if args.figure == 'all' else [int(args.figure)]
    settings = RunSettings(args.transient_periods, args.periods)
    with long_run(args, R.points(numbers, args.sensitivity)) as (update, client):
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
    output_path(args.out)
    output_path(args.plot, 'plot')
    with long_run(args, values.size * omegas.size) as (update, client):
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
    params = params_from(args)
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
    params = params_from(args)
    output_path(args.out)
    output_path(args.plot, 'plot')
    if args.param:
        if not args.values:
            raise UsageError('--param needs --values START:STOP')
        start, stop = parse_pair(args.values, '--values')
        omega = parse_float(args.omega_h, '--omega-h')
        key = args.param
    else:
        start, stop = parse_pair(args.omega_h, '--omega-h')
        omega, key = None, 'omega_h'
    branches = branch_family(
        params, start, stop, key=key, omega_h=omega, period_n=args.period_n,
        steps_per_period=args.steps_per_period, ds_max=args.ds_max, switch=args.switch,
        warn=lambda line: print(f'gear-dynamics: warning: {line}', file=sys.stderr))
    rows = [{'branch': i, **r} for i, br in enumerate(branches) for r in br.rows()]
    if args.out:
        write_rows(args.out, rows)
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
             'points': [finite(r) for r in br.rows()],
             'bifurcations': [finite(b.to_dict()) for b in br.bifurcations]}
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
    params = params_from(args)
    output_path(args.plot, 'plot')
    try:
        n, m = (int(v) for v in args.grid.lower().split('x'))
        coords = tuple(c.strip() for c in args.coords.split(','))
        ranges = tuple(parse_pair(r, '--range') for r in args.range.split(','))
    except ValueError:
        raise UsageError(f'--grid {args.grid!r} / --coords {args.coords!r} / --range '
                         f'{args.range!r}: expected NxM, A,B and A0:A1,B0:B1') from None
    if len(coords) != 2 or len(ranges) != 2:
        raise UsageError('--coords and --range take two entries each')
    with long_run(args, n * m) as (update, client):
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
