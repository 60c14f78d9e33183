"""The parameter table and the config builder: defaults, types, files."""

from pathlib import Path

from conftest import EXAMPLES, PANDA_URDF
from ik_node.core import ChainError, SettingsError, URDFError
from ik_node.params import (build_config, defaults, ParameterError, PARAMETERS,
                            read_parameter_file, resolve_path)
import pytest


def test_defaults_build_the_lectures_planar_three_link_chain():
    config = build_config({})
    assert config.chain.planar and config.chain.dof == 3
    assert config.chain.joint_names == ('joint1', 'joint2', 'joint3')
    assert config.chain.base_frame == 'base_link'
    assert config.settings.method == 'lm'
    assert config.seed_policy == 'previous' and not config.publish_unconverged


def test_every_parameter_is_documented_with_a_description_and_typed_default():
    for spec in PARAMETERS:
        assert spec.description.endswith('.'), spec.name
        if spec.kind == 'double':
            assert isinstance(spec.default, float), spec.name
        if spec.minimum is not None:
            assert spec.minimum <= spec.default <= spec.maximum, spec.name


@pytest.mark.parametrize('name', sorted(
    p.name for p in EXAMPLES.glob('*.yaml')
    if not any(word in p.name for word in ('goal', 'path', 'objects'))))
def test_example_parameter_files_build(name):
    values = read_parameter_file(EXAMPLES / name)
    config = build_config(values, base_dir=EXAMPLES)
    assert config.chain.dof >= 3


def test_urdf_from_the_description_string():
    config = build_config({'robot_description': PANDA_URDF.read_text(),
                           'base_link': 'panda_link0', 'tip_link': 'panda_link8'})
    assert config.chain.dof == 7 and not config.chain.planar


@pytest.mark.parametrize('values, error, fragment', [
    ({'methd': 'lm'}, ParameterError, "unknown parameter 'methd'"),
    ({'timeout': 'soon'}, ParameterError, "'timeout' must be a double"),
    ({'max_iterations': 2.5}, ParameterError, "'max_iterations' must be a integer"),
    ({'position_tolerance': 5.0}, ParameterError, 'within [1e-09, 1.0] m'),
    ({'link_lengths': [1.0, float('nan')]}, ChainError, 'finite'),
    ({'method': 'newton'}, SettingsError, 'unknown method'),
    ({'robot_description': '<robot', 'tip_link': 'x'}, URDFError, 'malformed'),
    ({'robot_description': '<robot/>', 'urdf_file': 'a.urdf'}, ParameterError, 'not both'),
    ({'initial_positions': [0.0]}, ParameterError, '1 values but the chain has 3 joints'),
    ({'initial_positions': [0.0, float('nan'), 0.0]}, ParameterError, 'finite'),
    ({'joint_names': ['a', 'b']}, ChainError, '3 links need 3 joint names'),
    ({'prefer': 'closest'}, SettingsError, "unknown prefer 'closest'; valid preferences are"),
    ({'path_max_accelerations': [1.0, 2.0]}, ParameterError,
     'path_max_accelerations has 2 entries for 3 joints'),
    ({'path_max_accelerations': [1.0, -2.0, 1.0]}, SettingsError,
     'max_accelerations must be a finite number > 0'),
    ({'path_max_accelerations': [1.0, float('nan'), 1.0]}, SettingsError,
     'max_accelerations must be a finite number > 0'),
    ({'path_max_jerk': -1.0}, ParameterError, "'path_max_jerk' must be within"),
])
def test_bad_values_are_refused_with_a_reason(values, error, fragment):
    with pytest.raises(error, match=fragment.replace('[', r'\[').replace(']', r'\]')):
        build_config(values)


def test_package_paths_resolve_to_this_source_tree_without_ros(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    path = resolve_path('package://ik_node/robots/panda.urdf')
    assert path.read_text() == PANDA_URDF.read_text()
    assert resolve_path('robot.urdf', base_dir='/data') == Path('/data/robot.urdf')
    with pytest.raises(ParameterError, match="package 'other_pkg'"):
        resolve_path('package://other_pkg/x.urdf')


def test_parameter_file_sections(tmp_path):
    wildcard = tmp_path / 'w.yaml'
    wildcard.write_text('/**:\n  ros__parameters:\n    method: svd\n')
    assert read_parameter_file(wildcard) == {'method': 'svd'}
    other = tmp_path / 'o.yaml'
    other.write_text('some_node:\n  ros__parameters:\n    method: svd\n')
    with pytest.raises(ParameterError, match="no section for node 'ik_node'"):
        read_parameter_file(other)
    broken = tmp_path / 'b.yaml'
    broken.write_text('ik_node: [unclosed\n')
    with pytest.raises(ParameterError, match='not valid YAML'):
        read_parameter_file(broken)


def test_defaults_cover_every_solver_setting():
    from ik_node.core import SolverSettings
    assert set(SolverSettings.field_names()) <= set(defaults())


@pytest.mark.parametrize('name', ['planar3.yaml', 'planar10.yaml', 'panda.yaml', 'ur5.yaml'])
def test_example_files_load_with_rclpys_own_reader_as_their_declared_types(name):
    """As ros2 param load reads them: 1.0e-5 would arrive as the string '1e-05'."""
    rclpy_parameter = pytest.importorskip('rclpy.parameter')
    from rcl_interfaces.msg import ParameterType
    from ik_node.params import PARAMETERS
    kinds = {'string': ParameterType.PARAMETER_STRING, 'double': ParameterType.PARAMETER_DOUBLE,
             'integer': ParameterType.PARAMETER_INTEGER, 'bool': ParameterType.PARAMETER_BOOL,
             'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
             'string_array': ParameterType.PARAMETER_STRING_ARRAY}
    declared = {spec.name: kinds[spec.kind] for spec in PARAMETERS}
    loaded = rclpy_parameter.parameter_dict_from_yaml_file(str(EXAMPLES / name))
    assert loaded
    for key, parameter in loaded.items():
        assert parameter.value.type == declared[key], (key, parameter.value)
