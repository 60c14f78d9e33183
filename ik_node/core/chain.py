"""
Serial kinematic chains: joints with fixed origins, unit axes and limits, plus a tool.

Frames follow URDF: ``child = parent @ origin @ motion(q)``, with ``origin`` a fixed
homogeneous transform (xyz + rpy) and ``motion`` a rotation about, or a translation
along, the joint axis. Fixed joints are folded into the origin of the next movable joint
(or into the tool transform after the last one), so a chain holds movable joints only.
"""

from dataclasses import dataclass
import math

from ik_node.core.errors import ChainError
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, MAX_JOINTS, shorten
import numpy as np

__all__ = ['Chain', 'JOINT_TYPES', 'Joint', 'link_vector_chain', 'planar_chain', 'translation']

JOINT_TYPES = ('revolute', 'continuous', 'prismatic')


def translation(x, y, z):
    """
    Return the homogeneous transform of a pure translation.

    :param x: offset along x in [m]
    :param y: offset along y in [m]
    :param z: offset along z in [m]
    :return: (4, 4) transform
    """
    transform = np.eye(4)
    transform[:3, 3] = (x, y, z)
    return transform


@dataclass(frozen=True, eq=False)
class Joint:
    """
    One movable joint of a serial chain.

    :param name: joint name, as published in ``sensor_msgs/JointState``
    :param joint_type: one of ``JOINT_TYPES``
    :param origin: (4, 4) transform from the parent frame to the joint frame at q = 0
    :param axis: (3,) unit axis in the joint frame
    :param lower: lower limit in [rad] or [m]; ``-inf`` for a continuous joint
    :param upper: upper limit in [rad] or [m]; ``inf`` for a continuous joint
    :param velocity: velocity limit in [rad/s] or [m/s] (URDF ``<limit velocity>``);
        ``nan`` when unknown
    """

    name: str
    joint_type: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.nan


class Chain:
    """
    A serial chain from a base frame to a tool frame, ready for the kinematics kernel.

    The constructor validates every joint and stores the chain as the few contiguous
    arrays the compiled kinematics kernel reads.
    """

    def __init__(self, joints, tool=None, base_frame='base_link', tip_frame='tool',
                 planar=False):
        """
        Validate the joints and build the chain.

        :param joints: sequence of ``Joint``, base to tip
        :param tool: (4, 4) transform from the last joint frame to the tool frame
        :param base_frame: name of the frame goals and answers are expressed in
        :param tip_frame: name of the tool frame
        :param planar: True when every joint moves in the base x-y plane, so goals are 2-D
        :raises ChainError: no joint or more than ``MAX_JOINTS``, a bad name, type, axis,
            origin or limit
        """
        self.joints = tuple(joints)
        if not self.joints:
            raise ChainError(f'chain {shorten(base_frame)} -> {shorten(tip_frame)} has no '
                             f'movable joint')
        if len(self.joints) > MAX_JOINTS:
            raise ChainError(f'chain {shorten(base_frame)} -> {shorten(tip_frame)} has '
                             f'{len(self.joints)} movable joints; the limit is {MAX_JOINTS}')
        self.tool = np.eye(4) if tool is None else np.asarray(tool, dtype=float)
        _check_transform(self.tool, f'tool transform of chain ending at {shorten(tip_frame)}')
        self.base_frame = base_frame
        self.tip_frame = tip_frame
        self.planar = bool(planar)
        names = [joint.name for joint in self.joints]
        if any(not isinstance(name, str) or not name for name in names):
            raise ChainError(f'joint names must be non-empty strings, got {shorten(names)}')
        if len(set(names)) != len(names):
            repeated = sorted({name for name in names if names.count(name) > 1})
            raise ChainError(f'joint names are not unique: {shorten(repeated)} repeat')
        for joint in self.joints:
            _check_joint(joint)
        self.joint_names = tuple(names)
        self.lower = np.array([joint.lower for joint in self.joints], dtype=float)
        self.upper = np.array([joint.upper for joint in self.joints], dtype=float)
        self.limited = np.isfinite(self.lower) & np.isfinite(self.upper)
        self.velocity_limits = np.array([joint.velocity for joint in self.joints], dtype=float)
        self.revolute = np.array([j.joint_type != 'prismatic' for j in self.joints])
        self._build_kernel_constants()

    def _build_kernel_constants(self):
        """Store the joints as the contiguous arrays the compiled kernel reads."""
        self.origins = np.ascontiguousarray([joint.origin for joint in self.joints], dtype=float)
        self.axes = np.ascontiguousarray([joint.axis for joint in self.joints], dtype=float)
        self.prismatic = ~self.revolute
        self.tool = np.ascontiguousarray(self.tool)
        #: (origins, axes, prismatic, tool): the chain as ``kernel`` functions take it
        self.kernel_arrays = (self.origins, self.axes, self.prismatic, self.tool)

    @property
    def dof(self):
        """Return the number of movable joints."""
        return len(self.joints)

    @property
    def goal_size(self):
        """Return the length of a position goal: 2 for planar chains, else 3."""
        return 2 if self.planar else 3

    def middle_configuration(self):
        """
        Return the middle of each joint's range, 0 for unlimited joints.

        :return: (dof,) joint positions in [rad] or [m]
        """
        lower = np.where(self.limited, self.lower, 0.0)
        return 0.5 * (lower + np.where(self.limited, self.upper, 0.0))

    def random_configurations(self, rng, count):
        """
        Draw configurations uniformly within limits; unlimited joints in [-pi, pi).

        :param rng: ``numpy.random.Generator``
        :param count: number of configurations
        :return: (count, dof) joint positions in [rad] or [m]
        """
        low = np.where(self.limited, self.lower, -math.pi)
        high = np.where(self.limited, self.upper, math.pi)
        return low + rng.random((count, self.dof)) * (high - low)

    def within_limits(self, positions, slack=1e-9):
        """
        Tell which configurations lie within every joint limit.

        :param positions: (..., dof) joint positions
        :param slack: tolerance on each limit in [rad] or [m]
        :return: (...) boolean array
        """
        q = np.asarray(positions, dtype=float)
        return np.all((q >= self.lower - slack) & (q <= self.upper + slack), axis=-1)

    def __repr__(self):
        """Return a one-line description of the chain."""
        return (f'Chain({self.base_frame!r} -> {self.tip_frame!r}, '
                f'joints={list(self.joint_names)})')


