"""The layers of the package: which may import which, and only the ROS glue needs rclpy.

A graph, not a line: ``model`` is the ground and ``dsp`` (signal processing) stands on it only
for its JIT switch (``model.jit``); ``sensors`` (what a rig measures: the accelerometers) on
``model``; ``study`` and ``realtime`` are siblings on them (``realtime`` compiles the
sensors' kernels with its own); ``bag`` (the recording format) stands on ``realtime`` and
``sensors``; ``settings`` (the node's parameter file) on ``realtime`` and ``sensors``;
``offline`` (work on recordings) on ``bag``, ``settings``, ``realtime`` and ``study``; ``ros``
is the glue on the core (never ``offline``), ``fmu`` (the twin as an FMI unit) a glue of its
own on ``realtime`` and ``settings``, ``cli`` the top. A module may import the package
root (``__version__``), its own layer and the layers ``ALLOWED`` names for it, never another;
and never another module's private names, neither ``from module import _name`` nor
``module._name``.
"""

import ast
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'gear_dynamics'
#: layer -> the layers it may import (directly). The README's Layout section draws it.
ALLOWED = {
    'model': set(),
    'dsp': {'model'},
    'sensors': {'model'},
    'study': {'model', 'dsp'},
    'realtime': {'model', 'dsp', 'sensors'},
    'bag': {'model', 'realtime', 'sensors'},
    'settings': {'model', 'realtime', 'sensors'},
    'tracking': {'model', 'realtime', 'settings'},
    'offline': {'model', 'dsp', 'sensors', 'study', 'realtime', 'bag', 'settings', 'tracking'},
    'ros': {'model', 'sensors', 'realtime', 'bag', 'settings', 'tracking'},
    'fmu': {'model', 'sensors', 'realtime', 'settings'},
    'cli': {'model', 'dsp', 'sensors', 'study', 'realtime', 'bag', 'settings', 'offline',
            'ros', 'tracking', 'fmu'},
}
LAYERS = tuple(ALLOWED)


def _layer(module: str) -> str | None:
    """The layer of ``gear_dynamics.<layer>...`` (None for the package root, '' for none)."""
    parts = module.split('.')
    if parts[0] != 'gear_dynamics' or len(parts) == 1:
        return None
    if parts[1] == '__main__':                        # python -m gear_dynamics: the CLI
        return 'cli'
    return parts[1] if parts[1] in ALLOWED else ''


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        name = '.'.join(rel.parts)
        out[name.removesuffix('.__init__')] = path
    return out


def _imports(path: pathlib.Path, module: str,
             source: str | None = None) -> list[tuple[str, list[str], int]]:
    """(imported module, names, line) of every gear_dynamics import, at any depth."""
    out = []
    package = module if path.name == '__init__.py' else module.rsplit('.', 1)[0]
    for node in ast.walk(ast.parse(path.read_text() if source is None else source)):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names
                    if a.name.startswith('gear_dynamics')]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                base = '.'.join(package.split('.')[:len(package.split('.')) - node.level + 1]
                                + ([base] if base else []))
            if base.startswith('gear_dynamics'):
                out.append((base, [a.name for a in node.names], node.lineno))
    return out


def test_every_module_sits_in_a_layer():
    for module in _modules():
        if module in ('gear_dynamics', 'gear_dynamics.__main__'):
            continue
        assert _layer(module), f'{module} is in no layer of {LAYERS}'


def test_imports_follow_the_layer_graph():
    wrong = []
    for module, path in _modules().items():
        mine = _layer(module)
        for target, names, line in _imports(path, module):
            if _layer(target) is None:
                # From the package root: its version, or a layer by name (``import bag``).
                layers = {_layer(f'{target}.{n}') for n in names if n != '__version__'}
            else:
                layers = {_layer(target)}
            for theirs in layers:
                if mine is None or not theirs:        # the root imports no layer
                    wrong.append(f'{path.relative_to(ROOT)}:{line}: imports {target} {names}')
                elif theirs != mine and theirs not in ALLOWED[mine]:
                    wrong.append(f'{path.relative_to(ROOT)}:{line}: {mine} imports {theirs} '
                                 f'({target} {names}); {mine} may import '
                                 f'{sorted(ALLOWED[mine]) or "no other layer"}')
    assert not wrong, '\n'.join(wrong)


