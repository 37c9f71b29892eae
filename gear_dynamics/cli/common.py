"""What every group of commands shares: one-line errors, output checks, common arguments."""

from __future__ import annotations

import argparse
from collections.abc import Callable
import contextlib
import csv
import gc
import json
import math
import os
import sys
from typing import Any

from gear_dynamics.model.engine import DEFAULT_STEPS_PER_PERIOD, METHODS
from gear_dynamics.model.geometry import SPEED_UNITS
from gear_dynamics.model.params import DimensionlessParams, PhysicalParams, with_overrides
from gear_dynamics.model.presets import preset, PRESETS
from gear_dynamics.settings import params_file
from gear_dynamics.study.sweep import DIRECTIONS, RunSettings

#: A group's subcommands: name -> the function that runs its parsed arguments.
Commands = dict[str, Callable[[argparse.Namespace], int]]


class UsageError(Exception):
    """A bad command line, reported in one line."""


def output_path(path: str | None, kind: str = 'file') -> str | None:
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


class Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are a :class:`UsageError` (one line, no usage block)."""

    def error(self, message: str) -> None:  # one line, no usage block
        """Raise the message as a :class:`UsageError`."""
        raise UsageError(message)


def params_args(p: argparse.ArgumentParser) -> None:
    """``--preset`` and ``--set KEY=VALUE``: the dimensionless parameter set."""
    p.add_argument('--preset', default='paper-light', choices=sorted(PRESETS),
                   help='dimensionless parameter preset (default: paper-light)')
    p.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                   help='override a parameter (repeatable); comma lists for harmonic series')


def model_args(p: argparse.ArgumentParser) -> None:
    """The parameter set and how one steady state is computed (window, method, step)."""
    params_args(p)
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


def sweep_args(p: argparse.ArgumentParser) -> None:
    """What a sweep over omega_h takes: range, direction, workers, outputs."""
    model_args(p)
    p.add_argument('--omega-h', required=True, metavar='START:STOP:STEP',
                   help='mesh frequency range, e.g. 0.5:1.5:0.005')
    p.add_argument('--direction', choices=DIRECTIONS, default='up')
    p.add_argument('--independent', action='store_true',
                   help='start every point from equilibrium (no continuation), on all cores')
    p.add_argument('--workers', type=int, default=None, help='local processes (default: cores)')
    p.add_argument('--out', metavar='FILE.csv', help='write the rows as CSV')
    p.add_argument('--plot', metavar='FILE.png', help='write a plot')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    scheduler_arg(p)


def scheduler_arg(p: argparse.ArgumentParser) -> None:
    """``--scheduler``: a Dask scheduler instead of the local cores."""
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='submit the work to a Dask (dask.distributed) scheduler, e.g. '
                   'tcp://10.0.0.5:8786, instead of the local cores')


def unit_arg(p: argparse.ArgumentParser) -> None:
    """``--unit``: the speed unit of a plot (rpm or rad/s)."""
    p.add_argument('--unit', choices=sorted(SPEED_UNITS), default='rpm',
                   help='speed unit of --plot (default rpm; --json stays in SI, rad/s)')


def params_from(args: argparse.Namespace) -> DimensionlessParams:
    """The dimensionless set of ``--preset`` with the ``--set`` overrides."""
    overrides = {}
    for item in args.overrides:
        key, sep, value = item.partition('=')
        if not sep:
            raise UsageError(f'--set {item!r}: expected KEY=VALUE')
        overrides[key.strip()] = value
    return with_overrides(preset(args.preset), overrides)


def settings_from(args: argparse.Namespace) -> RunSettings:
    """How each point of a sweep is run (transient, window, steps, method)."""
    return RunSettings(args.transient_periods, args.periods, args.steps_per_period, args.method,
                       lyapunov=bool(getattr(args, 'lyapunov', False)))


def executor(args: argparse.Namespace):  # noqa: ANN202 - a dask Client or None
    """The Dask client of ``--scheduler``, or None for the local cores."""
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


def finite(d: dict[str, Any]) -> dict[str, Any]:
    """A row for JSON: NaN and infinities as null."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in d.items()}


def print_json(obj: Any, default: Callable[[Any], Any] | None = float) -> None:
    """Print a command's result as one line of JSON on standard output.

    With ``orjson`` installed (optional, ``pip install orjson``) it writes the text, 20x as
    fast as the standard library (an analyze of a 120 s node recording prints 7 MB: 0.30 s
    against 0.015 s); without, :func:`json.dumps`. The same values either way (its floats in
    shortest form, ``1e-6`` where json writes ``1e-06``); non-finite numbers, which the
    commands give as null themselves (:func:`finite`), would be null with orjson. numpy
    scalars and arrays are numbers and lists; anything else goes through ``default``.
    """
    try:
        import orjson
    except ImportError:
        print(json.dumps(obj, default=default))
        return
    text = orjson.dumps(obj, default=default,
                        option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)
    sys.stdout.write(text.decode() + '\n')


