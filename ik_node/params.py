"""
The one table of ik_node's parameters, and the builder that turns values into a solver.

The node declares its ROS parameters from ``PARAMETERS``, the offline command reads the
same names from a ROS 2 parameter file, and the README's table is rendered from it, so a
name, default, unit or range lives in exactly one place. ``build_config`` validates a
complete set of values and returns a ready ``Config``, or raises an ``IKError`` whose
message a person can act on; nothing here imports ROS.
"""

import array
import dataclasses
from dataclasses import dataclass
import math
import os
from pathlib import Path

from ik_node import safe_yaml
from ik_node.clouds import read_cloud_file
from ik_node.core import (Chain, chain_from_urdf, IKError, METHODS, planar_chain, Solver,
                          SolverSettings, URDFError)
from ik_node.core.cloud import Cloud
from ik_node.core.collision import (model_from_spheres, model_from_urdf, NoCollisionGeometry,
                                    read_sphere_file, standing_joints, World)
from ik_node.core.limits import MAX_FILE_BYTES, MAX_JOINTS, read_text_file, shorten
from ik_node.core.settings import PathSettings, PREFERENCES
from ik_node.obstacles import read_obstacle_file
import numpy as np

__all__ = ['build_config', 'Config', 'coupled_parameters', 'defaults', 'markdown_table',
           'PARAMETER_SECTIONS', 'parameters_page',
           'ParameterError', 'PARAMETERS', 'ParameterSpec', 'read_parameter_file',
           'resolve_path', 'SEED_POLICIES']


class ParameterError(IKError):
    """A parameter value is of the wrong type, unknown, or inconsistent with the others."""


@dataclass(frozen=True)
class ParameterSpec:
    """
    One parameter: its name, type, default, unit, range and meaning.

    :param name: parameter name
    :param kind: 'string', 'double', 'integer', 'bool', 'double_array' or 'string_array'
    :param default: default value; an empty list for an unset array
    :param unit: unit in words, '' when it has none
    :param description: what it means, for ``ros2 param describe`` and the README
    :param minimum: smallest allowed value of a scalar, inclusive
    :param maximum: largest allowed value of a scalar, inclusive
    :param node_only: True when only the node reads it (not the offline command)
    :param choices: the allowed values of a string, if it has a fixed set
    """

    name: str
    kind: str
    default: object
    unit: str
    description: str
    minimum: float = None
    maximum: float = None
    node_only: bool = False
    choices: tuple = ()


_METHOD_WORDS = ', '.join(METHODS)
#: Where the node starts each goal from; see the ``seed`` parameter.
SEED_POLICIES = ('previous', 'joint_states', 'initial')
#: What the servo publishes besides servo_state; see the ``servo_output`` parameter.
SERVO_OUTPUTS = ('command', 'trajectory', 'both')

