"""``gear-dynamics fmu``: a co-simulation FMU of the twin, FMI 3.0 (pythonfmu3) or 2.0 (pythonfmu).

The FMU holds a three-line script (the packager finds its slave class by that script's text),
the settings file with the parameter file's values (:mod:`gear_dynamics.fmu.description`),
the packager's own Python module and its compiled export library. It does not hold Python,
numpy, numba or gear_dynamics: the machine that runs it needs a Python 3 with this package
installed (README, "The twin as an FMU"); ``requirements.txt`` in its resources lists the
third-party packages for ``pythonfmu3 deploy``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from typing import Any

from gear_dynamics.fmu.description import MODEL_IDENTIFIER, write_settings

#: FMI version -> (packager module, adapter module and class, packager base class).
PACKAGERS = {
    3: ('pythonfmu3', 'gear_dynamics.fmu.fmi3', 'GearPairFmi3', 'Fmi3Slave'),
    2: ('pythonfmu', 'gear_dynamics.fmu.fmi2', 'GearPairFmi2', 'Fmi2Slave'),
}
#: The script's module name inside the FMU's resources, per FMI version: an importer that
#: loads an FMU of each version in one process imports both (Python keeps a module by name).
SCRIPT = 'gear_pair_fmi{}'
#: What the running Python needs besides gear_dynamics (its own requirements).
REQUIREMENTS = ('numpy', 'scipy', 'numba', 'PyYAML')


#: pythonfmu 0.7's export evaluates the script in its module's namespace at every
#: instantiation and then releases a reference to that namespace it never took
#: (``PyModule_GetDict`` returns a borrowed one): the second instance found the namespace
#: freed ("module has no attribute 'GearPair'"), later ones corrupted the heap. Each
#: evaluation takes one reference back.
_FMI2_NAMESPACE_FIX = (
    '# pythonfmu 0.7 releases a reference to this namespace at every instantiation (a\n'
    '# borrowed one it never took); each evaluation of this file takes one back.\n'
    "globals().setdefault('_namespace_refs', []).append(globals())\n")


def script_text(fmi: int) -> str:
    """The FMU's script: the adapter under the model identifier the packager looks for.

    Where gear_dynamics is missing, instantiating fails with one line that says so (the
    packager's fatal status, the message in the log): an exception at the script's import
    would crash the importing tool (pythonfmu3 0.3.4 goes on without the module).
    """
    packager, module, cls, base = PACKAGERS[fmi]
    return (f'"""gear_dynamics\' gear pair, FMI {fmi}.0 co-simulation (gear-dynamics fmu)."""\n'
            + (_FMI2_NAMESPACE_FIX if fmi == 2 else '')
            + 'import sys\n\n'
            f'from {packager} import {base}\n\n'
            'try:\n'
            f'    from {module} import {cls}\n'
            'except ImportError as e:\n'
            '    # Failing here would crash the importer (pythonfmu3 0.3.4 goes on with no\n'
            '    # module); instantiating fails instead, one line in the log.\n'
            "    _MISSING = (f'this FMU runs gear_dynamics in the Python of the tool that '\n"
            "                f'loads it ({sys.executable}), which has none ({e}): install '\n"
            "                f'gear_dynamics there (README: Python on the target)')\n\n"
            f'    class {cls}:\n'
            '        def __init__(self, **kwargs):\n'
            '            raise ImportError(_MISSING)\n\n'
            "        def do_step(self, *args):   # pythonfmu's abstract step: never reached\n"
            '            return False\n'
            '\n\n'
            f'class {MODEL_IDENTIFIER}({cls}, {base}):\n'
            f'    """The gear pair (see {module})."""\n')


def build_fmu(values: dict[str, Any], out: str, fmi: int = 3) -> str:
    """Build the FMU of a parameter file's values (:func:`params_file.load`) at ``out``.

    Parameters
    ----------
    values : dict
        The flat parameter-file values: the start values of the FMU's parameters and inputs,
        its accelerometer channels and real-time settings.
    out : str
        Where to write the ``.fmu``.
    fmi : int
        3 (FMI 3.0, pythonfmu3) or 2 (FMI 2.0, pythonfmu).

    Returns
    -------
    str
        ``out``. Raises ParameterError for a value out of range, ValueError for another FMI
        version, ImportError without the packager.
    """
    if fmi not in PACKAGERS:
        raise ValueError(f'--fmi {fmi}: 3 or 2')
    import importlib
    builder = importlib.import_module(PACKAGERS[fmi][0]).FmuBuilder
    with tempfile.TemporaryDirectory(prefix='gear_dynamics_fmu_') as tmp:
        settings = write_settings(values, tmp, fmi)
        requirements = os.path.join(tmp, 'requirements.txt')
        with open(requirements, 'w') as f:
            f.write('\n'.join(REQUIREMENTS) + '\n')
        script = os.path.join(tmp, SCRIPT.format(fmi) + '.py')
        with open(script, 'w') as f:
            f.write(script_text(fmi))
        dest = os.path.join(tmp, 'out')
        options = dict(canHandleVariableCommunicationStepSize=True,
                       needsExecutionTool=True)
        options['canGetAndSetFMUState' if fmi == 3 else 'canGetAndSetFMUstate'] = True
        built = builder.build_FMU(script, dest=dest, project_files=[settings, requirements],
                                  **options)
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        shutil.move(str(built), out)
    return out
