"""``gear-dynamics fmu``: the twin as a co-simulation FMU (FMI 3.0, or 2.0 for fmi_adapter).

Thin over :func:`gear_dynamics.fmu.build.build_fmu`: the parameter file's values are the FMU's
start values, accelerometer channels and real-time settings.
"""

from __future__ import annotations

import argparse

from gear_dynamics.cli.common import (
    Commands,
    output_path,
    params_file_args,
    params_values,
    UsageError,
)


def register(sub: argparse._SubParsersAction) -> Commands:
    """Add ``fmu`` to ``sub``; returns name -> the function that runs it."""
    p = sub.add_parser('fmu', help='the twin as an FMI co-simulation FMU for bench models '
                       'outside ROS (Simulink, Dymola, OpenModelica, FMPy, fmi_adapter)')
    params_file_args(p, "the node's parameter file: the FMU's start values (gear.*, faults.*, "
                     'operating_point.*), its accelerometers and rates')
    p.add_argument('--out', required=True, metavar='OUT.fmu', help='the FMU to write')
    p.add_argument('--fmi', type=int, choices=(3, 2), default=3,
                   help='FMI version: 3 (pythonfmu3, the default) or 2 (pythonfmu: fmi_adapter '
                   'and tools that take 2.0 only)')
    return {'fmu': cmd_fmu}


def cmd_fmu(args: argparse.Namespace) -> int:
    """Build the FMU; prints its path and what it needs to run."""
    out = output_path(args.out)
    values = params_values(args)
    try:
        from gear_dynamics.fmu.build import build_fmu
        build_fmu(values, out, fmi=args.fmi)
    except ImportError as e:
        packager = 'pythonfmu3' if args.fmi == 3 else 'pythonfmu'
        raise UsageError(f'--fmi {args.fmi} needs {packager} ({e}): pip install {packager}') \
            from None
    print(f'{out}: FMI {args.fmi}.0 co-simulation; runs where Python has gear_dynamics '
          'installed')
    return 0