PARAMETERS = (
    ParameterSpec('link_lengths', 'double_array', [1.0, 1.0, 1.0], 'm',
                  "Planar chain (the lecture's): one revolute joint about z per link, link i "
                  'along x of frame i. Used when neither robot_description nor urdf_file '
                  'is set.'),
    ParameterSpec('joint_names', 'string_array', [], '',
                  "Names of the planar chain's joints; empty means joint1 .. jointN."),
    ParameterSpec('lower_limits', 'double_array', [], 'rad',
                  'Lower joint limits of the planar chain; empty means unlimited.'),
    ParameterSpec('upper_limits', 'double_array', [], 'rad',
                  'Upper joint limits of the planar chain; empty means unlimited.'),
    ParameterSpec('robot_description', 'string', '', '',
                  'URDF XML of the robot; the chain runs from base_link to tip_link.'),
    ParameterSpec('urdf_file', 'string', '', '',
                  'Path of a URDF file, or package://<package>/<path>; used when '
                  'robot_description is empty.'),
    ParameterSpec('base_link', 'string', 'base_link', '',
                  "Frame goals and answers are expressed in; for URDF chains, the chain's "
                  'first link.'),
    ParameterSpec('tip_link', 'string', '', '',
                  'Tool link of a URDF chain (required there); for planar chains, the name '
                  'of the tool frame (default "tool").'),
    ParameterSpec('method', 'string', 'lm', '',
                  f'Jacobian inverse of the Newton step: {_METHOD_WORDS}.', choices=METHODS),
    ParameterSpec('position_tolerance', 'double', 1e-5, 'm',
                  'A goal is met when the tool is closer than this to it.', 1e-9, 1.0),
    ParameterSpec('orientation_tolerance', 'double', 1e-4, 'rad',
                  'Pose goals: the orientation is met when its error angle is below this.',
                  1e-9, math.pi),
    ParameterSpec('orientation_weight', 'double', 0.5, 'm/rad',
                  'Weight of orientation error against position error in the Newton step.',
                  1e-6, 100.0),
    ParameterSpec('max_iterations', 'integer', 100, '',
                  'Newton iterations per attempt; every restart gets a fresh budget.', 1, 100000),
    ParameterSpec('damping', 'double', 1e-3, 'm',
                  'dls: lambda in J^T (J J^T + lambda^2 I)^-1; lm: lambda^2 = E/10 + damping^2.',
                  1e-9, 10.0),
    ParameterSpec('singular_value_cutoff', 'double', 1e-6, '',
                  'svd: singular values below this fraction of the largest are dropped.',
                  0.0, 0.5),
    ParameterSpec('max_joint_step', 'double', 1.0, 'rad or m',
                  'Largest change of any joint in one iteration; the step is scaled to it.',
                  1e-4, 10.0),
    ParameterSpec('max_restarts', 'integer', 100, '',
                  'Restarts after a failed attempt: from the middle of the joint ranges, then '
                  'from seeded random in-limit configurations.',
                  0, 100000),
    ParameterSpec('timeout', 'double', 0.05, 's',
                  'Time budget of one solve; the best configuration so far is returned then.',
                  1e-4, 60.0),
    ParameterSpec('random_seed', 'integer', 0, '',
                  'Seed of the restart configurations: equal seeds give equal answers.',
                  0, 2 ** 31 - 1),
    ParameterSpec('respect_limits', 'bool', True, '',
                  'Keep every answer within the joint limits.'),
    ParameterSpec('prefer', 'string', 'nearest', '',
                  'Which answer of a goal: nearest (the smallest largest joint change from '
                  'the seed), centered (farthest from the joint limits), manipulability '
                  '(largest sqrt(det(J J^T))), first (the first met, fastest).',
                  choices=tuple(PREFERENCES)),
    ParameterSpec('initial_positions', 'double_array', [], 'rad or m',
                  'Seed of the first goal (and of every goal with seed initial); empty '
                  "means the middle of each joint's range."),
    ParameterSpec('seed', 'string', 'previous', '',
                  'Where each goal starts: previous (the last answer, so a stream of nearby '
                  'goals gives a continuous joint path), joint_states (the latest '
                  'sensor_msgs/JointState on joint_states, joints matched by name), or '
                  'initial (initial_positions: the answer depends on the goal alone).',
                  node_only=True, choices=SEED_POLICIES),
    ParameterSpec('publish_unconverged', 'bool', False, '',
                  'Also publish the closest configuration of goals that were not met, and '
                  'the achieved part of paths that were not.',
                  node_only=True),
    ParameterSpec('path_max_step', 'double', 0.005, 'm',
                  'Paths: largest distance between consecutive tool positions; waypoints '
                  'are interpolated linearly to it.', 1e-4, 1.0),
    ParameterSpec('path_max_rotation_step', 'double', 0.05, 'rad',
                  'Paths: largest rotation between consecutive tool orientations (slerp).',
                  1e-4, math.pi),
    ParameterSpec('path_jump_threshold', 'double', 0.2, 'rad',
                  'Paths: a revolute joint never moves more than this between points; the '
                  'path stops before a point that needs more.', 1e-4, 2 * math.pi),
    ParameterSpec('path_prismatic_jump_threshold', 'double', 0.05, 'm',
                  'Paths: the same for prismatic joints.', 1e-4, 10.0),
    ParameterSpec('path_jump_factor', 'double', 0.0, '',
                  "Paths: MoveIt's relative jump threshold: stop before the first step longer "
                  'than this times the mean step (sum of joint changes); 0 for none.',
                  0.0, 1000.0),
    ParameterSpec('path_max_velocity', 'double', 1.0, 'rad/s or m/s',
                  'Paths: velocity limit of joints whose URDF gives none (planar chains).',
                  1e-4, 100.0),
    ParameterSpec('path_max_acceleration', 'double', 2.0, 'rad/s^2 or m/s^2',
                  'Paths: acceleration limit of every joint (URDF has none).', 1e-4, 1000.0),
    ParameterSpec('path_max_accelerations', 'double_array', [], 'rad/s^2 or m/s^2',
                  'Paths: acceleration limit of each joint, in chain order; empty means '
                  'path_max_acceleration for every joint.'),
    ParameterSpec('path_max_jerk', 'double', 0.0, 'rad/s^3 or m/s^3',
                  "Paths: jerk limit of every joint on the controller's curve; 0 for none.",
                  0.0, 1e6),
    ParameterSpec('path_velocity_scaling', 'double', 1.0, '',
                  'Paths: fraction of the velocity limits the trajectory uses.', 0.001, 1.0),
    ParameterSpec('path_acceleration_scaling', 'double', 1.0, '',
                  'Paths: fraction of the acceleration limit the trajectory uses.', 0.001, 1.0),
    ParameterSpec('path_timeout', 'double', 1.0, 's',
                  'Paths: time budget of one path solve; each point also has timeout.',
                  1e-3, 600.0),
    ParameterSpec('path_positions_only', 'bool', False, '',
                  'Paths on spatial chains: follow the waypoint positions, leave the '
                  'orientation free.'),
    ParameterSpec('collision_check', 'bool', True, '',
                  'Answers must be free of self-collision and of the obstacles: on wherever '
                  "the chain has a collision model (the URDF's collision geometry, or "
                  'collision_spheres_file).'),
    ParameterSpec('collision_spheres_file', 'string', '', '',
                  'YAML file mapping link names to lists of {center: [x, y, z], radius: r} '
                  "in the link frame (cuRobo's collision_spheres); used instead of the "
                  "URDF's collision geometry. Path or package://."),
    ParameterSpec('srdf_file', 'string', '', '',
                  'SRDF whose disable_collisions pairs are never checked; empty: the '
                  'robot_description_semantic topic, if one comes. Path or package://.'),
    ParameterSpec('collision_padding', 'double', 0.0, 'm',
                  'Grows every sphere of the robot by this much; the exact check of the '
                  'meshes keeps the same margin (links nearer than twice it, or an obstacle '
                  'nearer than it, collide).', 0.0, 1.0),
    ParameterSpec('collision_objects_file', 'string', '', '',
                  'Obstacles at start-up: a visualization_msgs/MarkerArray YAML file as ros2 '
                  'topic pub takes it (CUBE, SPHERE, CYLINDER, in the base frame); the '
                  'collision_objects topic changes them. Path or package://.'),
    ParameterSpec('collision_cloud_file', 'string', '', '',
                  'A point cloud to avoid from the start: PLY, PCD (ASCII or binary) or .npy '
                  '(N x 3), in the base frame; the collision_cloud topic replaces it. Path '
                  'or package://.'),
    ParameterSpec('cloud_resolution', 'double', 0.01, 'm',
                  'Point clouds are kept as one point per voxel of this side, within reach '
                  'of the chain.', 0.002, 0.2),
    ParameterSpec('cloud_self_padding', 'double', 0.02, 'm',
                  "Points within the robot's spheres plus this, where it stands, are its "
                  'own and are removed from a cloud.', 0.0, 0.5),
    ParameterSpec('collision_cloud_timeout', 'double', 0.0, 's',
                  'A cloud from collision_cloud older than this is dropped; 0: kept until '
                  'the next.', 0.0, 3600.0, node_only=True),
    ParameterSpec('collision_cloud_required', 'bool', False, '',
                  'Refuse goals and paths (reason no_cloud) while no cloud from '
                  'collision_cloud fresher than collision_cloud_timeout (2 s when it is 0) is '
                  'in force: a robot that relies on its camera fails closed.', node_only=True),
    ParameterSpec('collision_cloud_max_rate', 'double', 0.0, 'Hz',
                  'Build clouds from collision_cloud at most this often, each time the '
                  'newest; 0: every cloud the build keeps up with.', 0.0, 1000.0,
                  node_only=True),
    ParameterSpec('publish_collision_cloud', 'bool', False, '',
                  'Show the cloud answers avoid (downsampled, the robot removed) on markers.',
                  node_only=True),
    ParameterSpec('servo_rate', 'double', 250.0, 'Hz',
                  'Servo ticks a second: servo_command and servo_state are published at this '
                  'rate once a servo command has come.', 1.0, 2000.0, node_only=True),
    ParameterSpec('servo_output', 'string', 'command', '',
                  'What the servo publishes besides servo_state: command (servo_command, '
                  'for a forward_position_controller), trajectory (servo_trajectory, for a '
                  'joint_trajectory_controller) or both.', node_only=True,
                  choices=SERVO_OUTPUTS),
    ParameterSpec('servo_velocity_scaling', 'double', 1.0, '',
                  "Servo joint speeds at most the URDF's velocity limits times this (joints "
                  'without one: path_max_velocity).', 0.01, 1.0, node_only=True),
    ParameterSpec('servo_max_acceleration', 'double', 5.0, 'rad/s^2 or m/s^2',
                  'No servo joint velocity changes faster than this.', 0.01, 1000.0,
                  node_only=True),
    ParameterSpec('servo_max_linear_speed', 'double', 0.5, 'm/s',
                  "The servoed tool's largest speed.", 0.001, 10.0, node_only=True),
    ParameterSpec('servo_max_angular_speed', 'double', 1.0, 'rad/s',
                  "The servoed tool's largest angular speed.", 0.001, 20.0, node_only=True),
    ParameterSpec('servo_joint_limit_margin', 'double', 0.05, 'rad or m',
                  'Servo positions stay this far inside the joint limits.', 0.0, 1.0,
                  node_only=True),
    ParameterSpec('servo_command_timeout', 'double', 0.1, 's',
                  'No servo command for this long: decelerate to rest and hold '
                  '(stale_command).', 0.001, 60.0, node_only=True),
    ParameterSpec('servo_collision_slowdown_distance', 'double', 0.1, 'm',
                  'Within this much tool travel of a contact, servo motion towards it slows '
                  'to zero at contact; motion away is not slowed. 0: no slowdown, only the '
                  'check of each next state.', 0.0, 2.0, node_only=True),
    ParameterSpec('servo_singularity_slowdown', 'double', 40.0, '',
                  'Above this condition number of the Jacobian, servo motion that raises it '
                  'slows down.', 1.0, 1e6, node_only=True),
    ParameterSpec('servo_singularity_halt', 'double', 80.0, '',
                  'At this condition number, servo motion that raises it stops; it must be '
                  'above servo_singularity_slowdown.', 1.0, 1e6, node_only=True),
    ParameterSpec('servo_thread_priority', 'integer', 40, '',
                  'The servo tick thread runs under SCHED_FIFO at this priority (as MoveIt '
                  "Servo's thread_priority), so that other work cannot make a tick late; "
                  'without the permission (rtprio in /etc/security/limits.conf, or '
                  'CAP_SYS_NICE) a warning and normal scheduling. 0: normal scheduling. '
                  'Taken at the first servo command.', 0, 99, node_only=True),
    ParameterSpec('publish_collision_spheres', 'bool', False, '',
                  "Show the robot's collision spheres on markers with each answer.",
                  node_only=True),
)

