"""
The launch files, read as Python source (``launch`` and ``launch_ros`` are not on PyPI).

What ``ros2 launch ... --show-args`` would list is checked from the ``DeclareLaunchArgument``
calls: the arguments a chair needs, each with a description, params-file defaults that exist in
``config/``; every ``LaunchConfiguration`` used is declared and every executable is installed.
The chair launch's own function is also run, on stand-ins for the few ``launch`` and
``launch_ros`` names it uses (what the nodes would be given, not how ``launch`` runs them).
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path
import re
import sys
import types
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch'
#: What each launch file must let its user set.
REQUIRED_ARGUMENTS = {
    'chair.launch.py': {'namespace', 'use_sim_time', 'controller_params_file',
                        'trajectory_params_file', 'can_bridge_params_file', 'can_interface',
                        'can_channel', 'pose_topic', 'single_process'},
    'sim.launch.py': {'use_sim_time', 'controller_params_file', 'trajectory_params_file',
                      'platform_params_file'},
}


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name) and node.func.id == name]


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((kw.value for kw in call.keywords if kw.arg == name), None)


def _string(node: ast.expr | None) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    return None


def _declared(tree: ast.AST) -> dict[str, ast.Call]:
    declared = {}
    for call in _calls(tree, 'DeclareLaunchArgument'):
        name = _string(call.args[0])
        assert name is not None, ast.dump(call)
        assert name not in declared, f'{name} declared twice'
        declared[name] = call
    return declared


@pytest.fixture(params=sorted(REQUIRED_ARGUMENTS))
def launch_file(request) -> tuple[str, ast.Module]:
    path = LAUNCH / request.param
    source = path.read_text(encoding='utf-8')
    compile(source, str(path), 'exec')
    return request.param, ast.parse(source)


def test_the_arguments_a_user_needs_are_declared(launch_file):
    name, tree = launch_file
    missing = REQUIRED_ARGUMENTS[name] - set(_declared(tree))
    assert not missing, f'{name} lacks {sorted(missing)}'


def test_every_argument_has_a_description_and_a_default(launch_file):
    name, tree = launch_file
    for argument, call in _declared(tree).items():
        description = _keyword(call, 'description')
        assert description is not None, f'{name}: {argument} has no description'
        text = _string(description) or ''
        assert len(text) >= 15, f'{name}: {argument} description {text!r} says too little'
        assert _keyword(call, 'default_value') is not None, f'{name}: {argument} has no default'


def test_every_launch_configuration_used_is_declared(launch_file):
    name, tree = launch_file
    used = {_string(call.args[0]) for call in _calls(tree, 'LaunchConfiguration')}
    used.discard(None)  # a name held in a variable (the chair's CAN overrides)
    assert used, name
    undeclared = used - set(_declared(tree))
    assert not undeclared, f'{name} uses undeclared {sorted(undeclared)}'


def test_params_file_defaults_exist_in_config(launch_file):
    name, tree = launch_file
    for argument, call in _declared(tree).items():
        if not argument.endswith('_params_file'):
            continue
        default = _keyword(call, 'default_value')
        files = [_string(node) for node in ast.walk(default) if _string(node)]
        assert files and files[-1].endswith('.yaml'), f'{name}: {argument}'
        assert (REPO / 'config' / files[-1]).is_file(), f'{name}: {argument} -> {files[-1]}'


def test_every_node_executable_is_installed(launch_file):
    name, tree = launch_file
    scripts = set(re.findall(r"'([\w-]+) = wheelchair_control\.",
                             (REPO / 'setup.py').read_text(encoding='utf-8')))
    executables = {_string(_keyword(call, 'executable')) for call in _calls(tree, 'Node')}
    assert executables and executables <= scripts, f'{name}: {executables - scripts}'


def test_the_chair_can_arguments_override_only_when_given():
    # empty can_interface / can_channel mean "the params file's": the default must be empty
    tree = ast.parse((LAUNCH / 'chair.launch.py').read_text(encoding='utf-8'))
    declared = _declared(tree)
    for argument in ('can_interface', 'can_channel'):
        assert _string(_keyword(declared[argument], 'default_value')) == ''
    assert _string(_keyword(declared['use_sim_time'], 'default_value')) == 'false'


def test_the_chair_params_files_hold_parameters_for_their_nodes():
    # the chair launch reads each file for its node (namespaces: a bare key matches no node)
    from wheelchair_control.core.params import params_for_node
    tree = ast.parse((LAUNCH / 'chair.launch.py').read_text(encoding='utf-8'))
    declared = _declared(tree)
    reads = [(_string(call.args[1]), _string(call.args[2]))
             for call in _calls(tree, '_file_params')]
    assert len(reads) == 3, reads  # three nodes, in their processes or in one
    for argument, node in reads:
        files = [_string(n) for n in ast.walk(_keyword(declared[argument], 'default_value'))
                 if _string(n)]
        assert params_for_node([REPO / 'config' / files[-1]], node), (argument, node)


class _Context:
    """A stand-in for launch's LaunchContext: the launch arguments' values."""

    def __init__(self, values: dict[str, str]) -> None:
        self.values = values


class _Configuration:
    """A stand-in for launch's LaunchConfiguration: a launch argument by name."""

    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: _Context) -> str:
        return context.values[self.name]


