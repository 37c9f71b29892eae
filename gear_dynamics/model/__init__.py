"""The model layer: validation, geometry, parameter sets, presets, the model and its numerics.

The gear-pair model, its numba kernels and the engines that integrate it. Pure numerics (numpy,
numba, scipy): imports nothing else of the package.
"""