_BY_NAME = {spec.name: spec for spec in PARAMETERS}

# Parameters that describe one chain together: changing one alone can leave the others
# inconsistent with it (limits of another length, a URDF without its tip link).
_COUPLED = (
    ('link_lengths', 'joint_names', 'lower_limits', 'upper_limits', 'initial_positions'),
    ('robot_description', 'urdf_file', 'base_link', 'tip_link', 'initial_positions',
     'collision_spheres_file', 'srdf_file'),
)


def coupled_parameters(names):
    """
    Return the parameters that describe a chain together with any of ``names``.

    :param names: parameter names
    :return: sorted list of names, empty when none of ``names`` is coupled
    """
    names = set(names)
    return sorted({other for group in _COUPLED if names & set(group) for other in group})


def defaults():
    """Return a dict of every parameter's default value."""
    return {spec.name: spec.default for spec in PARAMETERS}


@dataclass(frozen=True, eq=False)
class Config:
    """
    Everything the node or the offline command needs, built from one set of values.

    :param values: the parameter values it was built from
    :param chain: the kinematic chain
    :param solver: a ``Solver`` bound to the chain and settings
    :param initial_positions: (dof,) seed of the first goal
    :param seed_policy: one of ``SEED_POLICIES``: where each goal starts
    :param publish_unconverged: whether unconverged answers are published
    :param path_settings: ``PathSettings`` of Cartesian paths
    :param path_positions_only: whether paths of a spatial chain follow positions only
    :param source: where the chain came from, for people ("parameters", "robot_description
        topic")
    :param collision_off: why answers are not collision-checked, '' when they are
    :param file_obstacles: {``ns/id``: ``Obstacle``} of ``collision_objects_file``
    :param standing_joints: names of the joints the chain does not move that carry
        collision geometry, whose joint_states positions place it
    :param urdf_text: the URDF the chain was read from, '' for planar chains
    """

    values: dict
    chain: Chain
    solver: Solver
    initial_positions: np.ndarray
    seed_policy: str
    publish_unconverged: bool
    path_settings: PathSettings
    path_positions_only: bool
    source: str = 'parameters'
    collision_off: str = ''
    file_obstacles: dict = None
    standing_joints: tuple = ()
    urdf_text: str = ''

    @property
    def settings(self):
        """Return the solver settings."""
        return self.solver.settings

    @property
    def collision(self):
        """Return the collision model, None when answers are not checked."""
        return self.solver.collision

    @property
    def collision_check(self):
        """Return what answers are checked against: self+world, self, or off (why)."""
        if self.collision is None:
            return f'off ({self.collision_off})'
        return 'self+world' if self.solver.world else \
            'self'

    @property
    def cloud(self):
        """Return the point cloud answers avoid (``cloud.Cloud``), or None."""
        world = self.solver.world
        return None if world is None else world.cloud

    def with_world(self, obstacles):
        """
        Return this configuration with other obstacles, and the same cloud.

        :param obstacles: {``ns/id``: ``Obstacle``}
        :raises CollisionError: more than ``MAX_OBSTACLES``
        """
        world = World(list(obstacles.values()), self.cloud)
        return dataclasses.replace(self, solver=Solver(self.chain, self.settings,
                                                       self.collision, world))

    def with_cloud(self, cloud):
        """Return this configuration with another point cloud (None: none)."""
        world = self.solver.world
        world = World((), cloud) if world is None else world.with_cloud(cloud)
        return dataclasses.replace(self, solver=Solver(self.chain, self.settings,
                                                       self.collision, world))

    def describe_collision(self):
        """Return the collision model in words, for the start-up log."""
        if self.collision is None:
            return f'collision_check: {self.collision_check}'
        model = self.collision
        world = self.solver.world
        return (f'collision_check: {self.collision_check} ({model.sphere_count} spheres on '
                f'{len(model.link_names)} links from {model.source}; '
                f'{model.describe_pairs()}; {len(world) if world else 0} obstacles)')


