"""The ``gear-dynamics`` command line: thin argparse over the core, one module per group.

``model`` (studies on the dimensionless model), ``recordings`` (analyze, export, resimulate,
replay), ``rig`` (runup, compare, calibrate, command, monitor); ``common`` holds what they share
and ``app`` puts them together. Each group registers its own subcommands and checks its own
arguments.
"""

from gear_dynamics.cli.app import build_parser, main

__all__ = ['build_parser', 'main']
