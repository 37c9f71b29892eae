"""The model layer: parameters and scaling, the gear-pair model, its kernels and engines.

Pure numerics (numpy, numba, scipy): imports nothing else of the package.
"""