def _check_transform(transform, what):
    if transform.shape != (4, 4) or not np.all(np.isfinite(transform)):
        raise ChainError(f'{what} must be a finite 4x4 transform, got {shorten(transform)}')
    if np.max(np.abs(transform[:3, 3])) > MAX_GOAL_MAGNITUDE:
        raise ChainError(f'{what} moves {np.max(np.abs(transform[:3, 3])):g} m; offsets are '
                         f'limited to {MAX_GOAL_MAGNITUDE:g} m')


def _check_joint(joint):
    name = shorten(joint.name)
    if joint.joint_type not in JOINT_TYPES:
        raise ChainError(f'joint {name} has type {shorten(joint.joint_type)}; '
                         f'movable types are {", ".join(JOINT_TYPES)}')
    _check_transform(np.asarray(joint.origin, dtype=float), f'origin of joint {name}')
    axis = np.asarray(joint.axis, dtype=float)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or abs(np.linalg.norm(axis) - 1) > 1e-9:
        raise ChainError(f'joint {name} needs a unit axis, got {shorten(joint.axis)}')
    if math.isnan(joint.lower) or math.isnan(joint.upper):
        raise ChainError(f'joint {name} has a NaN limit: '
                         f'lower={joint.lower}, upper={joint.upper}')
    if max(abs(joint.lower), abs(joint.upper)) > MAX_GOAL_MAGNITUDE and \
            math.isfinite(joint.lower) and math.isfinite(joint.upper):
        raise ChainError(f'joint {name} has limits [{joint.lower:g}, {joint.upper:g}]; finite '
                         f'limits must be within +-{MAX_GOAL_MAGNITUDE:g}')
    if joint.lower > joint.upper:
        raise ChainError(f'joint {name} has lower limit {joint.lower} above '
                         f'upper limit {joint.upper}')


