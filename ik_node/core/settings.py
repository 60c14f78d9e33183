"""Validated, immutable settings of the solver and of Cartesian paths: plain values, no ROS."""

from dataclasses import dataclass, fields
import math

from ik_node.core.errors import SettingsError

__all__ = ['METHODS', 'PathSettings', 'PREFERENCES', 'SolverSettings']

#: The Jacobian inverses the Newton step can use, by name.
METHODS = ('lm', 'dls', 'pinv', 'svd', 'transpose')
#: Which answer of a goal a solve returns, by name, with the measure each reports.
PREFERENCES = {'first': 'joint_change', 'nearest': 'joint_change', 'centered': 'limit_margin',
               'manipulability': 'manipulability'}


class _Settings:
    """What both kinds of settings share."""

    @classmethod
    def field_names(cls):
        """Return the names of every setting."""
        return tuple(field.name for field in fields(cls))


@dataclass(frozen=True)
class SolverSettings(_Settings):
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
    :param max_restarts: restarts after an attempt stalls or runs out of iterations:
        from the middle of the joint ranges, then from random in-limit configurations
    :param timeout: time budget of one solve in [s]; a batch gets this per goal
    :param random_seed: seed of the restart configurations, so results are reproducible
    :param respect_limits: keep every iterate, hence every answer, within joint limits
    :param prefer: which answer, one of ``PREFERENCES``: ``nearest`` the smallest largest
        joint change from the seed; ``centered`` the farthest from the joint limits;
        ``manipulability`` the largest sqrt(det(J J^T)); ``first`` the first met (fastest)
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
    prefer: str = 'nearest'

    def __post_init__(self):
        """Check every value; raise ``SettingsError`` naming the first bad one."""
        if self.method not in METHODS:
            raise SettingsError(f'unknown method {self.method!r}; valid methods are: '
                                f'{", ".join(METHODS)}')
        if self.prefer not in PREFERENCES:
            raise SettingsError(f'unknown prefer {self.prefer!r}; valid preferences are: '
                                f'{", ".join(PREFERENCES)}')
        for name in ('position_tolerance', 'orientation_tolerance', 'orientation_weight',
                     'max_joint_step', 'timeout', 'damping'):
            _require_positive(name, getattr(self, name))
        _require_non_negative('singular_value_cutoff', self.singular_value_cutoff)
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


@dataclass(frozen=True)
class PathSettings(_Settings):
    """
    Settings of a Cartesian path solve, validated on construction.

    :param max_step: largest distance between consecutive tool positions, in [m]
    :param max_rotation_step: largest rotation between consecutive tool orientations, in
        [rad] (pose paths)
    :param jump_threshold: largest change of a revolute joint between points, in [rad]
    :param prismatic_jump_threshold: largest change of a prismatic joint, in [m]
    :param jump_factor: MoveIt's relative threshold: cut before the first step longer
        than this times the mean step (a step's length is the sum of its joint
        changes); 0 for none
    :param max_velocity: velocity limit of joints whose URDF gives none (planar chains),
        in [rad/s] or [m/s]
    :param max_acceleration: acceleration limit of every joint, in [rad/s^2] or [m/s^2]
    :param max_accelerations: acceleration limit of each joint, in chain order; empty for
        ``max_acceleration`` everywhere
    :param max_jerk: jerk limit of every joint, in [rad/s^3] or [m/s^3]; 0 for none
    :param velocity_scaling: fraction of the velocity limits the trajectory may use
    :param acceleration_scaling: fraction of the acceleration limit it may use
    :param timeout: time budget of the whole path solve, in [s]
    """

    max_step: float = 0.005
    max_rotation_step: float = 0.05
    jump_threshold: float = 0.2
    prismatic_jump_threshold: float = 0.05
    jump_factor: float = 0.0
    max_velocity: float = 1.0
    max_acceleration: float = 2.0
    velocity_scaling: float = 1.0
    acceleration_scaling: float = 1.0
    timeout: float = 1.0
    max_accelerations: tuple = ()
    max_jerk: float = 0.0

    def __post_init__(self):
        """Check every value; raise ``SettingsError`` naming the first bad one."""
        object.__setattr__(self, 'max_accelerations', tuple(self.max_accelerations))
        for name in self.field_names():
            if name in ('jump_factor', 'max_jerk'):
                _require_non_negative(name, getattr(self, name))
            elif name == 'max_accelerations':
                for value in self.max_accelerations:
                    _require_positive(name, value)
            else:
                _require_positive(name, getattr(self, name))
        for name in ('velocity_scaling', 'acceleration_scaling'):
            if getattr(self, name) > 1.0:
                raise SettingsError(f'{name} must be within (0, 1], got {getattr(self, name)!r}')


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _require_positive(name, value):
    if not _is_number(value) or not math.isfinite(value) or value <= 0.0:
        raise SettingsError(f'{name} must be a finite number > 0, got {value!r}')


def _require_non_negative(name, value):
    if not _is_number(value) or not math.isfinite(value) or value < 0.0:
        raise SettingsError(f'{name} must be a finite number >= 0, got {value!r}')
