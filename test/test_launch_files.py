"""
The launch files, read as Python source (``launch`` and ``launch_ros`` are not on PyPI).

What ``ros2 launch ... --show-args`` would list is checked from the ``DeclareLaunchArgument``
calls: the arguments a chair needs, each with a description, params-file defaults that exist in
``config/``; every ``LaunchConfiguration`` used is declared and every executable is installed.
Not covered here: evaluating the descriptions (``launch`` itself), e.g. the CAN overrides.
"""

from __future__ import annotations

import ast
from pathlib import Path
import re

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
    assert len(reads) == 6, reads  # three nodes, in their processes or in one
    for argument, node in reads:
        files = [_string(n) for n in ast.walk(_keyword(declared[argument], 'default_value'))
                 if _string(n)]
        assert params_for_node([REPO / 'config' / files[-1]], node), (argument, node)