def link_vector_chain(link_vectors, joint_names=None, lower=None, upper=None,
                      base_frame='base_link', tip_frame='tool'):
    """
    Build the lecture's general planar chain from link vectors t_i = [x_i, y_i].

    Joint 1 sits at the base; joint i + 1 sits at the tip of link vector t_i expressed in
    frame i; the tool point is the tip of the last link. Every joint turns about z.

    :param link_vectors: (n, 2) link vectors in [m]
    :param joint_names: n names; default ``joint1 .. jointn``
    :param lower: n lower limits in [rad]; default unlimited
    :param upper: n upper limits in [rad]; default unlimited
    :param base_frame: name of the base frame
    :param tip_frame: name of the tool frame
    :return: planar ``Chain``
    :raises ChainError: empty, NaN or wrongly shaped vectors, names or limits
    """
    vectors = np.asarray(link_vectors, dtype=float)
    if vectors.ndim != 2 or vectors.shape[1] != 2 or len(vectors) == 0:
        raise ChainError(f'link vectors must be a non-empty list of [x, y], got '
                         f'{shorten(link_vectors)}')
    if len(vectors) > MAX_JOINTS:
        raise ChainError(f'a chain of {len(vectors)} links is over the limit of {MAX_JOINTS}')
    if not np.all(np.isfinite(vectors)) or np.max(np.abs(vectors)) > MAX_GOAL_MAGNITUDE:
        raise ChainError(f'link vectors must be finite and within +-{MAX_GOAL_MAGNITUDE:g} m, '
                         f'got {shorten(vectors.tolist())}')
    count = len(vectors)
    names = _names_or_default(joint_names, count)
    lows = _limits_or_default(lower, count, -math.inf, 'lower')
    highs = _limits_or_default(upper, count, math.inf, 'upper')
    origins = [np.eye(4)] + [translation(x, y, 0.0) for x, y in vectors[:-1]]
    joints = [
        Joint(name, 'revolute' if np.isfinite(lo) or np.isfinite(hi) else 'continuous',
              origin, np.array([0.0, 0.0, 1.0]), lo, hi)
        for name, origin, lo, hi in zip(names, origins, lows, highs)
    ]
    return Chain(joints, translation(vectors[-1, 0], vectors[-1, 1], 0.0), base_frame,
                 tip_frame, planar=True)


def planar_chain(link_lengths, joint_names=None, lower=None, upper=None,
                 base_frame='base_link', tip_frame='tool'):
    """
    Build the lecture's planar chain: link i of length l_i along the x axis of frame i.

    :param link_lengths: n link lengths in [m], each finite and >= 0
    :param joint_names: n names; default ``joint1 .. jointn``
    :param lower: n lower limits in [rad]; default unlimited
    :param upper: n upper limits in [rad]; default unlimited
    :param base_frame: name of the base frame
    :param tip_frame: name of the tool frame
    :return: planar ``Chain``
    :raises ChainError: empty, NaN or negative lengths, bad names or limits
    """
    lengths = np.asarray(link_lengths, dtype=float).reshape(-1)
    if len(lengths) == 0:
        raise ChainError('link_lengths is empty: a planar chain needs at least one link')
    if len(lengths) > MAX_JOINTS:
        raise ChainError(f'link_lengths has {len(lengths)} links; the limit is {MAX_JOINTS}')
    if not np.all(np.isfinite(lengths)) or np.any(lengths < 0.0) or \
            np.max(lengths) > MAX_GOAL_MAGNITUDE:
        raise ChainError(f'link lengths must be finite, >= 0 m and <= {MAX_GOAL_MAGNITUDE:g} m, '
                         f'got {shorten(lengths.tolist())}')
    vectors = np.stack([lengths, np.zeros_like(lengths)], axis=1)
    return link_vector_chain(vectors, joint_names, lower, upper, base_frame, tip_frame)


def _names_or_default(joint_names, count):
    if joint_names is None or len(joint_names) == 0:
        return [f'joint{i + 1}' for i in range(count)]
    names = list(joint_names)
    if len(names) != count:
        raise ChainError(f'{count} links need {count} joint names, got {len(names)}: '
                         f'{shorten(names)}')
    if any(not isinstance(name, str) or not name for name in names):
        raise ChainError(f'joint names must be non-empty strings, got {shorten(names)}')
    return names


def _limits_or_default(limits, count, default, which):
    if limits is None or len(limits) == 0:
        return [default] * count
    values = [float(value) for value in limits]
    if len(values) != count:
        raise ChainError(f'{count} joints need {count} {which} limits, got {len(values)}')
    return values
