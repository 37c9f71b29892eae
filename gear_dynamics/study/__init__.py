"""Studies on the model: frequency sweeps and continuation, chaos measures, the paper's figures.

Imports ``gear_dynamics.model`` (and may use ``gear_dynamics.dsp``), never ``realtime``: the
two are siblings.
"""