def build_config(values, base_dir=None, semantic=None, joint_positions=None, warn=None,
                 inform=None):
    """
    Validate a complete or partial set of parameter values and build a ``Config``.

    :param values: dict of parameter name -> value; missing names take their default
    :param base_dir: directory that relative ``urdf_file`` paths are resolved against;
        default the working directory
    :param semantic: SRDF text (the robot_description_semantic topic), used when
        ``srdf_file`` is empty
    :param joint_positions: {joint name: position} of the latest joint_states, where the
        joints the chain does not move stand
    :param warn: called with a line for each ignored SRDF pair
    :param inform: called once a second with a line saying how far the fit of a new
        robot's collision model is, while it lasts
    :return: ``Config``, its world the obstacles of ``collision_objects_file``
    :raises IKError: ``ParameterError`` for unknown names, wrong types or inconsistent
        values; ``ChainError``, ``URDFError`` or ``SettingsError`` from the core
    """
    unknown = sorted(set(values) - set(_BY_NAME), key=str)
    if unknown:
        raise ParameterError(f'unknown parameter {shorten(unknown[0])}; known parameters are: '
                             f'{", ".join(_BY_NAME)}')
    merged = defaults()
    merged.update({name: _coerce(_BY_NAME[name], value) for name, value in values.items()})
    for spec in PARAMETERS:
        _check_range(spec, merged[spec.name])
    chain, urdf_text = _build_chain(merged, base_dir)
    settings = SolverSettings(**{name: merged[name] for name in SolverSettings.field_names()})
    collision, collision_off = _build_collision(merged, chain, urdf_text, base_dir, semantic,
                                                joint_positions, warn, inform)
    file_obstacles = {}
    if merged['collision_objects_file']:
        file_obstacles = read_obstacle_file(resolve_path(merged['collision_objects_file'],
                                                         base_dir),
                                            chain.base_frame, ParameterError)
    solver = Solver(chain, settings, collision, World(list(file_obstacles.values())))
    initial = merged['initial_positions']
    if merged['collision_cloud_file'] and collision is not None:
        points = read_cloud_file(resolve_path(merged['collision_cloud_file'], base_dir))
        standing = np.array(initial, dtype=float) if initial and len(initial) == chain.dof \
            else chain.middle_configuration()
        cloud = Cloud.build(points, solver, standing, merged['cloud_resolution'],
                            merged['cloud_self_padding'])
        solver = Solver(chain, settings, collision, solver.world.with_cloud(cloud))
    if initial:
        if len(initial) != chain.dof:
            raise ParameterError(f'initial_positions has {len(initial)} values but the chain '
                                 f'has {chain.dof} joints '
                                 f'({shorten(", ".join(chain.joint_names))})')
        initial_positions = np.array(initial, dtype=float)
        if not np.all(np.isfinite(initial_positions)):
            raise ParameterError(f'initial_positions must be finite, got {shorten(initial)}')
    else:
        initial_positions = chain.middle_configuration()
    if merged['seed'] not in SEED_POLICIES:
        raise ParameterError(f'parameter \'seed\' must be one of {", ".join(SEED_POLICIES)}, '
                             f'got {shorten(merged["seed"])}')
    if merged['servo_output'] not in SERVO_OUTPUTS:
        raise ParameterError("parameter 'servo_output' must be one of "
                             f'{", ".join(SERVO_OUTPUTS)}, got {shorten(merged["servo_output"])}')
    if merged['servo_singularity_halt'] <= merged['servo_singularity_slowdown']:
        raise ParameterError(f'servo_singularity_halt ({merged["servo_singularity_halt"]:g}) '
                             f'must be above servo_singularity_slowdown '
                             f'({merged["servo_singularity_slowdown"]:g})')
    path_settings = PathSettings(**{name: merged[f'path_{name}']
                                    for name in PathSettings.field_names()})
    accelerations = path_settings.max_accelerations
    if accelerations and len(accelerations) != chain.dof:
        raise ParameterError(f'path_max_accelerations has {len(accelerations)} entries for '
                             f'{chain.dof} joints ({shorten(", ".join(chain.joint_names))})')
    standing = () if collision is None or not urdf_text else standing_joints(urdf_text, chain)
    return Config(merged, chain, solver, initial_positions, merged['seed'],
                  merged['publish_unconverged'], path_settings, merged['path_positions_only'],
                  collision_off=collision_off, file_obstacles=file_obstacles,
                  standing_joints=standing, urdf_text=urdf_text)


