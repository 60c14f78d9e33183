"""
The robot model room: the one object that owns the robot model and swaps it whole.

The model is a ``Config``: the chain, its collision model and the world, with the solver
bound to them. It is fed by the node's parameters, ``robot_description`` (the URDF),
``robot_description_semantic`` (the SRDF, as MoveIt shares it), ``collision_objects``
(obstacles as markers) and ``joint_states`` (where the joints the chain does not move
stand, and the seed of the joint_states policy). Every change builds a complete new
``Config`` and swaps it in one assignment, or refuses with a reason and keeps the last
good one. Goals and paths take ``config`` once when they arrive and use that one to the
end: an obstacle change takes effect for the goals that arrive after it, never in the
middle of one, and goals already queued keep the world they were queued with.
"""

import dataclasses
import threading
import time

from ik_node.conversions import marker_fields
from ik_node.core import IKError
from ik_node.core.limits import shorten_text
from ik_node.node.topics import JOINT_STATE_MAX_AGE, latched_qos
from ik_node.obstacles import apply_markers
from ik_node.params import build_config, coupled_parameters, PARAMETERS
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rcl_interfaces.srv import SetParameters
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

__all__ = ['RobotModel', 'STANDING_JOINT_TOLERANCE', 'STANDING_REBUILD_PERIOD']

#: A joint the chain does not move must move this much in joint_states, in [rad] or [m],
#: for the collision model to be placed anew.
STANDING_JOINT_TOLERANCE = 1e-3
#: ... and at most this often, in [s].
STANDING_REBUILD_PERIOD = 1.0

_TYPES = {
    'string': ParameterType.PARAMETER_STRING,
    'double': ParameterType.PARAMETER_DOUBLE,
    'integer': ParameterType.PARAMETER_INTEGER,
    'bool': ParameterType.PARAMETER_BOOL,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}
_EMPTY_ARRAY_TYPES = {'double_array': Parameter.Type.DOUBLE_ARRAY,
                      'string_array': Parameter.Type.STRING_ARRAY}
_OWNED = frozenset(spec.name for spec in PARAMETERS)


def _descriptor(spec):
    unit = f' [{spec.unit}]' if spec.unit else ''
    descriptor = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind],
                                     description=spec.description + unit)
    if spec.kind == 'double' and spec.minimum is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    if spec.kind == 'integer' and spec.minimum is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
    if spec.choices:
        descriptor.additional_constraints = f'one of: {", ".join(spec.choices)}'
    return descriptor


