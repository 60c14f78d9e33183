"""Solver settings: defaults are valid, every bad value is named."""

from ik_node.core import METHODS, SettingsError, SolverSettings
import pytest


def test_defaults_are_valid_and_lm_is_the_default():
    settings = SolverSettings()
    assert settings.method == 'lm'
    assert set(SolverSettings.field_names()) >= {'method', 'position_tolerance', 'timeout'}


def test_unknown_method_lists_the_valid_ones():
    with pytest.raises(SettingsError) as error:
        SolverSettings(method='newton')
    assert "'newton'" in str(error.value)
    for method in METHODS:
        assert method in str(error.value)


@pytest.mark.parametrize('name, value', [
    ('position_tolerance', 0.0), ('position_tolerance', -1e-3),
    ('orientation_tolerance', float('nan')), ('timeout', 0.0), ('max_joint_step', -1.0),
    ('damping', 0.0), ('orientation_weight', float('inf')), ('singular_value_cutoff', 1.5),
    ('singular_value_cutoff', -0.1), ('max_iterations', 0), ('max_iterations', 2.5),
    ('max_restarts', -1), ('random_seed', -3), ('respect_limits', 'yes'),
    ('position_tolerance', True),
])
def test_bad_values_are_named(name, value):
    with pytest.raises(SettingsError, match=name):
        SolverSettings(**{name: value})