def test_dsp_takes_only_the_jit_switch_and_the_period_detector_from_model():
    """Signal processing knows nothing of the gear model: of ``model`` it imports the two
    modules that know nothing of it either, ``jit`` and ``periodicity``."""
    taken = {target for module, path in _modules().items() if _layer(module) == 'dsp'
             for target, _, _ in _imports(path, module) if _layer(target) == 'model'}
    assert taken == {'gear_dynamics.model.jit', 'gear_dynamics.model.periodicity'}, taken
    for name in ('jit', 'periodicity'):
        path = PACKAGE / 'model' / f'{name}.py'
        assert not {t for t, _, _ in _imports(path, f'gear_dynamics.model.{name}')
                    if t.startswith('gear_dynamics')}, name


def test_the_graph_has_no_cycle():
    """Every allowed edge runs down: ALLOWED itself is a graph without a loop."""
    done: set[str] = set()

    def visit(layer: str, path: tuple[str, ...]) -> None:
        assert layer not in path, f'a cycle of layers: {" -> ".join(path + (layer,))}'
        if layer not in done:
            for below in ALLOWED[layer]:
                visit(below, path + (layer,))
            done.add(layer)

    for layer in ALLOWED:
        visit(layer, ())


def _module_aliases(tree: ast.AST, source: str, module: str,
                    path: pathlib.Path) -> dict[str, str]:
    """Local names bound to gear_dynamics modules: ``import a.b as c``, ``from a import b``."""
    modules = _modules()
    out = {}
    for target, names, _ in _imports(path, module, source):
        for name in names:
            if f'{target}.{name}' in modules:
                out[name] = f'{target}.{name}'
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith('gear_dynamics') and a.asname:
                    out[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            for a in node.names:
                if a.asname and a.name in out:
                    out[a.asname] = out.pop(a.name)
    return out


def _private_attributes(source: str, module: str, path: pathlib.Path) -> list[str]:
    """``alias._name`` where alias is another gear_dynamics module, with its line."""
    tree = ast.parse(source)
    aliases = _module_aliases(tree, source, module, path)
    return [f'{node.lineno}: {aliases[node.value.id]}.{node.attr}'
            for node in ast.walk(tree)
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
            and node.value.id in aliases and aliases[node.value.id] != module
            and node.attr.startswith('_') and not node.attr.startswith('__')]


def test_no_module_imports_another_modules_private_names():
    wrong = []
    for module, path in _modules().items():
        for target, names, line in _imports(path, module):
            private = [n for n in names if n.startswith('_') and n != '__version__']
            if target != module and private:
                wrong.append(f'{path.relative_to(ROOT)}:{line}: {private} from {target}')
            if any(part.startswith('_') for part in target.split('.')[1:]):
                wrong.append(f'{path.relative_to(ROOT)}:{line}: private module {target}')
        wrong += [f'{path.relative_to(ROOT)}:{hit}'
                  for hit in _private_attributes(path.read_text(), module, path)]
    assert not wrong, '\n'.join(wrong)


@pytest.mark.parametrize('layer', [layer for layer in LAYERS if layer != 'ros'])
def test_every_layer_but_ros_imports_without_rclpy(layer, tmp_path):
    modules = [m for m in _modules()
               if _layer(m) == layer and not m.endswith('__main__')]
    assert modules
    code = ('import sys; sys.modules["rclpy"] = None\n'
            + ''.join(f'import {m}\n' for m in modules))
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       cwd=str(tmp_path), env={'PYTHONPATH': str(ROOT), 'PATH': '/usr/bin:/bin'})
    assert r.returncode == 0, r.stderr


