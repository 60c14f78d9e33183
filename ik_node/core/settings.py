"""Validated, immutable solver settings: plain values, no ROS."""

from dataclasses import dataclass, fields
import math

from ik_node.core.errors import SettingsError

__all__ = ['METHODS', 'SolverSettings']

#: The Jacobian inverses the Newton step can use, by name.
METHODS = ('lm', 'dls', 'pinv', 'svd', 'transpose')


@dataclass(frozen=True)
class SolverSettings:
    """
    Settings of the Newton IK solver, validated on construction.

    :param method: Jacobian inverse, one of ``METHODS``
    :param position_tolerance: converged when the position error is below this, in [m]
    :param orientation_tolerance: converged when the orientation error is below this, in
        [rad] (pose goals only)
    :param orientation_weight: weight of orientation error against position error in the
        Newton residual, in [m/rad]
    :param max_iterations: Newton iterations per attempt; each restart has a fresh budget
    :param damping: ``dls``: the damping lambda of J^T (J J^T + lambda^2 I)^-1, in [m];
        ``lm``: lambda^2 = E / 10 + damping^2, with E = |e|^2 / 2 the weighted error
    :param singular_value_cutoff: ``svd``: singular values below this fraction of the
        largest are dropped
    :param max_joint_step: largest change of any joint in one iteration, in [rad] or [m];
        the whole step is scaled down to respect it
    :param max_restarts: restarts from random in-limit configurations after an attempt
        stalls or runs out of iterations
    :param timeout: time budget of one solve in [s]; a batch gets this per goal
    :param random_seed: seed of the restart configurations, so results are reproducible
    :param respect_limits: keep every iterate, hence every answer, within joint limits
    """

    method: str = 'lm'
    position_tolerance: float = 1e-5
    orientation_tolerance: float = 1e-4
    orientation_weight: float = 0.5
    max_iterations: int = 100
    damping: float = 1e-3
    singular_value_cutoff: float = 1e-6
    max_joint_step: float = 1.0
    max_restarts: int = 100
    timeout: float = 0.05
    random_seed: int = 0
    respect_limits: bool = True

    def __post_init__(self):
        """Check every value; raise ``SettingsError`` naming the first bad one."""
        if self.method not in METHODS:
            raise SettingsError(f'unknown method {self.method!r}; valid methods are: '
                                f'{", ".join(METHODS)}')
        for name in ('position_tolerance', 'orientation_tolerance', 'orientation_weight',
                     'max_joint_step', 'timeout', 'damping'):
            _require_positive(name, getattr(self, name))
        value = self.singular_value_cutoff
        if not _is_number(value) or not math.isfinite(value) or value < 0.0:
            raise SettingsError(f'singular_value_cutoff must be a finite number >= 0, '
                                f'got {value!r}')
        if self.singular_value_cutoff >= 1.0:
            raise SettingsError('singular_value_cutoff must be below 1 (a fraction of the '
                                f'largest singular value), got {self.singular_value_cutoff!r}')
        for name, low in (('max_iterations', 1), ('max_restarts', 0), ('random_seed', 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise SettingsError(f'{name} must be an integer >= {low}, got {value!r}')
        if not isinstance(self.respect_limits, bool):
            raise SettingsError(f'respect_limits must be true or false, got '
                                f'{self.respect_limits!r}')

    @classmethod
    def field_names(cls):
        """Return the names of every setting."""
        return tuple(field.name for field in fields(cls))


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _require_positive(name, value):
    if not _is_number(value) or not math.isfinite(value) or value <= 0.0:
        raise SettingsError(f'{name} must be a finite number > 0, got {value!r}')