def _build_collision(values, chain, urdf_text, base_dir, semantic, joint_positions, warn,
                     inform=None):
    """Return (collision model or None, why there is none)."""
    if not values['collision_check']:
        return None, 'disabled by parameter'
    srdf = semantic
    if values['srdf_file']:
        srdf = read_text_file(resolve_path(values['srdf_file'], base_dir), 'SRDF file',
                              ParameterError)
    arguments = {'srdf': srdf, 'joint_positions': joint_positions,
                 'padding': values['collision_padding'], 'warn': warn}
    if values['collision_spheres_file']:
        spheres = read_sphere_file(resolve_path(values['collision_spheres_file'], base_dir))
        return model_from_spheres(urdf_text or None, chain, spheres, **arguments), ''
    if not urdf_text:
        return None, 'a planar chain has no collision geometry; give collision_spheres_file'
    # Mesh names relative to the URDF are relative to its file, when it has one.
    urdf_dir = resolve_path(values['urdf_file'], base_dir).parent if values['urdf_file'] \
        else base_dir
    try:
        return model_from_urdf(urdf_text, chain, lambda name: resolve_path(name, urdf_dir),
                               inform=inform, **arguments), ''
    except NoCollisionGeometry:
        return None, 'no collision geometry in the URDF'


def _build_chain(values, base_dir):
    """Return (chain, URDF text, '' for a planar chain)."""
    description, urdf_file = values['robot_description'], values['urdf_file']
    base, tip = values['base_link'], values['tip_link']
    if description and urdf_file:
        raise ParameterError('set robot_description or urdf_file, not both')
    if description or urdf_file:
        if not tip:
            raise ParameterError('tip_link must name the tool link of the URDF chain; set '
                                 'the URDF, base_link and tip_link together '
                                 '(SetParametersAtomically), or base_link and tip_link first')
        if not description:
            description = read_text_file(resolve_path(urdf_file, base_dir), 'URDF file',
                                         URDFError)
        return chain_from_urdf(description, base, tip), description
    if not base:
        raise ParameterError('base_link must not be empty')
    return planar_chain(values['link_lengths'], values['joint_names'] or None,
                        values['lower_limits'] or None, values['upper_limits'] or None,
                        base_frame=base, tip_frame=tip or 'tool'), ''


