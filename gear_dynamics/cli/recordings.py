"""Recordings: analyze, export, resimulate and replay what sim_node (or runup) recorded."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from gear_dynamics.cli.common import (
    Commands,
    gear_set_of,
    output_path,
    params_file_args,
    params_values,
    print_json,
    read_recording,
    unit_arg,
    UsageError,
)


def register(sub: argparse._SubParsersAction) -> Commands:
    """Add this group's subcommands to ``sub``; returns name -> the function that runs it."""
    an = sub.add_parser('analyze', help='summarise a recording (MCAP)')
    an.add_argument('file', metavar='FILE.mcap')
    an.add_argument('--json', action='store_true', help='print the result as JSON')
    an.add_argument('--plot', metavar='OUT.png', help='trace, spectrum, A against speed')
    an.add_argument('--channel', metavar='NAME', help='plot this accelerometer channel '
                    '(accel_samples) instead of the DTE: its trace, spectrum or Campbell '
                    'diagram and its order cuts over the impact regimes')
    an.add_argument('--window', type=float, default=0.1, metavar='S',
                    help='window of A and regime, s (default 0.1)')
    unit_arg(an)
    rig_condition_args(an)
    co = sub.add_parser('condition', help="each shaft's condition indicators of recordings side "
                        'by side (the TSA where the speed is steady), e.g. healthy and cracked')
    co.add_argument('files', nargs='+', metavar='FILE.mcap')
    co.add_argument('--shaft', choices=('pinion', 'gear'), default='pinion',
                    help='the shaft the plot shows (default pinion)')
    co.add_argument('--channel', metavar='NAME', help='an accelerometer channel instead of the '
                    'DTE')
    co.add_argument('--plot', metavar='OUT.png', help='the TSAs, their residuals and the orders '
                    'around mesh order 1, one colour per recording')
    co.add_argument('--label', action='append', default=[], metavar='TEXT',
                    help='the name of a recording in the plot and the output, one per file in '
                    'their order (default: the path as given, e.g. healthy/runup_...)')
    co.add_argument('--json', action='store_true', help='print the sections as JSON')
    rig_condition_args(co)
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
    return {'analyze': cmd_analyze, 'condition': cmd_condition, 'export': cmd_export,
            'resimulate': cmd_resimulate, 'replay': cmd_replay}


def rig_condition_args(p: argparse.ArgumentParser) -> None:
    """``--signal``, ``--angle``, ``--speed-band`` and ``--params-file``: a rig's own signal."""
    p.add_argument('--signal', metavar='accel:TOPIC[.FIELD]',
                    help="a rig's accelerometer instead of the twin's channels: an Imu "
                    '(accel:/rig/imu.linear_acceleration.x), AccelStamped, Float64 or '
                    'PointCloud2 batches (accel:/rig/daq.CHANNEL); with --angle')
    p.add_argument('--angle', metavar='tach:TOPIC:N[:SHAFT]',
                    help="the rig's shaft angle: a tachometer of N pulses a revolution "
                    '(tach:/rig/tach:10, TimeReference or batches of pulse times) or an '
                    'encoder (encoder:/rig/encoders[:JOINT[:SHAFT]], JointState position)')
    p.add_argument('--speed-band', type=float, default=None, metavar='FRACTION',
                    help='with --angle: average the revolutions within this fraction of the '
                    'median speed (default 0.05)')
    p.add_argument('--record-s', type=float, default=None, metavar='S',
                   help='with --angle: also the records of S seconds a live sim_node computes '
                   "(condition.rig.*: aligned on the rig's clock), each with its indicators")
    p.add_argument('--response-period', type=int, default=0, metavar='N',
                   help="with --angle: the pair's period in mesh periods where the signal's "
                   "own detection finds none (a housing's noise hides it): the twin's at that "
                   'speed (analyze of a twin bag gives it), so a subharmonic is not a fault')
    params_file_args(p, 'the gear set of a rig bag (gear.*: tooth numbers; default the '
                     "recording's, or the paper's set)")


