"""
The layers' import rules.

The algorithm layers import with rclpy and every message package blocked, and no two modules
of the package import each other, directly or round a cycle.  Every package is in one layer:
ROS-free or a node layer (``nodes``, and ``faults`` over it); the others import a node layer
only inside a function, and ``nodes`` never imports ``faults``.
"""

from __future__ import annotations

import ast
from pathlib import Path
import pkgutil
import subprocess
import sys
import textwrap
from typing import Iterable, Iterator

import wheelchair_control

ROS_FREE_LAYERS = ('core', 'can', 'offline', 'cli', 'chain')
#: The node layers: their modules may import rclpy and the message packages.  ``faults`` (the
#: fault campaign) runs over ``nodes``, never the other way round.
NODE_LAYERS = ('nodes', 'faults')

BLOCKER = r"""
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top in ('rclpy', 'rosidl_runtime_py', 'rosgraph_msgs', 'builtin_interfaces') \
                or top.endswith('_msgs') or top.endswith('_srvs') or top.endswith('_interfaces'):
            raise ImportError(f'blocked: {name} (the algorithm layer must not import ROS)')
        return None

sys.meta_path.insert(0, Block())
import importlib
for name in sys.argv[1:]:
    importlib.import_module(name)
leaked = [m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.endswith('_msgs')]
assert not leaked, leaked
print('ok', len(sys.argv) - 1)
"""


def algorithm_modules():
    root = Path(wheelchair_control.__file__).parent
    names = []
    for layer in ROS_FREE_LAYERS:
        package = f'wheelchair_control.{layer}'
        names.append(package)
        for info in pkgutil.walk_packages([str(root / layer)], prefix=package + '.'):
            names.append(info.name)
    return names