def resolve_path(path, base_dir=None):
    """
    Turn a ``urdf_file`` value into a file path.

    ``package://<package>/<rest>`` resolves through the ament index when ROS is there,
    and, for ik_node itself, to this source tree, so the example parameter files work
    from a checkout too. ``file://`` is stripped; other relative paths are taken from
    ``base_dir``.

    :param path: the parameter value
    :param base_dir: directory for relative paths; default the working directory
    :return: ``Path``
    """
    if path.startswith('file://'):
        path = path[len('file://'):]
    if path.startswith('package://'):
        package, _, rest = path[len('package://'):].partition('/')
        return _package_directory(package) / rest
    candidate = Path(os.path.expanduser(path))
    if not candidate.is_absolute() and base_dir is not None:
        candidate = Path(base_dir) / candidate
    return candidate


def _package_directory(package):
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except (ImportError, LookupError, OSError):
        # No ROS here, no ament index, or not installed in it.
        pass
    if package == 'ik_node':
        return Path(__file__).resolve().parent.parent
    raise ParameterError(f'package {package!r} of a package:// path is not installed')


def _coerce(spec, value):
    """Return ``value`` as ``spec``'s type, or raise a ParameterError naming both."""
    kind = spec.kind
    if value is None and kind.endswith('_array'):
        return []
    if kind.endswith('_array') and _is_list(value) and len(value) > MAX_JOINTS:
        raise ParameterError(f'parameter {spec.name!r} has {len(value)} entries; a chain has '
                             f'at most {MAX_JOINTS} joints')
    if kind == 'string' and isinstance(value, str) and len(value) > MAX_FILE_BYTES:
        raise ParameterError(f'parameter {spec.name!r} is {len(value)} characters long; the '
                             f'limit is {MAX_FILE_BYTES}')
    if kind == 'double' and isinstance(value, int) and not isinstance(value, bool):
        # ROS refuses an integer for a double parameter; so does the offline command, so
        # a file that works offline works in the node.
        raise ParameterError(f'parameter {spec.name!r} must be a double: write '
                             f'{float(value)!r}, not {value!r}')
    try:
        if kind == 'string' and isinstance(value, str):
            return value
        if kind == 'bool' and isinstance(value, bool):
            return value
        if kind == 'integer' and isinstance(value, int) and not isinstance(value, bool):
            return int(value)
        if kind == 'double' and isinstance(value, float):
            return value
        if kind == 'double_array' and _is_list(value) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return [float(v) for v in value]
        if kind == 'string_array' and _is_list(value) and all(isinstance(v, str) for v in value):
            return list(value)
    except (TypeError, ValueError):
        pass
    raise ParameterError(f'parameter {spec.name!r} must be a {kind.replace("_", " ")}, '
                         f'got {shorten(value)}')


