"""The rig's view of the twin.

A virtual run-up, two recordings' order cuts compared, the twin calibrated to a recording,
and a running sim_node commanded and watched (rclpy only, no ros2 command line).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from typing import Any

from gear_dynamics.cli.common import (
    Commands,
    executor,
    gear_set_of,
    long_run,
    output_path,
    params_file_args,
    params_values,
    progress_bar,
    read_recording,
    scheduler_arg,
    unit_arg,
    UsageError,
)
from gear_dynamics.model.geometry import RPM, SPEED_UNITS
from gear_dynamics.realtime.config import TICK_RATE
from gear_dynamics.settings import params_file
from gear_dynamics.settings.params_file import GEAR_PREFIX


def _recording_args(p: argparse.ArgumentParser) -> None:
    """``--out`` and ``--per-sample`` of a command that records a bag as the node does."""
    p.add_argument('--out', default='recordings', metavar='DIR',
                   help='where the bag directory goes (default recordings)')
    p.add_argument('--per-sample', action='store_true',
                   help='also every sample as its own dte_full message (record.per_sample)')


def _remap_arg(p: argparse.ArgumentParser) -> None:
    """``-r FROM:=TO``: the node's measured-input topics mapped onto a rig bag's."""
    p.add_argument('-r', '--remap', dest='remaps', action='append', default=[],
                   metavar='FROM:=TO', help='the ROS way: -r speed_measured:=/drive/joint_states '
                   '-r torque_measured:=/flange/wrench')


def _remaps(args: argparse.Namespace) -> dict[str, str]:
    """``-r`` as {node topic: bag topic}; one line for a malformed one."""
    remaps = {}
    for item in args.remaps:
        src, sep, dst = item.partition(':=')
        if not sep or not src.strip() or not dst.strip():
            raise UsageError(f'-r {item!r}: expected FROM:=TO, e.g. speed_measured:=/drive/js')
        remaps[src.strip()] = dst.strip()
    return remaps


def register(sub: argparse._SubParsersAction) -> Commands:
    """Add this group's subcommands to ``sub``; returns name -> the function that runs it."""
    ru = sub.add_parser('runup', help='a run-up or coast-down of the physical gear set on the '
                        'real-time core, recorded like a rig recording')
    params_file_args(ru, "the node's parameter file (gear.*, operating_point.torque, rates.*, "
                 'accelerometers.*, tachometer.*)')
    ru.add_argument('--from', dest='speed_from', type=float, required=True, metavar='SPEED',
                    help='pinion speed at the start (in --unit)')
    ru.add_argument('--to', dest='speed_to', type=float, required=True, metavar='SPEED',
                    help='pinion speed at the end (in --unit)')
    ru.add_argument('--rate', type=float, required=True, metavar='RATE',
                    help='speed change per second (in --unit per s)')
    ru.add_argument('--unit', choices=sorted(SPEED_UNITS), default='rpm',
                    help='unit of the speeds (default rpm)')
    ru.add_argument('--torque', type=float, default=None, metavar='N*m',
                    help='mean pinion torque at the start (default: the parameter file, 96.25)')
    ru.add_argument('--torque-to', type=float, default=None, metavar='N*m',
                    help='torque at the end of the ramp (default: constant)')
    ru.add_argument('--dwell', type=float, default=0.5, metavar='S',
                    help='seconds at the start and the end speed (default 0.5)')
    _recording_args(ru)
    ru.add_argument('--no-progress', action='store_true')
    ca = sub.add_parser('calibrate', help='fit gear parameters to a recording, with standard '
                        "errors; writes a parameter file sim_node runs. A rig's own bag: "
                        '--params-file and -r as for twin')
    ca.add_argument('file', metavar='RECORDING', help='a bag directory or MCAP file: the '
                    "node's, or a rig's own (rosbag2, MCAP or sqlite3)")
    ca.add_argument('--fit', required=True, metavar='KEYS',
                    help='comma-separated gear.* keys, e.g. gear.khm1,gear.ch,gear.e_r[0]; '
                    'with --signal accel:NAME also housing.frequency[k], housing.damping[k], '
                    "housing.gain[k]: mode k of that channel's housing")
    ca.add_argument('--signal', default='dte', metavar='SIGNAL',
                    help="the measured transmission error: 'dte' (the node's own, full rate), "
                    'TOPIC.FIELD, e.g. /rig/te.data (m), or encoders:TOPIC[:PINION,GEAR], a '
                    'JointState of both angles (rad; joints pinion,gear by default), or '
                    'accel:NAME[:TOPIC], the accelerometer channel NAME of accel_samples (or '
                    'of TOPIC, batches in that layout) against the model channel NAME (the '
                    "recording's, or the parameter file's for a rig's bag)")
    params_file_args(ca, "starting values (default: the recording's gear set); for a rig's "
                 'own bag also the inputs the twin follows it with, as for twin')
    _remap_arg(ca)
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
    ca.add_argument('--search', choices=('fallback', 'first'), default='fallback',
                    help='when the global stage runs: first where it is cheap against the least '
                    'squares, else only where their residual from the start is not the noise '
                    "(over 5 %% of the signal's rms, or not white) (fallback, the default); "
                    'or always, first')
    ca.add_argument('--jacobian', choices=('exact', 'differences'), default='exact',
                    help="time domain's Jacobians: the model's forward sensitivities where it "
                    'has them (default), or finite differences throughout')
    ca.add_argument('--json', action='store_true', help='print the result as JSON')
    scheduler_arg(ca)
    co = sub.add_parser('compare', help='order cuts of two recordings side by side (e.g. the '
                        'twin beside the rig against an offline run-up)')
    co.add_argument('file', metavar='A.mcap', help='the reference recording')
    co.add_argument('other', metavar='B.mcap', help='the recording compared with it')
    co.add_argument('--signal', default='dte', metavar='SIGNAL',
                    help="'dte' (default: the node's DTE of both), or encoders:TOPIC[:PINION,"
                    "GEAR]: the TE two encoders measure, from a bag that recorded them (a rig's"
                    " own), or replayed from a twin's bag that did not")
    params_file_args(co, 'the gear set of a bag that has none (a rig bag; default: the other '
                 "bag's)")
    co.add_argument('--angle', metavar='tach:TOPIC:N[:SHAFT]',
                    help="with --signal accel:[NAME:]TOPIC.FIELD: the condition indicators of "
                    "the rig's accelerometer in A on its own angle beside the twin's in B (its "
                    "channel NAME, else its DTE): B the twin of A's measured inputs")
    co.add_argument('--speed-band', type=float, default=None, metavar='FRACTION',
                    help='with --angle: the speed band averaged (default 0.05)')
    co.add_argument('--bins', type=int, default=40, help='speed bins (default 40)')
    co.add_argument('--json', action='store_true', help='print the result as JSON')
    co.add_argument('--plot', metavar='OUT.png', help='order cuts and A of both')
    unit_arg(co)
    tw = sub.add_parser('twin', help="the twin driven by a rig bag's measured speed and torque "
                        'as sim_node would follow them, recorded as the node records')
    tw.add_argument('file', metavar='RIG_BAG', help='a rosbag2 bag (MCAP or sqlite3) or file')
    params_file_args(tw, "the node's parameter file: gear set, inputs.speed_source / "
                 'torque_source, inputs.delay, the speed filter, operating_point', required=True)
    _remap_arg(tw)
    _recording_args(tw)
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
    ds = sub.add_parser('dataset', help='labelled twin data over faults and operating points: '
                        'one NPZ per case and an index table, on the local cores or Dask')
    params_file_args(ds, "the node's parameter file (gear.*, rates.*, accelerometers.*): the pair "
                 'the faults are put on')
    ds.add_argument('--out', required=True, metavar='DIR', help='where the dataset goes')
    ds.add_argument('--faults', default='healthy,crack,spall', metavar='LIST',
                    help='fault types: healthy, crack, spall, pitch, runout (default '
                    'healthy,crack,spall)')
    ds.add_argument('--members', default='pinion,gear', metavar='LIST',
                    help='members a fault goes on (default pinion,gear)')
    ds.add_argument('--teeth', default='7', metavar='LIST',
                    help="teeth a crack or spall goes on, 1..Z, or 'all' (default 7)")
    for fault, unit, default in (('crack', 'stiffness loss, fraction', '0.15,0.3'),
                                 ('spall', 'spall depth, m', '2e-6,5e-6'),
                                 ('pitch', 'RMS of random pitch errors, m', '1e-6'),
                                 ('runout', 'runout amplitude, m', '2e-6')):
        ds.add_argument(f'--{fault}', default=default, metavar='LIST',
                        help=f'severities of a {fault} ({unit}; default {default})')
    ds.add_argument('--flanks', default='drive', metavar='LIST',
                    help='flanks a crack or spall goes on: drive, coast, both (default drive)')
    ds.add_argument('--speeds', default='3375', metavar='LIST',
                    help='pinion speeds (in --unit; default 3375)')
    ds.add_argument('--unit', choices=tuple(SPEED_UNITS), default='rpm',
                    help='unit of --speeds (default rpm)')
    ds.add_argument('--torques', default=None, metavar='LIST',
                    help='mean pinion torques, N*m (default: the parameter file, 96.25)')
    ds.add_argument('--noise', default='0', metavar='LIST',
                    help='RMS of white noise on the DTE, m (default 0)')
    ds.add_argument('--random', type=int, default=None, metavar='N',
                    help='N random draws instead of the grid (speed and torque uniform between '
                    'the smallest and largest given, a severity between its extremes)')
    ds.add_argument('--seed', type=int, default=0, help='the seed of the draws and the noise')
    ds.add_argument('--settle', type=float, default=1.0, metavar='S',
                    help='seconds run to the steady state before recording (default 1)')
    ds.add_argument('--seconds', type=float, default=1.0, metavar='S',
                    help='seconds recorded per case (default 1)')
    ds.add_argument('--workers', type=int, default=None, help='local processes (default: all '
                    'cores)')
    scheduler_arg(ds)
    ds.add_argument('--json', action='store_true', help='the summary as JSON')
    ds.add_argument('--no-progress', action='store_true')
    return {'runup': cmd_runup, 'calibrate': cmd_calibrate, 'compare': cmd_compare,
            'twin': cmd_twin, 'command': cmd_command, 'monitor': cmd_monitor,
            'dataset': cmd_dataset}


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


