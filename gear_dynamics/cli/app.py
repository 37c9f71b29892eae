"""The ``gear-dynamics`` parser and entry point: the groups of commands put together.

Every error a user can cause ends in one line on stderr and a non-zero exit code, never a
traceback.
"""

from __future__ import annotations

from collections.abc import Sequence
import os
import sys

from gear_dynamics import __version__
from gear_dynamics.bag.reader import RecordingError
from gear_dynamics.cli import fmu, model, recordings, rig, track
from gear_dynamics.cli.common import keep_freed_memory, Parser, UsageError
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.study.periodic import NoConvergence

#: The groups of commands, in the order ``--help`` lists them.
GROUPS = (model, recordings, rig, track, fmu)


def build_parser() -> Parser:
    """The argument parser of ``gear-dynamics``: every group's subcommands.

    Each subcommand's function is the parsed namespace's ``run``.
    """
    parser = Parser(prog='gear-dynamics', description='Spiral bevel gear pair dynamics '
                    '(Li, Li & Zheng 2010): simulation, sweeps, bifurcation diagrams, '
                    'recordings, the rig.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=Parser)
    for group in GROUPS:
        for name, run in group.register(sub).items():
            sub.choices[name].set_defaults(run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gear-dynamics``; returns the exit code."""
    keep_freed_memory()           # batch work: freed arrays reused, not faulted in again
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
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