def _is_list(value):
    # rclpy hands double arrays over as array.array('d').
    return isinstance(value, (list, tuple, array.array)) or (
        isinstance(value, np.ndarray) and value.ndim == 1)


def _check_range(spec, value):
    if spec.minimum is None:
        return
    if not (spec.minimum <= value <= spec.maximum):
        unit = f' {spec.unit}' if spec.unit else ''
        raise ParameterError(f'parameter {spec.name!r} must be within [{spec.minimum}, '
                             f'{spec.maximum}]{unit}, got {value!r}')


def read_parameter_file(path, node_name='ik_node'):
    """
    Read a ROS 2 parameter file (``<node>: ros__parameters: {...}``) without ROS.

    :param path: YAML file path
    :param node_name: node whose section to read; ``/**`` sections apply too
    :return: dict of parameter values
    :raises ParameterError: not a regular file, unreadable, over ``MAX_FILE_BYTES``, bad
        YAML or a YAML alias, or no section for the node
    """
    import yaml
    text = read_text_file(path, 'parameter file', ParameterError)
    name = shorten(str(path))
    try:
        document = safe_yaml.load(text)
    except yaml.YAMLError as error:
        raise ParameterError(f'parameter file {name} is not valid YAML: '
                             f'{shorten(str(error), 300)}') from None
    if not isinstance(document, dict):
        raise ParameterError(f'parameter file {name} must map node names to ros__parameters')
    values = {}
    found = False
    for key, section in document.items():
        if str(key).lstrip('/').split('/')[-1] in (node_name, '**') or key == '/**':
            if not isinstance(section, dict) or 'ros__parameters' not in section:
                raise ParameterError(f'section {shorten(key)} of {name} has no '
                                     f'ros__parameters')
            parameters = section['ros__parameters']
            if not isinstance(parameters, dict) and parameters is not None:
                raise ParameterError(f'section {shorten(key)} of {name} needs '
                                     f'ros__parameters: a mapping of names to values')
            values.update(parameters or {})
            found = True
    if not found:
        raise ParameterError(f'parameter file {name} has no section for node '
                             f'{node_name!r} (sections: {shorten(", ".join(map(str, document)))})')
    return values


