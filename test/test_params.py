"""The parameter spec: every rejection names the parameter; params files; config/ is valid."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import CONTROLLER, NODE_SPECS, SIM_PLATFORM
from wheelchair_control.core.params import (flatten, params_for_node, read_params_file,
                                            unflatten, write_params_file)
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario

CONFIG = Path(__file__).resolve().parent.parent / 'config'


@pytest.mark.parametrize('name,value,words', [
    ('geometry.a_m', 0.0, ['geometry.a_m', 'minimum']),
    ('geometry.a_m', -0.25, ['geometry.a_m', 'minimum']),
    ('itc.k_x', -1.0, ['itc.k_x', 'minimum']),
    ('itc.k_y', -0.5, ['itc.k_y', 'minimum']),
    ('ktc.k_theta', -1.0, ['ktc.k_theta', 'minimum']),
    ('mrac.linear.gamma', -1.0, ['mrac.linear.gamma', 'minimum']),
    ('mrac.linear.lambda', 0.0, ['mrac.linear.lambda', 'minimum']),
    ('itc.k_x', math.nan, ['itc.k_x', 'finite']),
    ('itc.k_x', math.inf, ['itc.k_x', 'finite']),
    ('itc.k_x', 'fast', ['itc.k_x', 'number']),
    ('itc.k_x', True, ['itc.k_x', 'number']),
    ('controller_type', 'pid', ['controller_type', 'itc, ktc']),
    ('bias_estimator.enabled', 'yes', ['bias_estimator.enabled', 'true or false']),
    ('itc.theta_init', [1.0, 0.0], ['itc.theta_init', '4 elements']),
    ('input_timeout_s', 0.0, ['input_timeout_s', 'minimum']),
    ('limits.linear.max_acceleration', 1e6, ['limits.linear.max_acceleration', 'maximum']),
])
def test_invalid_values_are_rejected_naming_the_parameter_and_bound(name, value, words):
    with pytest.raises(ConfigError) as info:
        CONTROLLER.resolve({name: value})
    for word in words:
        assert word in str(info.value)


@pytest.mark.parametrize('values,words', [
    # dt v_max / a too large: the sampled loop diverges
    ({'control_period_s': 0.2, 'limits.linear.max_velocity': 2.0},
     ['limits.linear.max_velocity', 'dt v_max / a']),
    ({'geometry.a_m': 0.05}, ['limits.linear.max_velocity', 'geometry.a_m']),
    ({'limits.linear.min_velocity': -2.0, 'reverse.offset_m': 0.1},
     ['limits.linear.min_velocity', 'reverse.offset_m']),
    # gains past the sampled-loop limits
    ({'itc.k_x': 25.0}, ['itc.k_x', 'k_x dt']),
    ({'ktc.k_x': 25.0}, ['ktc.k_x', 'k_x dt']),
    ({'itc.k_y': 60.0}, ['itc.k_y', 'a k_y dt']),
    ({'itc.k_x': 0.0}, ['itc.k_x', '> 0']),
    ({'mrac.theta_min': [1.0, 0.0], 'mrac.theta_max': [0.5, 1.0]}, ['mrac.theta_min']),
])
def test_combinations_the_sampled_loop_cannot_run_are_rejected(values, words):
    with pytest.raises(ConfigError) as info:
        CONTROLLER.resolve(values)
    for word in words:
        assert word in str(info.value)


def test_high_gains_are_fine_at_a_faster_rate():
    values = CONTROLLER.resolve({'itc.k_x': 25.0, 'control_period_s': 0.01})
    assert values['itc.k_x'] == 25.0


def test_unknown_parameters_are_rejected_but_ros_builtins_pass():
    with pytest.raises(ConfigError, match='unknown parameter .itc.kx.'):
        CONTROLLER.resolve({'itc.kx': 1.0})
    assert CONTROLLER.resolve({'use_sim_time': True})['itc.k_x'] == 1.0


def test_integers_are_accepted_for_doubles_and_become_floats():
    values = SIM_PLATFORM.resolve({'paper.k_v': 1, 'seed': 3})
    assert isinstance(values['paper.k_v'], float) and values['seed'] == 3
    with pytest.raises(ConfigError, match='seed.*integer'):
        SIM_PLATFORM.resolve({'seed': 1.5})


def test_params_file_round_trip(tmp_path):
    path = tmp_path / 'p.yaml'
    write_params_file(path, {'controller': {'itc.k_x': 2.0, 'limits.linear.max_velocity': 1.0},
                             'sim_platform': {'seed': 4}}, header='tuned\nby a test')
    text = path.read_text()
    assert text.startswith('# tuned\n')
    assert 'ros__parameters' in text and 'k_x: 2.0' in text
    assert params_for_node([path], 'controller') == {'itc.k_x': 2.0,
                                                     'limits.linear.max_velocity': 1.0}
    assert unflatten(flatten({'a': {'b': 1, 'c': {'d': 2}}})) == {'a': {'b': 1, 'c': {'d': 2}}}


def test_wildcard_section_applies_to_every_node_then_the_node_wins(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    geometry:\n      a_m: 0.3\n'
                    'controller:\n  ros__parameters:\n    geometry:\n      a_m: 0.35\n')
    assert params_for_node([path], 'sim_platform') == {'geometry.a_m': 0.3}
    assert params_for_node([path], 'controller') == {'geometry.a_m': 0.35}


@pytest.mark.parametrize('text,words', [
    ('controller: [1, 2', ['not valid YAML']),
    ('- 1\n- 2\n', ['must map node names']),
    ('controller:\n  k_x: 1.0\n', ['controller', 'ros__parameters']),
    ('controller:\n  ros__parameters: 3\n', ['must be a map']),
])
def test_malformed_params_files_give_one_line_reasons(tmp_path, text, words):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        read_params_file(path)
    assert '\n' not in str(info.value)
    for word in words:
        assert word in str(info.value)


def test_missing_params_file(tmp_path):
    with pytest.raises(ConfigError, match='cannot read params file'):
        read_params_file(tmp_path / 'none.yaml')


def test_geometry_must_agree_between_nodes(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('controller:\n  ros__parameters:\n    geometry:\n      a_m: 0.3\n')
    with pytest.raises(ConfigError, match='geometry.a_m.*differs'):
        resolve_scenario(get_scenario('paper-table1'), [path])


def test_every_spec_has_units_or_is_dimensionless_and_a_description():
    for spec in NODE_SPECS.values():
        for p in spec.params:
            assert p.description, p.name
            if p.type == 'double':
                assert p.min_value is not None and p.max_value is not None, p.name


def config_files():
    return sorted(CONFIG.glob('*.yaml'))


def test_config_directory_holds_params_files():
    names = {p.name for p in config_files()}
    for node in ('controller', 'trajectory_publisher', 'sim_platform'):
        assert f'{node}.yaml' in names
        assert f'{node}_chair.yaml' in names


@pytest.mark.parametrize('path', config_files(), ids=lambda p: p.name)
def test_config_files_validate_against_the_specs(path):
    content = read_params_file(path)
    for node, values in content.items():
        if node in NODE_SPECS:
            NODE_SPECS[node].resolve(values)


def test_simulation_config_files_hold_the_papers_section_4_1_values():
    controller = CONTROLLER.resolve(params_for_node([CONFIG / 'controller.yaml'], 'controller'))
    assert controller['geometry.a_m'] == 0.25
    assert (controller['itc.k_x'], controller['itc.k_y']) == (1.0, 1.0)
    assert (controller['ktc.k_x'], controller['ktc.k_y'], controller['ktc.k_theta']) == (1, 1, 1)
    assert controller['itc.theta_init'] == [1.0, 0.0, 1.0, 0.0]
    assert controller['ktc.theta_init'] == [1.0, 1.0, 1.0, 1.0]
    assert (controller['bias.v_b_mps'], controller['bias.omega_b_radps']) == (0.0, 0.1)
    for axis in ('linear', 'angular'):
        assert controller[f'mrac.{axis}.lambda'] == controller[f'mrac.{axis}.gamma'] == 1.0


def test_chair_config_files_hold_table_2():
    # Table 2 where the robustness matrix kept it; ITC's gains, theta(0), the bias estimator
    # and the MRAC mode are the matrix's (README "On the chair", test_chair_files.py)
    controller = CONTROLLER.resolve(params_for_node([CONFIG / 'controller_chair.yaml'],
                                                    'controller'))
    assert controller['geometry.a_m'] == 0.25
    for axis in ('linear', 'angular'):
        assert controller[f'mrac.{axis}.lambda'] == controller[f'mrac.{axis}.gamma'] == 1.0
    assert (controller['ktc.k_x'], controller['ktc.k_y'], controller['ktc.k_theta']) == (1, 1, 1)
    assert (controller['bias.v_b_mps'], controller['bias.omega_b_radps']) == (0.01, 0.11)