def test_algorithm_layers_import_without_ros():
    modules = algorithm_modules()
    assert 'wheelchair_control.core.controller' in modules
    result = subprocess.run([sys.executable, '-c', BLOCKER, *modules], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == f'ok {len(modules)}'


def test_the_blocker_really_blocks():
    result = subprocess.run([sys.executable, '-c', BLOCKER, 'rclpy'], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode != 0 and 'blocked: rclpy' in result.stderr


# -- import cycles

PACKAGE_ROOT = Path(wheelchair_control.__file__).parent


def package_modules() -> dict[str, Path]:
    """Return every module of the package (``__init__`` as the package's name) and its file."""
    modules = {}
    for path in sorted(PACKAGE_ROOT.rglob('*.py')):
        parts = list(path.relative_to(PACKAGE_ROOT.parent).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts.pop()
        modules['.'.join(parts)] = path
    return modules


def imported_names(module: str, source: str, is_package: bool = False) -> set[str]:
    """
    Return the absolute names ``source`` imports, wherever the statement is.

    Every ``import`` and ``from ... import`` counts: at module level, inside functions and
    under ``if TYPE_CHECKING:``.  ``from a import b`` gives ``a`` and ``a.b`` (``b`` may be a
    submodule); relative imports are resolved against ``module``.
    """
    return _names_imported_by(module, ast.walk(ast.parse(source)), is_package)


def import_time_names(module: str, source: str, is_package: bool = False) -> set[str]:
    """
    Return the absolute names ``source`` imports when it is imported.

    As :func:`imported_names`, without the imports inside functions (an import under a
    module-level ``if TYPE_CHECKING:`` still counts).
    """
    return _names_imported_by(module, _outside_functions(ast.parse(source)), is_package)


def _outside_functions(node: ast.AST) -> Iterator[ast.AST]:
    """Yield ``node`` and every node under it except the functions (and what they hold)."""
    yield node
    for child in ast.iter_child_nodes(node):
        if not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            yield from _outside_functions(child)


def _names_imported_by(module: str, nodes: Iterable[ast.AST], is_package: bool) -> set[str]:
    """Return the absolute names the import statements among ``nodes`` import."""
    names = set()
    package = module if is_package else module.rpartition('.')[0]
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = '.'.join([*anchor, base] if base else anchor)
            names.add(base)
            names.update(f'{base}.{alias.name}' for alias in node.names if alias.name != '*')
    return names


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Return, per package module, the package modules it imports (a name's longest match)."""
    graph = {}
    for module, path in modules.items():
        targets = set()
        for name in imported_names(module, path.read_text(encoding='utf-8'),
                                   path.name == '__init__.py'):
            while name and name not in modules:
                name = name.rpartition('.')[0]
            if name and name != module:
                targets.add(name)
        graph[module] = targets
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected groups of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(groups)


def test_no_import_cycle_between_package_modules():
    modules = package_modules()
    assert 'wheelchair_control.nodes.bringup' in modules
    graph = import_graph(modules)
    assert 'wheelchair_control.nodes.sim_can' in graph['wheelchair_control.nodes.bringup']
    cycles = import_cycles(graph)
    assert not cycles, 'import cycles (each group imports itself round a loop):\n' + '\n'.join(
        ' <-> '.join(group) for group in cycles)


def test_every_package_is_in_one_layer():
    packages = {path.parent.name for path in PACKAGE_ROOT.glob('*/__init__.py')}
    assert not set(ROS_FREE_LAYERS) & set(NODE_LAYERS)
    assert packages == set(ROS_FREE_LAYERS) | set(NODE_LAYERS)


def _in_layers(name: str, layers: tuple[str, ...]) -> bool:
    return any(name == f'wheelchair_control.{layer}'
               or name.startswith(f'wheelchair_control.{layer}.') for layer in layers)


def test_node_layers_are_imported_by_the_others_only_inside_functions():
    eager = []
    for module, path in package_modules().items():
        if _in_layers(module, NODE_LAYERS):
            continue
        for name in import_time_names(module, path.read_text(encoding='utf-8'),
                                      path.name == '__init__.py'):
            if _in_layers(name, NODE_LAYERS):
                eager.append(f'{module}: {name}')
    assert not eager, 'node layers imported at import time:\n' + '\n'.join(sorted(eager))
    # the front end of the campaign does import it, inside its functions
    cli = PACKAGE_ROOT / 'cli' / 'faults.py'
    lazy = imported_names('wheelchair_control.cli.faults', cli.read_text(encoding='utf-8'))
    assert {'wheelchair_control.faults.runner', 'wheelchair_control.faults.deployment'} <= lazy


def test_nodes_never_import_the_fault_campaign():
    graph = import_graph(package_modules())
    back = [f'{module} -> {target}' for module, targets in graph.items()
            if _in_layers(module, ('nodes',)) for target in targets
            if _in_layers(target, ('faults',))]
    assert not back, back


def test_function_level_type_checking_and_relative_imports_are_seen():
    source = textwrap.dedent("""
        from typing import TYPE_CHECKING
        from . import sibling
        from ..core import params

        if TYPE_CHECKING:
            from pkg.nodes.bringup import Bringup

        def build():
            import pkg.can.drive
            from pkg.nodes.backend import config_dir
    """)
    names = imported_names('pkg.nodes.sim_can', source)
    assert {'pkg.nodes.sibling', 'pkg.core.params', 'pkg.nodes.bringup', 'pkg.can.drive',
            'pkg.nodes.backend'} <= names
    assert 'pkg.nodes.backend.config_dir' in names        # resolved to its module later
    assert import_time_names('pkg.nodes.sim_can', source) == {
        'typing', 'typing.TYPE_CHECKING', 'pkg.nodes', 'pkg.nodes.sibling', 'pkg.core',
        'pkg.core.params', 'pkg.nodes.bringup', 'pkg.nodes.bringup.Bringup'}


def test_a_cycle_is_found_and_named():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}, 'e': set()}
    assert import_cycles(graph) == [['a', 'b', 'c']]
    assert import_cycles({'a': {'b'}, 'b': set()}) == []