def progress_bar(total: int, enabled: bool, **options: Any):  # noqa: ANN202
    """A tqdm bar on a terminal and its update callback, or (None, None).

    ``options`` go to tqdm (default unit: points).
    """
    if not enabled or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm
    bar = tqdm(total=total, file=sys.stderr, leave=False, **{'unit': 'pt', **options})
    return bar, bar.update


@contextlib.contextmanager
def long_run(args: argparse.Namespace, total: int):  # noqa: ANN202
    """A progress callback (a bar on a terminal) and the Dask client, if any, for a long run."""
    bar, update = progress_bar(total, not args.no_progress)
    client = executor(args)
    try:
        yield update, client
    finally:
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()


def wrote(args: argparse.Namespace, what: str) -> None:
    """One line on what --out and --plot wrote."""
    print(', '.join(f'{path}: written' for path in (args.out, args.plot) if path)
          + f' ({what})')


def read_recording(path: str, topics: set[str] | None = None,  # noqa: ANN201
                   exclude: set[str] | None = None):
    """The recording at ``path`` (a bag directory or MCAP file); damage as a warning line.

    ``topics`` and ``exclude`` as :func:`gear_dynamics.bag.read` takes them.
    """
    from gear_dynamics import bag
    rec = bag.read(path, topics, exclude)
    if rec.damage:
        print(f'gear-dynamics: warning: {path}: {rec.damage}', file=sys.stderr)
    # The recording's messages (a rig's 1 kHz inputs: hundreds of thousands of objects) live
    # to the command's end: out of the cyclic collector's later scans, which a pause
    # (bag.reader.gc_paused) only defers to its end (twin's rig_inputs of a 60 s rig bag:
    # 0.52 s with them scanned, 0.10 s frozen; under track's pause nothing measurable). A
    # command, not a library call, owns the process: the core never does this.
    gc.freeze()
    return rec


def write_rows(path: str, rows: list[dict[str, Any]]) -> None:
    """Rows of equal keys as CSV (the header from the first)."""
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def parse_float(text: str, option: str) -> float:
    """An option's number, or a one-line UsageError."""
    try:
        return float(text)
    except ValueError:
        raise UsageError(f'{option} {text!r}: expected a number') from None


def parse_pair(text: str, option: str) -> tuple[float, float]:
    """An option's ``START:STOP``, or a one-line UsageError."""
    parts = text.split(':')
    if len(parts) != 2:
        raise UsageError(f'{option} {text!r}: expected START:STOP')
    return parse_float(parts[0], option), parse_float(parts[1], option)


def params_file_args(p: argparse.ArgumentParser, text: str, required: bool = False) -> None:
    """``--params-file`` (repeatable; ``text`` says what it gives) and ``--node``."""
    p.add_argument('--params-file', required=required, action='append', metavar='FILE.yaml',
                   help=text)
    p.add_argument('--node', default=params_file.NODE, metavar='NAME',
                   help='the node whose sections of --params-file apply, as rcl matches them '
                   '(default /sim_node; e.g. /rig1/sim_node); --params-file is repeatable, '
                   'later files win')


def params_values(args: argparse.Namespace) -> dict[str, Any]:
    """The flat values the ``--params-file`` files give ``--node`` ({} without one).

    Later files win, as in rcl; one line for a bad file.
    """
    values: dict[str, Any] = {}
    for path in args.params_file or ():
        try:
            values.update(params_file.load(path, args.node))      # later files win, as in rcl
        except ValueError as e:
            raise UsageError(str(e)) from None
    return values


def gear_set_of(values: dict[str, Any]) -> PhysicalParams:
    """The gear set of parameter-file values; one line for a gear.* key the file gets wrong."""
    try:
        return params_file.gear_set(values)
    except ValueError as e:
        raise UsageError(str(e)) from None


#: ``mallopt`` parameters (glibc ``malloc.h``).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: Arrays up to this size come from the heap (glibc's largest dynamic threshold on 64 bit).
MMAP_THRESHOLD = 32 << 20
#: Free memory at the heap's top kept up to this before it is given back.
TRIM_THRESHOLD = 1 << 30


def keep_freed_memory() -> bool:
    """Let glibc keep freed memory for the next arrays; False where there is no glibc.

    The offline tools stream recordings block by block, and every block makes arrays of
    0.1-16 MB that live for a moment. glibc's malloc serves those from ``mmap`` and gives them
    back when freed (or trims the heap's top), so the next block's arrays fault their pages in
    again, zeroed by the kernel: in a fresh ``analyze`` of a 120 s node recording that was 1.8 s
    of system time of about 5 s. Raising the mmap and trim thresholds (``mallopt``, glibc's
    documented knobs) keeps that memory in the heap for reuse; the peak stays what it was.
    ``gear-dynamics`` calls it at its start (a batch process); a script that runs the offline
    tools can too (or set ``GLIBC_TUNABLES``); the node, which runs for days, keeps glibc's
    defaults.
    """
    if not sys.platform.startswith('linux'):
        return False
    import ctypes
    import ctypes.util
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6').mallopt
    except (OSError, AttributeError):       # musl and others: no mallopt
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