def cmd_condition(args: argparse.Namespace) -> int:
    """``condition``: the condition sections of recordings, side by side."""
    from gear_dynamics import offline
    from gear_dynamics.offline.condition import without_tsa
    output_path(args.plot, 'plot')
    if args.label and len(args.label) != len(args.files):
        raise UsageError(f'--label given {len(args.label)} times for {len(args.files)} '
                         'recordings: one per recording, in their order')
    labels = args.label or [os.path.normpath(p) for p in args.files]
    if args.signal or args.angle:
        runs = _rig_sections(args)
    else:
        runs = _twin_sections(args)
    if args.plot:
        offline.plot_condition([(label, s) for label, (_, s) in zip(labels, runs)],
                               args.shaft, args.plot)
        print(f'{args.plot}: written ({len(runs)} recordings, {args.shaft})', file=sys.stderr
              if args.json else sys.stdout)
    if args.json:
        print_json([{'file': p, 'label': label, **without_tsa(s)}
                    for label, (p, s) in zip(labels, runs)])
        return 0
    keys = ('rms', 'kurtosis', 'crest_factor', 'fm0', 'fm4', 'na4', 'm6a', 'ser',
            'tsa_peak_tooth')
    for label, (_, s) in zip(labels, runs):
        if 'angle' in s:
            print(f"{label}: {s['signal']} ({s['topic']}) on {s['angle']['kind']} "
                  f"{s['angle']['topic']}, {s['analysed_s']:.3g} s within "
                  f"{s['speed_rad_s']['band']:.0%} of {s['speed_rad_s']['median']:.4g} rad/s "
                  f"({s['angle']['shaft']}), response period {s['response_period'] or 'none'}")
        else:
            print(f"{label}: {s['signal']}, {s['t_s'][1] - s['t_s'][0]:.3g} s steady, response "
                  f"period {s['response_period'] or 'none'}")
        for shaft in ('pinion', 'gear'):
            ind = s[shaft]
            mesh = ('' if 'mesh_tooth' not in ind else
                    f" (at the mesh, the twin's path {ind['path_shift_teeth']:+d} teeth: "
                    f"{ind['mesh_tooth']})" if 'path_shift_teeth' in ind else
                    f" (the DTE's, at the mesh: {ind['mesh_tooth']})")
            print(f"  {shaft:<6} ({ind['revolutions']} rev) " + '  '.join(
                f'{k} {ind[k]:.4g}' for k in keys) + mesh)
        for note in s.get('notes', ()):
            print(f'  note: {note}')
    return 0


def _rig_sections(args: argparse.Namespace) -> list[tuple[str, dict]]:
    """``condition --signal --angle``: each rig bag's section on its own angle reference."""
    if args.channel:
        raise UsageError("--channel names a channel of the twin's own accel_samples; with "
                         "--signal name the rig's: --signal accel:TOPIC.CHANNEL")
    return [(path, rig_section(args, path, read_recording(path, set())))
            for path in args.files]


def rig_section(args: argparse.Namespace, path: str, rec) -> dict:  # noqa: ANN001
    """The condition section of ``--signal`` on ``--angle`` in the recording ``rec``."""
    from gear_dynamics.bag import RecordingError
    from gear_dynamics.offline.rig_condition import (
        rig_condition,
        rig_condition_records,
        SPEED_BAND,
    )
    if not (args.signal and args.angle):
        raise UsageError("--signal and --angle go together: the rig's accelerometer and its "
                         'shaft angle, e.g. --signal accel:/rig/imu.linear_acceleration.x '
                         '--angle tach:/rig/tach:10')
    band = SPEED_BAND if args.speed_band is None else args.speed_band
    if not (math.isfinite(band) and 0 < band < 1):
        raise UsageError(f'--speed-band {band:g}: a fraction of the median speed, in (0, 1)')
    values = params_values(args)
    gear = gear_set_of(values) if values else rec.gear_set()
    try:
        period = max(0, getattr(args, 'response_period', 0))
        section = rig_condition(rec, args.signal, args.angle, gear, speed_band=band,
                                response_period=period)
        _tooth_at_mesh(section, args.signal, values, gear)
        if getattr(args, 'record_s', None) is not None:
            if not (math.isfinite(args.record_s) and 0.1 <= args.record_s <= 60):
                raise UsageError(f'--record-s {args.record_s:g}: seconds of a record, '
                                 '0.1 to 60')
            records, status = rig_condition_records(
                rec, args.signal, args.angle, gear, record_s=args.record_s, speed_band=band,
                response_period=period)
            section['records'] = [r.key_values() for r in records]
            section['records_status'] = status
        return section
    except RecordingError as e:
        raise UsageError(f'{path}: {e}' if not str(e).startswith(path) else str(e)) from None