def test_core_runs_without_rclpy(tmp_path):
    """The command line and the virtual gear pair run with rclpy unavailable; the node does not."""
    code = (
        'import sys; sys.modules["rclpy"] = None\n'
        'from gear_dynamics.cli import main\n'
        'assert main(["simulate", "--omega-h", "1.0", "--periods", "5",'
        ' "--transient-periods", "5"]) == 0\n'
        'from gear_dynamics.realtime import VirtualGearPair\n'
        'from gear_dynamics.model.params import PhysicalParams\n'
        'VirtualGearPair(PhysicalParams(), 400.0).advance_to(0.01)\n'
        'try:\n    import gear_dynamics.ros.sim_node\n'
        'except ImportError:\n    print("ros-free")\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       cwd=str(tmp_path), env={'PYTHONPATH': str(ROOT), 'PATH': '/usr/bin:/bin'})
    assert r.returncode == 0, r.stderr
    assert 'ros-free' in r.stdout


def test_no_module_imports_rclpy_internals():
    """rclpy's public API only: ``rclpy.impl`` and the pybind module change between releases."""
    for module, path in _modules().items():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert not name.startswith(('rclpy.impl', 'rclpy._')), (module, name)


def test_the_private_attribute_check_catches_module_dot_private(tmp_path):
    """The check itself: ``module._name`` is found, through every way a module gets a name."""
    path = PACKAGE / 'offline' / 'analysis.py'
    code = ('from gear_dynamics.bag import reader\n'
            'import gear_dynamics.model.kernels as K\n'
            'from gear_dynamics.model import engine as E\n'
            'reader._definition("")\nK._private\nE.simulate\nreader.__name__\n')
    hits = sorted(_private_attributes(code, 'gear_dynamics.offline.analysis', path))
    assert hits == ['4: gear_dynamics.bag.reader._definition',
                    '5: gear_dynamics.model.kernels._private'], hits


#: Facts with one owner: a pattern that states the fact, and the one module allowed to state it
#: (None: no module; the fact has a name, which is used instead). A second place that writes
#: the fact out again fails here, naming both.
FACTS = {
    r"'gear\.'": 'settings/params_file.py',                           # the gear.* parameter names
    r'2\.0 \* math\.pi / \(omega_h': 'model/engine.py',              # the step h = 2 pi/(w N)
    r'math\.pi / 60': 'model/geometry.py',                           # rad/s per rpm
    r'1e9 / (self\.|cfg\.|self\.config\.)?sample_rate': 'realtime/time_grid.py',   # ns <-> sample
    r'reversed\(events\)': 'realtime/time_grid.py',                  # the grid after skips, jumps
    r'\.restore\(snap': 'realtime/gear_pair.py',                     # a twin from a snapshot
    r'QoSProfile\(history': 'ros/messages.py',                       # the topics' QoS
    r'\[0\] / TWO_PI': 'dsp/orders.py',                              # whole mesh periods
    r'> self\.torque_limit': 'realtime/config.py',                   # the command limits
    r'x00\\x01\\x00\\x00|\[:, 1\] = 1 ': 'bag/cdr.py',               # the CDR header
    r'k_hm1 if f_1m': 'model/gear_pair.py',                          # the static deflection
    r'\b(range|empty|zeros)\(14\)|size=14\b': None,                  # the state size: N_STATE
}


@pytest.mark.parametrize('pattern', list(FACTS))
def test_a_fact_is_written_out_in_its_owner_only(pattern):
    owner = FACTS[pattern]
    hits = sorted(str(path.relative_to(PACKAGE)) for path in _modules().values()
                  if re.search(pattern, path.read_text()))
    assert hits == ([owner] if owner else []), f'{pattern!r} stated in {hits}, owner {owner}'


def test_no_constant_is_defined_in_two_modules():
    """A module-level CONSTANT has one owner; everyone else imports it."""
    owners: dict[str, list[str]] = {}
    for module, path in _modules().items():
        for node in ast.parse(path.read_text()).body:
            targets = (node.targets if isinstance(node, ast.Assign) else
                       [node.target] if isinstance(node, ast.AnnAssign) else [])
            for t in targets:
                if isinstance(t, ast.Name) and t.id.lstrip('_').isupper():
                    owners.setdefault(t.id.lstrip('_'), []).append(module)
    twice = {name: where for name, where in owners.items() if len(where) > 1}
    assert not twice, twice