class _Recorded:
    """A stand-in for an action or a description: what it was given."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


def _chair_launch(monkeypatch):
    """Import launch/chair.launch.py with stand-ins for launch, launch_ros and the share dir."""
    modules = {
        'launch': {'LaunchContext': _Context, 'LaunchDescription': _Recorded},
        'launch.actions': {'DeclareLaunchArgument': _Recorded, 'OpaqueFunction': _Recorded},
        'launch.substitutions': {'LaunchConfiguration': _Configuration},
        'launch_ros': {}, 'launch_ros.actions': {'Node': _Recorded},
        'launch_ros.parameter_descriptions': {'ParameterValue': _Recorded},
        'ament_index_python': {},
        'ament_index_python.packages': {'get_package_share_directory': lambda _: str(REPO)},
    }
    for name, attributes in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('chair_launch', LAUNCH / 'chair.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run_chair_launch(monkeypatch, **arguments: str) -> list[_Recorded]:
    """Return the Node actions of the chair launch for these launch arguments."""
    module = _chair_launch(monkeypatch)
    description = module.generate_launch_description()
    actions = description.args[0]
    values = {a.args[0]: a.kwargs['default_value'] for a in actions if a.args}
    values.update(arguments)
    [opaque] = [a for a in actions if 'function' in a.kwargs]
    return opaque.kwargs['function'](_Context(values))


def test_the_chair_launch_gives_each_node_its_files_parameters(monkeypatch):
    from wheelchair_control.core.params import params_for_node
    nodes = {n.kwargs['name']: n for n in _run_chair_launch(monkeypatch, can_channel='can1')}
    assert set(nodes) == {'can_bridge', 'controller', 'trajectory_publisher'}
    bridge = nodes['can_bridge'].kwargs['parameters']
    assert bridge[0] == params_for_node([REPO / 'config' / 'can_bridge.yaml'], 'can_bridge')
    assert bridge[-1] == {'can.channel': 'can1'}  # given: overrides the file
    controller = nodes['controller'].kwargs['parameters'][0]
    assert controller['limits.linear.max_jerk'] == bridge[0]['limits.linear.x.max_jerk'] == 5.0


def test_the_chair_launch_in_one_process_writes_the_fully_qualified_names(monkeypatch):
    from wheelchair_control.core.params import read_params_file
    [node] = _run_chair_launch(monkeypatch, single_process='true', namespace='chair')
    assert node.kwargs['executable'] == 'chair_stack'
    path = Path(node.kwargs['parameters'][0])
    try:
        written, text = read_params_file(path), path.read_text(encoding='utf-8')
    finally:
        path.unlink()
    # read_params_file drops the leading '/', as ROS matches it
    assert set(written) == {'chair/can_bridge', 'chair/controller', 'chair/trajectory_publisher'}
    assert text.startswith('/chair/')


@pytest.mark.parametrize('single_process', ['false', 'true'])
def test_the_chair_launch_refuses_a_controller_whose_jerk_limit_is_not_the_bridges(
        monkeypatch, tmp_path, single_process):
    from wheelchair_control.core.errors import ConfigError
    text = (REPO / 'config' / 'controller_chair.yaml').read_text(encoding='utf-8')
    assert text.count('max_jerk: 5.0') == 1
    controller = tmp_path / 'controller.yaml'
    controller.write_text(text.replace('max_jerk: 5.0', 'max_jerk: 2.0'), encoding='utf-8')
    with pytest.raises(ConfigError, match=r"'limits\.linear\.max_jerk' of the controller \(2\)"):
        _run_chair_launch(monkeypatch, controller_params_file=str(controller),
                          single_process=single_process)