class RobotModel:
    """The node's current ``Config`` and everything that changes it."""

    def __init__(self, node, report):
        """
        Declare every parameter on ``node`` and build the first configuration.

        :param node: the rclpy node
        :param report: the ``diagnostics.Report`` told of refused changes
        :raises IKError: the parameters do not describe a usable chain
        :raises ParameterException: a parameter override has the wrong type or range
        """
        self._node = node
        self.report = report
        for spec in PARAMETERS:
            default = spec.default
            if default == [] and spec.kind in _EMPTY_ARRAY_TYPES:
                # rclpy cannot infer a type from [], so declare the type itself.
                default = _EMPTY_ARRAY_TYPES[spec.kind]
            node.declare_parameter(spec.name, default, _descriptor(spec))
        # An array declared by type alone stays unset, and rclpy then reports no value for
        # it (ros2 param get says "not set", a dump leaves it out): give it a real empty one.
        unset = [Parameter(name, _EMPTY_ARRAY_TYPES[kind], [])
                 for name, kind, value in self._declared() if value is None]
        if unset:
            node.set_parameters(unset)
        self._topic_description = None
        self._topic_semantic = None
        self._obstacles, self._obstacles_file = None, None
        self._cloud, self._cloud_file = None, None
        #: Held while a new configuration is made from the current one and swapped in:
        #: the cloud arrives on a thread of its own, and must not undo an obstacle change
        #: (or be undone by one).
        self.lock = threading.RLock()
        self._standing = {}
        self._standing_built = -np.inf
        self.config = self._build(self._parameter_values())
        self._keep_world(self.config)
        self._pending_change = None
        self._apply_parameter_requests_whole()
        #: The last converged answer, the seed of the ``previous`` policy.
        self.previous_solution = None
        #: Called with the new configuration when the world or the model changes.
        self.world_changed = None
        self._joint_state = None

    def start(self, diagnostics):
        """Listen for changes: parameters, robot_description, joint_states."""
        self._diagnostics = diagnostics
        node = self._node
        node.add_on_set_parameters_callback(self._on_set_parameters)
        # Where the robot is, for the joint_states seed policy; best effort matches both
        # reliable and best-effort publishers.
        node.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 qos_profile_sensor_data)
        # The robot's URDF as robot_state_publisher shares it: latched (transient local);
        # its SRDF as MoveIt shares it, and obstacles, the same way.
        node.create_subscription(String, 'robot_description', self._on_robot_description,
                                 latched_qos())
        node.create_subscription(String, 'robot_description_semantic', self._on_semantic,
                                 latched_qos())
        node.create_subscription(MarkerArray, 'collision_objects', self._on_collision_objects,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def _declared(self):
        """Yield (name, kind, value) of every parameter of the table; None when unset."""
        for spec in PARAMETERS:
            try:
                yield spec.name, spec.kind, self._node.get_parameter(spec.name).value
            except ParameterUninitializedException:
                yield spec.name, spec.kind, None

    def _parameter_values(self):
        return {name: value for name, _, value in self._declared()}

    @staticmethod
    def describe(config):
        """Return the chain, method and collision checking of a configuration in words."""
        chain = config.chain
        kind = 'planar' if chain.planar else 'spatial'
        return (f'{kind} chain {shorten_text(chain.base_frame)} -> '
                f'{shorten_text(chain.tip_frame)} with {chain.dof} joints '
                f'({shorten_text(", ".join(chain.joint_names))}), method '
                f'{config.settings.method}, prefer {config.settings.prefer}, '
                f'{config.describe_collision()}')

    def _build(self, values, semantic=None):
        """
        Build a configuration; the robot_description topic fills in for an absent URDF.

        Precedence: the robot_description parameter, then urdf_file, then the URDF last
        received on the robot_description topic (used once tip_link names its tool
        link), then the planar chain; the srdf_file parameter, then the SRDF last received
        on robot_description_semantic. The world is the obstacles the node holds, or
        collision_objects_file's when that parameter changes.
        """
        semantic = self._topic_semantic if semantic is None else semantic
        arguments = {'semantic': semantic or None, 'joint_positions': self._standing,
                     'warn': self._node.get_logger().warn,
                     'inform': self._node.get_logger().info}
        text = self._topic_description
        if text and not values['robot_description'] and not values['urdf_file'] and \
                values['tip_link']:
            config = build_config({**values, 'robot_description': text}, **arguments)
            config = dataclasses.replace(config, source='robot_description topic')
        else:
            config = build_config(values, **arguments)
        if self._obstacles is not None and \
                values['collision_objects_file'] == self._obstacles_file:
            config = config.with_world(self._obstacles)
        if self._cloud is not None and values['collision_cloud_file'] == self._cloud_file:
            config = config.with_cloud(self._cloud)
        return config

    def _keep_world(self, config):
        """Hold the world of a configuration swapped in, for the next to keep."""
        world = config.solver.world
        self._obstacles = {obstacle.name: obstacle for obstacle in world.obstacles} \
            if world is not None else {}
        self._obstacles_file = config.values['collision_objects_file']
        self._cloud, self._cloud_file = config.cloud, config.values['collision_cloud_file']

    def take_cloud(self, cloud):
        """
        Swap in the current configuration with another point cloud; return it.

        :param cloud: ``cloud.Cloud``, or None to drop the cloud
        """
        with self.lock:
            config = self.config.with_cloud(cloud)
            self._cloud = cloud
            self.config = config
        return config

    def standing(self, config):
        """
        Return where the robot stands by fresh joint_states, or None: not known.

        The last answer is no stand-in: it is where the robot was asked to go, not where
        it is (a goal below a table would cut a hole in the table the size of the arm).
        """
        state = self._joint_state
        names = config.chain.joint_names
        if state is not None and time.monotonic() - state[1] <= JOINT_STATE_MAX_AGE and \
                all(name in state[0] for name in names):
            positions = np.array([state[0][name] for name in names], dtype=float)
            if np.all(np.isfinite(positions)):
                return positions
        return None

    def _on_semantic(self, message):
        try:
            values = self._parameter_values()
            if values['srdf_file']:
                self._node.get_logger().info('an SRDF arrived on robot_description_semantic; '
                                             'the srdf_file parameter takes precedence')
                return
            try:
                config = self._build(values, semantic=message.data)
            except IKError as error:
                reason = f'SRDF from robot_description_semantic refused, the old model ' \
                         f'serves: {error}'
                self._node.get_logger().error(reason)
                self.report.chain_refused(reason)
                return
            self._topic_semantic = message.data
            self._swap(config)
        except Exception:  # noqa: B902 - the boundary: a bug keeps the old model
            self._diagnostics.report_failure('a robot_description_semantic message')

    def _on_collision_objects(self, message):
        try:
            with self.lock:
                self._take_collision_objects(message)
        except Exception:  # noqa: B902 - the boundary: a bug keeps the old world
            self._diagnostics.report_failure('a collision_objects message')

    def _take_collision_objects(self, message):
        config = self.config
        try:
            obstacles = apply_markers(self._obstacles or {}, marker_fields(message),
                                      config.chain.base_frame)
            config = config.with_world(obstacles)
        except IKError as error:
            reason = f'collision_objects refused: {error}'
            self._node.get_logger().error(shorten_text(reason, 2000))
            self.report.chain_refused(reason)
            return
        self._obstacles = obstacles
        self.config = config
        self.report.chain_refused(None)
        self._node.get_logger().info(f'world now holds {len(obstacles)} obstacles '
                                     f'(collision_check: {config.collision_check})')
        if self.world_changed:
            self.world_changed(config)

    def _on_robot_description(self, message):
        try:
            self._take_robot_description(message.data)
        except Exception:  # noqa: B902 - the boundary: a bug keeps the old chain, nothing more
            self._diagnostics.report_failure('a robot_description message')

    def _take_robot_description(self, text):
        logger = self._node.get_logger()
        values = self._parameter_values()
        previous, self._topic_description = self._topic_description, text
        if values['robot_description'] or values['urdf_file']:
            logger.info('a URDF arrived on robot_description; the robot_description or '
                        'urdf_file parameter takes precedence')
            return
        if not values['tip_link']:
            logger.warn('a URDF arrived on robot_description; set tip_link (and base_link) '
                        'to serve a chain from it')
            return
        try:
            config = self._build(values)
        except IKError as error:
            self._topic_description = previous
            reason = f'URDF from robot_description refused, the old chain serves: {error}'
            logger.error(reason)
            self.report.chain_refused(reason)
            return
        self._swap(config)

    def _swap(self, config):
        with self.lock:
            self._swap_locked(config)

    def _swap_locked(self, config):
        if config.chain.joint_names != self.config.chain.joint_names or \
                config.chain.base_frame != self.config.chain.base_frame:
            self.previous_solution = None
        self.config = config
        self._keep_world(config)
        self.report.chain_refused(None)
        self._node.get_logger().info(f'now serving {self.describe(config)} '
                                     f'(from {config.source})')
        if self.world_changed:
            self.world_changed(config)

    def _on_set_parameters(self, parameters):
        """Build a whole new configuration from the candidate values; swap it in or refuse."""
        try:
            return self._set_parameters(parameters)
        except Exception:  # noqa: B902 - the boundary: a bug refuses the change, nothing more
            reason = self._diagnostics.report_failure('a parameter change')
            return SetParametersResult(successful=False,
                                       reason=f'internal error, change refused: {reason}')

    def _apply_parameter_requests_whole(self):
        """
        Make one SetParameters request one change, whatever the order of its parameters.

        rclpy's service sets a request's parameters one by one, each through the on-set
        callback, so a file loaded with ``ros2 param load`` would be applied key by key
        and half of it refused (a urdf_file before its tip_link). Wrapped here, every
        step of the request is judged by the configuration the whole request makes.
        """
        for service in self._node.services:
            if service.srv_type is not SetParameters:
                continue
            original = service.callback

            def whole(request, response, original=original):
                owned = {}
                for message in request.parameters:
                    if message.name in _OWNED:
                        owned[message.name] = Parameter.from_parameter_msg(message).value
                self._pending_change = owned if len(owned) > 1 else None
                try:
                    return original(request, response)
                finally:
                    self._pending_change = None
            service.callback = whole

    def _set_parameters(self, parameters):
        owned = [parameter for parameter in parameters if parameter.name in _OWNED]
        if not owned:
            # use_sim_time and whatever else rclpy declares are rclpy's to check.
            return SetParametersResult(successful=True)
        values = self._parameter_values()
        values.update(self._pending_change or {})
        values.update({parameter.name: parameter.value for parameter in owned})
        try:
            config = self._build(values)
        except IKError as error:
            reason = str(error)
            coupled = coupled_parameters(parameter.name for parameter in owned)
            if len(owned) == 1 and not self._pending_change and coupled:
                reason += (f' (parameters that change together: {", ".join(coupled)}; set '
                           f'them in one SetParametersAtomically call or one parameter file)')
            self._node.get_logger().warn(f'parameter change refused: {reason}')
            self.report.chain_refused(reason)
            return SetParametersResult(successful=False, reason=reason)
        self._swap(config)
        return SetParametersResult(successful=True)

    def _on_joint_states(self, message):
        if len(message.name) != len(message.position):
            return
        state = dict(zip(message.name, message.position))
        self._joint_state = (state, time.monotonic())
        standing = self.config.standing_joints
        if not standing or time.monotonic() - self._standing_built < STANDING_REBUILD_PERIOD:
            return
        moved = {name: float(state[name]) for name in standing if name in state and
                 np.isfinite(state[name]) and abs(state[name] - self._standing.get(name, 0.0))
                 > STANDING_JOINT_TOLERANCE}
        if not moved:
            return
        try:
            self._standing_built = time.monotonic()
            previous, self._standing = self._standing, {**self._standing, **moved}
            with self.lock:
                try:
                    config = self._build(self.config.values)
                except IKError as error:
                    self._standing = previous
                    self._node.get_logger().error(f'collision model not moved to '
                                                  f'joint_states: {error}',
                                                  throttle_duration_sec=10.0)
                    return
                self.config = config
            if self.world_changed:
                self.world_changed(config)
        except Exception:  # noqa: B902 - the boundary: a bug keeps the old model
            self._diagnostics.report_failure('placing the collision model at joint_states')

    def seed(self, config):
        """
        Return the seed of the next goals and how it was chosen, in words for the status.

        ``joint_states`` falls back to the previous answer (or ``initial_positions``) when
        no joint state has come, it is older than JOINT_STATE_MAX_AGE, or it lacks one of
        the chain's joints; the status says so.
        """
        policy = config.seed_policy
        note = ''
        if policy == 'joint_states':
            state = self._joint_state
            names = config.chain.joint_names
            missing = [] if state is None else [name for name in names if name not in state[0]]
            if state is None:
                note = 'no joint_states received'
            elif time.monotonic() - state[1] > JOINT_STATE_MAX_AGE:
                note = f'joint_states older than {JOINT_STATE_MAX_AGE:g} s'
            elif missing:
                note = f'joint_states lacks {shorten_text(", ".join(missing))}'
            else:
                seed = np.array([state[0][name] for name in names], dtype=float)
                if np.all(np.isfinite(seed)):
                    return seed, 'joint_states'
                note = 'joint_states holds NaN or inf'
            policy = 'previous'
        previous = self.previous_solution
        if policy == 'previous' and previous is not None and len(previous) == config.chain.dof:
            return previous, 'previous' + (f' ({note})' if note else '')
        return config.initial_positions, 'initial' + (f' ({note})' if note else '')