#: The sections of docs/parameters.md in order: a title, and the first parameter of each
#: (the table runs in topic order: each section holds the parameters up to the next).
PARAMETER_SECTIONS = (('The chain', 'link_lengths'), ('The solver', 'method'),
                      ('Seeds and answers', 'prefer'), ('Cartesian paths', 'path_max_step'),
                      ('Collision checking', 'collision_check'),
                      ('Point clouds', 'collision_cloud_file'), ('Servo', 'servo_rate'),
                      ('Markers', 'publish_collision_spheres'))


def parameters_page():
    """Return docs/parameters.md: every parameter of ``PARAMETERS``, in sections by topic."""
    names = [spec.name for spec in PARAMETERS]
    starts = [names.index(first) for _, first in PARAMETER_SECTIONS] + [len(names)]
    parts = ['# Parameters', '',
             'Rendered from `ik_node.params.PARAMETERS` (`parameters_page()`); a '
             'test keeps this page equal to it. Every parameter can be set at start-up (`-p`, '
             '`--params-file`) and changed at runtime (`ros2 param set`); a change is built '
             'and checked whole, and refused with a reason when it does not make a usable '
             'robot model. Double parameters take doubles (`1.0`, not `1`). The offline '
             'commands read the same names from the same file; those marked *node* only the '
             'node reads.']
    for (title, _), start, stop in zip(PARAMETER_SECTIONS, starts, starts[1:]):
        parts += ['', f'## {title}', '', markdown_table(PARAMETERS[start:stop])]
    return '\n'.join(parts) + '\n'


def markdown_table(specs=PARAMETERS):
    """Return a Markdown table of parameters (name, type, default, unit, range, meaning)."""
    lines = ['| parameter | type | default | unit | range | meaning |',
             '| --- | --- | --- | --- | --- | --- |']
    for spec in specs:
        default = 'true' if spec.default is True else 'false' if spec.default is False else (
            f'`{spec.default!r}`' if spec.default not in ('', []) else '(empty)')
        span = '' if spec.minimum is None else f'{spec.minimum:g} .. {spec.maximum:g}'
        lines.append(f'| `{spec.name}` | {spec.kind.replace("_", " ")} | {default} | '
                     f'{spec.unit} | {span} | {spec.description}'
                     f'{" *node*" if spec.node_only else ""} |')
    return '\n'.join(lines)
