"""Studies on the model: frequency sweeps and continuation, chaos measures, the paper's figures.

Imports only ``gear_dynamics.model``.
"""