def _tooth_at_mesh(section: dict, signal: str, values: dict, gear) -> None:  # noqa: ANN001
    """Each shaft's ``mesh_tooth`` where the parameter file models the signal's path.

    The path is ``accelerometers.NAME`` of ``--signal accel:NAME:...``; the tooth at the mesh is
    the peak tooth less the path's shift (:func:`gear_dynamics.offline.rig_condition.path_shift`).
    """
    from gear_dynamics.model.validation import ParameterError
    from gear_dynamics.offline.rig_condition import path_shift
    from gear_dynamics.realtime.rig_condition import SignalSpec
    from gear_dynamics.settings import params_file
    name = SignalSpec.parse(signal).name
    if not name or not values:
        return
    try:
        channels = {c.name: c for c in params_file.accelerometer_channels(values)[0]}
    except ParameterError as e:
        raise UsageError(str(e)) from None
    if name not in channels:
        return
    median = abs(section['speed_rad_s']['median'])
    teeth = gear.geometry.teeth
    pinion = median if section['angle']['shaft'] == 'pinion' else median * teeth['gear'] / \
        teeth['pinion']
    shift = path_shift(gear, channels[name], pinion, params_file.operating_torque(values))
    for member, teeth_moved in shift.items():
        ind = section[member]
        ind['path_shift_teeth'] = teeth_moved
        ind['mesh_tooth'] = (ind['tsa_peak_tooth'] - 1 - teeth_moved) % teeth[member] + 1


def _twin_sections(args: argparse.Namespace) -> list[tuple[str, dict]]:
    """``condition``: each recording's section on the twin's own angle (``joint_states``)."""
    from gear_dynamics import offline
    from gear_dynamics.offline.analysis import ANALYZED_TOPICS
    for option, given in (('--speed-band', args.speed_band is not None),
                          ('--record-s', args.record_s is not None),
                          ('--response-period', bool(args.response_period))):
        if given:
            raise UsageError(f"{option} goes with --angle (a rig's angle reference); the "
                             "twin's own recording is averaged where it is steady")
    runs = []
    for path in args.files:
        rec = read_recording(path, ANALYZED_TOPICS)
        result = offline.analyze(rec, tsa=True)
        section = result.get('condition')
        if section is None:
            raise UsageError(f'{path}: {_why_no_condition(rec, result)}')
        if args.channel:
            channels = section.get('accelerometers', {})
            if args.channel not in channels or channels[args.channel] is None:
                raise UsageError(f'{path}: --channel {args.channel}: no such accelerometer '
                                 f"channel recorded (channels: {', '.join(channels) or 'none'})")
            section = {**section, **channels[args.channel], 'signal': args.channel}
        runs.append((path, section))
    return runs


def _why_no_condition(rec, result: dict) -> str:  # noqa: ANN001, ARG001
    """Why a recording gives no condition section of the twin's signals, and what to do."""
    if rec.topic_of('joint_states') is None:
        from gear_dynamics.offline.rig_signals import rig_command
        line = rig_command(rec)
        return ("no joint_states of the twin, so no shaft angle to average over; a rig's own "
                'signal takes its own angle: '
                + (line if line else '--signal accel:TOPIC --angle tach:TOPIC:N'))
    if rec.topic_of('dte_samples') is None:
        return ("no dte_samples (the twin's full-rate DTE): the condition of an accelerometer "
                'channel of accel_samples is condition --channel NAME')
    return ('no steady stretch (speed and load within 1 %) of at least four revolutions of '
            'both shafts (see analyze --json, windows)')