def _replan(bar: Any, seconds: float) -> None:
    """A progress bar's new total of model time (calibrate added its global stage)."""
    bar.total = max(1, int(seconds * 1000))
    bar.refresh()


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``calibrate``: fit gear parameters to a recording; write the fitted parameter file."""
    from gear_dynamics.offline import calibrate as cal
    from gear_dynamics.offline.measurement import measurement
    from gear_dynamics.offline.twin import node_run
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
    output_path(args.out)
    # The per-sample messages hold dte_samples' samples once more: read unless the signal
    # names them.
    remaps = _remaps(args)
    rec = read_recording(args.file, exclude=set() if 'dte_full' in args.signal else {'dte_full'})
    values = params_values(args)
    if remaps or not node_run(rec):
        # A rig's own bag: the twin follows its measured inputs as sim_node with the
        # parameter file would, and starts the fit from the file's gear set.
        if not args.params_file:
            raise UsageError(f"{args.file}: a rig's own bag (no sim_node run in it): give "
                             "--params-file (the node's: gear set, inputs.*) and -r "
                             'speed_measured:=TOPIC / -r torque_measured:=TOPIC')
        gear = gear_set_of(values)
        meas = measurement(rec, args.signal, gear)
        problem = cal.rig_problem(rec, values, meas, keys, remaps=remaps, skip=args.skip)
    else:
        meas = measurement(rec, args.signal)
        problem = cal.problem_from(rec, meas, keys, skip=args.skip)
        if args.params_file:
            problem = dataclasses.replace(problem, base=gear_set_of(values))
            if problem.sensor is not None:        # the file's channel is the start too
                problem = dataclasses.replace(problem, sensor=cal.model_channel(
                    params_file.accelerometer_channels(values)[0], meas.quantity,
                    'the parameter file'))
    quiet = args.json
    t = time.perf_counter()
    client = executor(args)
    # A bar over the model time the fit plans (a terminal only): its rate gives the time left.
    planned = cal.planned_seconds(problem, args.population, args.generations,
                                  search=args.search)
    bar, update = progress_bar(max(1, int(planned * 1000)), not quiet,
                               bar_format='{l_bar}{bar}| {elapsed} elapsed, ~{remaining} left')
    say = None if quiet else (bar.write if bar is not None else print)
    try:
        result = cal.calibrate(
            problem, population=args.population, generations=args.generations,
            workers=workers, seed=args.seed, executor=client, jacobian=args.jacobian,
            search=args.search, replan=None if bar is None else lambda s: _replan(bar, s),
            progress=None if say is None else lambda line: say(f'  {line}'),
            model_time=None if update is None else lambda s: update(int(round(s * 1000))))
    finally:
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()
    wall = time.perf_counter() - t
    sig_unit = problem.sensor.unit if problem.sensor is not None else 'm'
    lines = [f'gear_dynamics calibrate: {args.file}, signal {meas.name}, '
             f'{problem.t_ns.size} samples; rms residual {result.rms_residual:.4g} {sig_unit} '
             f'of a {result.rms_signal:.4g} {sig_unit} signal']
    for p in result.parameters:
        unit = cal.key_unit(p.key.removeprefix(GEAR_PREFIX))
        lines.append(f'{p.key} = {p.value:.8g} +- {p.std_error:.3g} {unit} '
                     f'({100 * p.rel_std_error:.3g} %), from {p.start:.6g}' if p.identified
                     else f'{p.key}: NOT DETERMINED by this data')
    lines += result.warnings
    params_file.dump(result.phys, args.out, lines, result.sensor)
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
    from gear_dynamics.offline.analysis import ANALYZED_TOPICS
    if not 1 <= args.bins <= 10000:
        raise UsageError(f'--bins {args.bins}: a number of speed bins from 1 to 10000')
    output_path(args.plot, 'plot')
    if args.angle or args.signal.startswith('accel:'):
        return _compare_condition(args)
    cuts = []
    if args.signal == 'dte':
        for path in (args.file, args.other):
            result = offline.analyze(read_recording(path, ANALYZED_TOPICS))
            orders = result.get('orders') or {}
            if not orders.get('speed_rad_s'):
                raise UsageError(f'{path}: no order cuts of the DTE (no dte_samples with '
                                 'joint_states over whole mesh periods, as the node, runup and '
                                 "twin record); a rig's own bag: --signal encoders:TOPIC "
                                 '--params-file FILE')
            cuts.append(orders)
    else:
        from gear_dynamics.offline.twin import measured_order_cuts, node_run
        recs = [read_recording(path, exclude={'dte_full'}) for path in (args.file, args.other)]
        # A rig bag has no gear set: the parameter file's, or the twin's beside it.
        gear = gear_set_of(params_values(args)) if args.params_file else next(
            (r.gear_set() for r in recs if node_run(r)), None)
        for path, rec in zip((args.file, args.other), recs):
            cut = measured_order_cuts(rec, args.signal, gear)
            if not cut['speed_rad_s']:
                raise UsageError(f'{path}: no order cuts of {args.signal} (too short?)')
            cuts.append(cut)
    result = offline.compare_orders(*cuts, bins=args.bins)
    if result['overlap_rad_s'] is None:
        ranges = ', '.join(f"{min(c['speed_rad_s']):.4g}-{max(c['speed_rad_s']):.4g}"
                           for c in cuts)
        raise UsageError(f'the recordings cover no common speeds ({ranges} rad/s)')
    if args.plot:
        offline.plot_comparison(result, (os.path.basename(os.path.normpath(args.file)),
                                         os.path.basename(os.path.normpath(args.other))),
                                args.plot, args.unit)
        print(f'{args.plot}: written', file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(result))
        return 0
    lo, hi = result['overlap_rad_s']
    print(f'common speeds {lo:.4g}-{hi:.4g} rad/s ({lo / RPM:.0f}-'
          f'{hi / RPM:.0f} rpm), {args.bins} bins; B against A:')
    print('\n'.join(_comparison_line(k, e) for k, e in result['orders'].items()))
    return 0


#: The indicators ``compare --angle`` sets side by side.
COMPARED = ('rms', 'fm0', 'fm4', 'na4', 'm6a', 'ser', 'tsa_peak_tooth')


def _compare_condition(args: argparse.Namespace) -> int:
    """``compare A B --signal accel:... --angle ...``: the rig's indicators beside the twin's."""
    from gear_dynamics import offline
    from gear_dynamics.cli.recordings import rig_section
    from gear_dynamics.offline.analysis import ANALYZED_TOPICS
    from gear_dynamics.realtime.rig_condition import SignalSpec
    if not (args.angle and args.signal.startswith('accel:')):
        raise UsageError("--angle and --signal accel:... go together: the rig's "
                         'accelerometer in A on its own angle, beside the twin in B')
    rig = rig_section(args, args.file, read_recording(args.file, set()))
    twin = offline.analyze(read_recording(args.other, ANALYZED_TOPICS)).get('condition')
    if twin is None:
        raise UsageError(f'{args.other}: no condition section of the twin (a twin bag of '
                         f"{args.file}'s measured inputs: gear-dynamics twin)")
    name = SignalSpec.parse(args.signal).name
    channels = twin.get('accelerometers') or {}
    theirs = channels.get(name) if name else None
    what = f'its channel {name}' if theirs else f"its {twin['signal']} (no channel " + (
        f'{name!r}' if name else 'named: accel:NAME:TOPIC') + ')'
    theirs = theirs or twin
    out = {'rig': {m: rig[m] for m in ('pinion', 'gear')},
           'twin': {m: theirs[m] for m in ('pinion', 'gear')}, 'twin_signal': what,
           'rig_response_period': rig['response_period'],
           'twin_response_period': twin.get('response_period')}
    if args.json:
        print(json.dumps(out, default=float))
        return 0
    print(f"{args.file}: {rig['signal']} on {rig['angle']['topic']} against the twin "
          f"{args.other}: {what}")
    for member in ('pinion', 'gear'):
        print(f'  {member:<6} ' + '  '.join(
            f'{k} {rig[member][k]:.4g} / {theirs[member][k]:.4g}' for k in COMPARED)
            + '   (rig / twin)')
    return 0


def _comparison_line(key: str, e: dict[str, Any]) -> str:
    """One order's (or A's) line of ``compare``: rms and largest dB difference, the peaks."""
    label = f"  {'A' if key == 'A' else 'order ' + key:<8}"
    if not e['bins']:
        return f'{label} nothing to compare'
    return (f"{label} rms {e['rms_db']:.2f} dB, max {e['max_abs_db']:.2f} dB over {e['bins']} "
            f"bins; peak at {e['peak_a_rad_s']:.4g} / {e['peak_b_rad_s']:.4g} rad/s, "
            f"{e['peak_a_m'] * 1e6:.3g} / {e['peak_b_m'] * 1e6:.3g} um")


def cmd_twin(args: argparse.Namespace) -> int:
    """``twin``: the twin of a rig bag's run, recorded; how fast it went."""
    from gear_dynamics.offline.rig_inputs import input_topics, rig_inputs
    from gear_dynamics.offline.twin import follow_rig
    remaps = _remaps(args)
    values = params_values(args)
    output_path(os.path.join(args.out, 'x'))
    # Only the measured inputs decoded: a rig's other topics (10 kHz accelerometers) are not
    # the twin's and would hold the memory of every message.
    rec = read_recording(args.file, set(input_topics(values, remaps).values()))
    inputs = rig_inputs(rec, values, remaps)
    for note in inputs.notes:
        print(f'gear-dynamics twin: warning: {note}', file=sys.stderr)
    n = len(inputs)
    t = time.perf_counter()
    done = [0.0]

    def count(seconds: float) -> None:
        done[0] += seconds

    path = follow_rig(rec, values, args.out, remaps=remaps, per_sample=args.per_sample,
                      progress=count)
    wall = time.perf_counter() - t
    print(f'{path}: {done[0]:.3g} s of the rig run followed ({n} measurements) in {wall:.3g} s '
          f'({done[0] / max(wall, 1e-9):.1f}x real time)')
    return 0


