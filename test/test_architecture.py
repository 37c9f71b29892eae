"""The layers of the package: imports run downwards only, and only the ROS glue needs rclpy.

model <- study <- realtime <- bag <- ros <- cli: a module may import the package root
(``__version__``), its own layer and the layers before it, never a later one, and never another
module's private names.
"""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'gear_dynamics'
LAYERS = ('model', 'study', 'realtime', 'bag', 'ros', 'cli')


def _layer(module: str) -> int | None:
    """Rank of ``gear_dynamics.<layer>...`` (None for the package root itself)."""
    parts = module.split('.')
    if parts[0] != 'gear_dynamics' or len(parts) == 1:
        return None
    if parts[1] == '__main__':                        # python -m gear_dynamics: the CLI
        return LAYERS.index('cli')
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else -1


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        name = '.'.join(rel.parts)
        out[name.removesuffix('.__init__')] = path
    return out


def _imports(path: pathlib.Path, module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, names, line) of every gear_dynamics import, at any depth."""
    out = []
    package = module if path.name == '__init__.py' else module.rsplit('.', 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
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
        assert _layer(module) not in (None, -1), f'{module} is in no layer of {LAYERS}'


def test_imports_run_downwards_only():
    wrong = []
    for module, path in _modules().items():
        mine = _layer(module)
        for target, names, line in _imports(path, module):
            theirs = _layer(target)
            if theirs is None:
                # The package root: only its version (never the layers through it).
                if any(n != '__version__' for n in names):
                    theirs = max(_layer(f'{target}.{n}') or 0 for n in names)
                else:
                    continue
            if theirs > (-1 if mine is None else mine):   # the root imports no layer
                wrong.append(f'{path.relative_to(ROOT)}:{line} imports {target} {names}')
    assert not wrong, '\n'.join(wrong)


def test_no_module_imports_another_modules_private_names():
    wrong = []
    for module, path in _modules().items():
        for target, names, line in _imports(path, module):
            private = [n for n in names if n.startswith('_') and n != '__version__']
            if target != module and private:
                wrong.append(f'{path.relative_to(ROOT)}:{line}: {private} from {target}')
            if any(part.startswith('_') for part in target.split('.')[1:]):
                wrong.append(f'{path.relative_to(ROOT)}:{line}: private module {target}')
    assert not wrong, '\n'.join(wrong)


@pytest.mark.parametrize('layer', ['model', 'study', 'realtime', 'bag', 'cli'])
def test_every_layer_but_ros_imports_without_rclpy(layer, tmp_path):
    modules = [m for m in _modules()
               if _layer(m) == LAYERS.index(layer) and not m.endswith('__main__')]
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