def cmd_analyze(args: argparse.Namespace) -> int:
    """``analyze``: durations, counts, rates, A and regime per window, spectrum."""
    from gear_dynamics import offline
    from gear_dynamics.offline.analysis import ANALYZED_TOPICS
    if not (math.isfinite(args.window) and args.window > 0):
        raise UsageError(f'--window {args.window:g}: a window length in seconds, > 0')
    output_path(args.plot, 'plot')
    rec = read_recording(args.file, ANALYZED_TOPICS)
    result = offline.analyze(rec, args.window)
    if args.signal or args.angle:
        # A rig's own signal on its own angle: the condition section is that one.
        from gear_dynamics.offline.condition import without_tsa
        result['condition'] = without_tsa(rig_section(args, args.file, rec))
    if rec.summary and not result['windows'] and result['samples']:
        raise UsageError(f"--window {args.window:g}: longer than the recording's full-rate "
                         f"samples ({result['duration_s']:.3g} s)")
    if args.channel and args.channel not in result.get('accelerometers', {}):
        raise UsageError(f'--channel {args.channel}: no such accelerometer channel recorded '
                         f"(channels: {', '.join(result.get('accelerometers', {})) or 'none'})")
    if args.plot:
        offline.plot_analysis(rec, result, args.plot, args.unit, args.channel)
        print(f'{args.plot}: written ({args.channel or "dte"})', file=sys.stderr
              if args.json else sys.stdout)
    result.pop('_spectrum', None)
    if args.json:
        print_json(result)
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
        for name, ch in result.get('accelerometers', {}).items():
            orders = ch['spectrum']['orders']
            print(f"  accelerometer {name}: rms {ch['rms']:.4g} {ch['unit']}"
                  + ('; orders: ' + ', '.join(f"{o['order']}x {o['amplitude']:.3g}"
                                             for o in orders) if orders else ''))
        tach = result.get('tachometer')
        if tach and tach['speed_rad_s']:
            sp = tach['speed_rad_s']
            print(f"  tachometer ({tach['shaft']}, {tach['pulses_per_rev']} a revolution): "
                  f"{tach['pulses']} pulses, {tach['missing']} missing; speed "
                  f"{sp['min']:.4g} .. {sp['max']:.4g} rad/s")
        regimes = [w['regime'] for w in result['windows']]
        if regimes:
            print('  regimes per window: ' + ', '.join(
                f'{r} {regimes.count(r)}' for r in ('none', 'single', 'double')))
        section = result.get('condition')
        if section and 'angle' in section:
            print(f"  condition of {section['signal']} on {section['angle']['topic']}: "
                  + ', '.join(f"{k} {section['pinion'][k]:.4g}" for k in ('ser', 'fm4', 'na4'))
                  + f" (pinion), peak tooth {section['pinion']['tsa_peak_tooth']}")
        for note in result.get('not_analysed', ()):
            print(f'  note: {note}')
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``export``: one CSV (and Parquet) per topic."""
    from gear_dynamics import offline
    from gear_dynamics.offline.export import reading_for_export
    rec = reading_for_export(read_recording, args.file)
    for path in offline.export(rec, args.out, note=lambda line: print(
            f'gear-dynamics: note: {line}', file=sys.stderr)):
        print(path)
    return 0


def cmd_resimulate(args: argparse.Namespace) -> int:
    """``resimulate``: the recorded run again; the largest deviation from what was recorded."""
    from gear_dynamics import offline
    result = offline.resimulate(read_recording(args.file, {'dte_samples', 'events'}))
    if args.json:
        print(json.dumps(result))
    else:
        accel = result['max_abs_accel_deviation'] or {}
        print(f"{result['samples_compared']} samples, {result['commands_replayed']} commands: "
              f"max |DTE deviation| = {result['max_abs_dte_deviation_m']:.3g} m, "
              f"max |force deviation| = {result['max_abs_force_deviation_n']:.3g} N"
              + ''.join(f', {name} {dev:.3g}' for name, dev in accel.items()))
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