def cmd_runup(args: argparse.Namespace) -> int:
    """``runup``: the physical gear set through a speed profile, recorded as a bag."""
    from gear_dynamics.offline.runup import RATE_MAX, run_up, RunupProfile, SPEED_MAX
    values = params_values(args)
    phys = gear_set_of(values)
    channels, seed = params_file.accelerometer_channels(values)
    tachometer = params_file.tachometer_spec(values)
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
    output_path(os.path.join(args.out, 'x'))       # the folder is made, and writable, up front
    # Progress in ticks of the run (TICK_RATE a second of physical time).
    bar, update = progress_bar(int(math.ceil(profile.duration * TICK_RATE)),
                               not args.no_progress)
    t = time.perf_counter()
    try:
        path = run_up(phys, profile, args.out, per_sample=args.per_sample,
                      config=params_file.realtime_config(values),
                      accelerometers=channels, accelerometer_seed=seed, tachometer=tachometer,
                      progress=None if update is None else lambda s: update(round(s * TICK_RATE)))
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


def _list(text: str, option: str, kind: type = float) -> tuple[Any, ...]:
    """A comma list of ``kind`` for ``option``; one line for a bad item."""
    items = [t.strip() for t in text.split(',') if t.strip()]
    try:
        return tuple(kind(t) for t in items)
    except ValueError:
        raise UsageError(f'{option} {text!r}: a comma list of {kind.__name__} values') from None


def cmd_dataset(args: argparse.Namespace) -> int:
    """``dataset``: labelled cases of the twin with tooth faults, written as NPZ + index."""
    from gear_dynamics.offline.dataset import CaseSetup, DatasetSpec, teeth_of, write_dataset
    values = params_values(args)
    gear_set_of(values)                                  # one line for a bad parameter file
    to_rpm = 1.0 if args.unit == 'rpm' else 1.0 / RPM
    torques = (_list(args.torques, '--torques') if args.torques is not None
               else (params_file.operating_torque(values),))
    try:
        spec = DatasetSpec(
            faults=_list(args.faults, '--faults', str), members=_list(args.members, '--members',
                                                                      str),
            teeth=() if args.teeth.strip() == 'all' else _list(args.teeth, '--teeth', int),
            severities={f: _list(getattr(args, f), f'--{f}')
                        for f in ('crack', 'spall', 'pitch', 'runout')},
            flanks=_list(args.flanks, '--flanks', str),
            speeds_rpm=tuple(v * to_rpm for v in _list(args.speeds, '--speeds')),
            torques_nm=torques, noises_m=_list(args.noise, '--noise'),
            settle_s=args.settle, seconds=args.seconds, seed=args.seed)
        z = teeth_of(values)
        cases = spec.draws(args.random, z) if args.random is not None else spec.grid(z)
        base = params_file.gear_set(values)
        for c in cases:                                # a tooth beyond Z: one line, up front
            base.replace(faults=c.faults(z))
    except ValueError as e:
        raise UsageError(str(e)) from None
    output_path(os.path.join(args.out, 'x'))
    setup = CaseSetup(values, spec.settle_s, spec.seconds)
    t = time.perf_counter()
    with long_run(args, len(cases)) as (update, client):
        rows = write_dataset(cases, setup, args.out, spec, workers=args.workers,
                             executor=client, progress=update)
    wall = time.perf_counter() - t
    summary = {'directory': args.out, 'cases': len(rows), 'seconds': wall,
               'cases_per_second': len(rows) / wall if wall > 0 else None,
               'faults': {f: sum(r['fault'] == f for r in rows) for f in spec.faults}}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.out}: {len(rows)} cases in {wall:.3g} s ({summary['cases_per_second']:.3g} "
              'cases/s); index.csv, cases/*.npz')
    return 0
