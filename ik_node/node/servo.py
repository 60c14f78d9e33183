"""
The servo room: a stream of targets in, a joint command every tick out.

``servo_pose`` (a tool pose target), ``servo_twist`` (a tool velocity, in the base frame
or the tip link's) and ``servo_joint_jog`` (joint velocities by name) come in on the
executor; the newest command of any kind is the one in force. A thread of this room
ticks at ``servo_rate``: each tick is ``core.servo.servo_tick`` from the last commanded
state, on the robot model in force, and its state goes out at once on ``servo_state``
and ``servo_command`` (or ``servo_trajectory``). Nothing is published until the first
command comes; after that the room ticks on, holding the arm at rest when the stream
stops (``servo_command_timeout``), when paused (``servo_pause``), or when the robot
model changes, and starting again from ``joint_states`` (when fresh) after a pause
that came to rest.
``servo_status`` says each change of status and once a second.
"""

import os
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from ik_node.conversions import diagnostic_status
from ik_node.core import forward_kinematics, quaternion_to_matrix
from ik_node.core.limits import shorten_text
from ik_node.core.servo import (JointJog, moving_target, PAUSED, PoseTarget, servo_tick,
                                ServoLimits, ServoState, STALE_COMMAND, STATUS_WORDS, Twist)
import numpy as np
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

__all__ = ['ServoRoom', 'TRAJECTORY_POINTS']

#: Points of each ``servo_trajectory`` window, one a tick ahead.
TRAJECTORY_POINTS = 3
#: How often ``servo_status`` is said without a change, in [s].
_STATUS_PERIOD = 1.0
#: The statuses that are no warning: tracking, or at rest as asked.
_AT_EASE = {'ok', 'stale_command', 'paused'}


class ServoRoom:
    """Servo a robot model from a stream of pose, twist and joint-jog commands."""

    def __init__(self, node, robot):
        """
        Open the servo topics and the pause service on ``node``; start the tick thread.

        :param node: the rclpy node
        :param robot: the ``RobotModel`` whose configuration each tick uses
        """
        self._node, self._robot = node, robot
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(PoseStamped, 'servo_pose', self._on_pose, qos)
        node.create_subscription(TwistStamped, 'servo_twist', self._on_twist, qos)
        node.create_subscription(JointState, 'servo_joint_jog', self._on_jog, qos)
        self._command_publisher = node.create_publisher(Float64MultiArray, 'servo_command', qos)
        self._state_publisher = node.create_publisher(JointState, 'servo_state', qos)
        self._trajectory_publisher = node.create_publisher(JointTrajectory, 'servo_trajectory',
                                                           qos)
        self._status_publisher = node.create_publisher(DiagnosticStatus, 'servo_status', qos)
        node.create_service(SetBool, 'servo_pause', self._on_pause)
        self._name = f'{node.get_fully_qualified_name()}/servo'
        self._lock = threading.Lock()
        self._command = None  # (kind, value, time.monotonic() it came)
        self._paused = False
        self._reseed = False  # resumed: start again from joint_states, if at rest
        self._state, self._config, self._limits = None, None, None
        self._changed_at = -float('inf')
        self._refused_at = {}
        self._newest_stamp = 0  # of the commands taken, in [ns]
        # The smallest delay from a command's stamp to its coming, in [ns] (``_take``).
        self._least_delay = float('inf')
        self._status, self._status_said = None, -float('inf')
        #: Per tick: the work [s] and how late it began [s], the last 10,000 of them.
        self.tick_work, self.tick_lateness = [], []
        #: Ticks since the first command, and those not done within their period.
        self.ticks, self.late_ticks = 0, 0
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name='ik_node servo', daemon=True)
        self._thread.start()

    def stop(self):
        """Stop the tick thread."""
        self._stopping = True
        self._thread.join(timeout=5.0)

    # --- commands in (the executor's thread) ------------------------------------------

    def _take(self, kind, value, header):
        """
        Put a command in force, unless a newer one already is, or it came stale.

        The three inputs are three topics, which DDS does not order among each other: a
        command whose header stamp is older than one already taken is late and dropped.
        A command that waited in a queue (a busy executor works through a backlog after
        the stream stopped) must not move the arm again: one whose delay, from its stamp
        to its coming, exceeds the smallest delay seen by more than
        ``servo_command_timeout`` is dropped. Delays are compared with each other, not
        with zero, so that a sender's clock set apart from ours (another machine) costs
        nothing. Stamps of zero are taken as they come.
        """
        stamp = header.stamp.sec * 10**9 + header.stamp.nanosec
        came = self._node.get_clock().now().nanoseconds
        timeout = self._robot.config.values['servo_command_timeout']
        waited = 0.0
        with self._lock:
            if stamp and stamp < self._newest_stamp:
                return
            if stamp:
                self._least_delay = min(self._least_delay, came - stamp)
                waited = (came - stamp - self._least_delay) * 1e-9
            if waited <= timeout:
                self._newest_stamp = max(self._newest_stamp, stamp)
                self._command = (kind, value, time.monotonic())
                return
        self._refuse('stale', f'a {kind} command came {waited:.3f} s later than its stamp '
                     f'says, more than servo_command_timeout ({timeout:g} s): it waited in a '
                     'queue')

    def _refuse(self, kind, words):
        """Say why a command was refused: once a second at most for each kind of fault."""
        now = time.monotonic()
        if now - self._refused_at.get(kind, -float('inf')) >= 1.0:
            self._refused_at[kind] = now
            self._node.get_logger().warn(f'servo command refused, the last good one stays: '
                                         f'{words}')

    def _frame_ok(self, frame, config, allowed):
        if frame in allowed:
            return True
        self._refuse('frame', f'frame {shorten_text(frame)}; servo commands must be in '
                     f'{" or ".join(name for name in allowed if name)} (no TF here)')
        return False

    def _on_pose(self, message):
        config = self._robot.config
        if not self._frame_ok(message.header.frame_id, config, ('', config.chain.base_frame)):
            return
        position = message.pose.position
        orientation = message.pose.orientation
        point = np.array([position.x, position.y, position.z], dtype=float)
        quaternion = np.array([orientation.x, orientation.y, orientation.z, orientation.w],
                              dtype=float)
        if not np.all(np.isfinite(point)) or not np.all(np.isfinite(quaternion)):
            self._refuse('pose', f'servo_pose holds a value that is not finite: '
                         f'{point.tolist()}, {quaternion.tolist()}')
            return
        if not np.any(quaternion):
            self._refuse('quaternion', 'servo_pose has a zero quaternion')
            return
        target = PoseTarget(point, quaternion_to_matrix(quaternion))
        # A stream of poses moves: its velocity, from the last pose, is fed forward.
        with self._lock:
            before = self._command
        if before is not None and before[0] == 'pose' and self._limits is not None and \
                time.monotonic() - before[2] <= config.values['servo_command_timeout']:
            target = moving_target(before[1], target, time.monotonic() - before[2],
                                   self._limits)
        self._take('pose', target, message.header)

    def _on_twist(self, message):
        config = self._robot.config
        chain = config.chain
        frame = message.header.frame_id
        if not self._frame_ok(frame, config, ('', chain.base_frame, chain.tip_frame)):
            return
        linear, angular = message.twist.linear, message.twist.angular
        values = np.array([linear.x, linear.y, linear.z, angular.x, angular.y, angular.z],
                          dtype=float)
        if not np.all(np.isfinite(values)):
            self._refuse('twist', f'servo_twist holds a value that is not finite: '
                         f'{values.tolist()}')
            return
        self._take('twist', (values, frame == chain.tip_frame), message.header)

    def _on_jog(self, message):
        chain = self._robot.config.chain
        names, velocities = list(message.name), list(message.velocity)
        unknown = [name for name in names if name not in chain.joint_names]
        if unknown or len(velocities) != len(names) or not names:
            self._refuse('names', f'servo_joint_jog needs names of chain joints and one '
                         f'velocity each; got names {shorten_text(str(names))}, '
                         f'{len(velocities)} velocities'
                         + (f' (unknown: {shorten_text(str(unknown))})' if unknown else ''))
            return
        jog = np.zeros(chain.dof)
        for name, velocity in zip(names, velocities):
            jog[chain.joint_names.index(name)] = velocity
        if not np.all(np.isfinite(jog)):
            self._refuse('jog', f'servo_joint_jog holds a velocity that is not finite: '
                         f'{velocities}')
            return
        self._take('jog', JointJog(jog), message.header)

    def _on_pause(self, request, response):
        with self._lock:
            was, self._paused = self._paused, bool(request.data)
            if was and not self._paused:
                self._reseed = True  # the arm may have been moved while paused
                self._command = None  # a command from before the pause is not resumed
        response.success = True
        response.message = 'servo paused' if request.data else 'servo resumed'
        return response

    # --- the ticks (this room's thread) ------------------------------------------------

    def _realtime(self, priority):
        """
        Put this thread under SCHED_FIFO at ``priority``, and make the GIL change hands soon.

        A woken tick waits for the interpreter while another thread runs Python: by
        default up to 5 ms (``sys.setswitchinterval``); a twentieth of a tick at most
        (measured at 1 kHz: fewer late ticks and a lower p99 than at a fifth).
        """
        period = 1.0 / self._robot.config.values['servo_rate']
        sys.setswitchinterval(min(sys.getswitchinterval(), max(period / 20.0, 5e-5)))
        if not priority:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as error:
            self._node.get_logger().warn(
                f'servo ticks at normal priority: SCHED_FIFO {priority} was refused ({error}); '
                f'allow it (rtprio in /etc/security/limits.conf) or set '
                f'servo_thread_priority 0 to silence this')

    def _loop(self):
        started = False
        due = time.monotonic()
        while not self._stopping:
            config = self._robot.config
            period = 1.0 / config.values['servo_rate']
            due += period
            wait = due - time.monotonic()
            # Behind, it still sleeps a tenth of a tick: a thread under SCHED_FIFO whose
            # ticks overran (exact checks at a high rate) must not hold its core for good.
            time.sleep(wait if wait > 0.0 else 0.1 * period)
            began = time.monotonic()
            if began - due > period:
                # Fell a tick or more behind: the ticks missed were late, start from now.
                if started:
                    missed = int((began - due) / period)
                    self.ticks += missed
                    self.late_ticks += missed
                due = began
            if not self._node.context.ok():
                return  # shut down (Ctrl-C): destroy_node stops the room after
            try:
                if self._tick(config, period):
                    if not started:  # the first command: from now on, ticks count
                        started = True
                        self._realtime(config.values['servo_thread_priority'])
                        due = began = time.monotonic()
                    work, lateness = time.monotonic() - began, max(0.0, began - due)
                    self.tick_work.append(work)
                    self.tick_lateness.append(lateness)
                    self.ticks += 1
                    self.late_ticks += work + lateness > period
                    del self.tick_work[:-10_000], self.tick_lateness[:-10_000]
            except Exception:  # noqa: B902 - the boundary: a bug holds the arm, ticks go on
                if not self._node.context.ok():
                    return
                import traceback
                self._node.get_logger().error(f'a servo tick failed; the arm holds: '
                                              f'{traceback.format_exc()}',
                                              throttle_duration_sec=1.0)

    def _tick(self, config, period):
        """Tick once; return False while no command has come yet (nothing published)."""
        with self._lock:
            command, paused, reseed = self._command, self._paused, self._reseed
            self._reseed = False
        if command is None and self._state is None:
            return False
        chain = config.chain
        # A new robot model (URDF, parameters; servo_rate, so the period, among them): new
        # limits, and the arm comes to rest; only a command sent after it moves. A new
        # world (obstacles, a cloud) keeps the same chain and values, and is checked from
        # this tick on: a camera's every cloud must not stop the stream.
        if self._config is None or config.chain is not self._config.chain or \
                config.values is not self._config.values:
            if self._config is not None:
                self._changed_at = time.monotonic()
            self._limits = _limits(config, period)
        self._config = config
        if self._state is None or len(self._state.positions) != chain.dof:
            standing = self._robot.standing(config)
            start = config.initial_positions if standing is None else standing
            self._state = ServoState(np.array(start, dtype=float), np.zeros(chain.dof))
        elif reseed and not np.any(self._state.velocities):
            # Resumed at rest: from where joint_states say the arm is (it may have been
            # moved while paused), or where it was commanded. Resumed while still braking
            # from the pause, the commanded stream goes on: a jump to rest, or to a
            # measured state, would break the acceleration limit (a CI run: 1 rad/s in
            # one tick).
            standing = self._robot.standing(config)
            if standing is not None:
                self._state = ServoState(np.array(standing, dtype=float), np.zeros(chain.dof))
        stop_status = PAUSED if paused else STALE_COMMAND
        in_force = None
        if not paused and command is not None and command[2] > self._changed_at and \
                time.monotonic() - command[2] <= config.values['servo_command_timeout']:
            in_force = self._command_value(chain, command)
        self._state, status = servo_tick(config.solver, self._state, in_force, self._limits,
                                         stop_status)
        self._publish(config, self._state, STATUS_WORDS[status], period)
        return True

    def _command_value(self, chain, command):
        kind, value, _ = command
        if kind != 'twist':
            return value
        values, in_tip = value
        linear, angular = values[:3], values[3:]
        if in_tip:  # the tip link's axes, where the arm is commanded to be now
            rotation = forward_kinematics(chain, self._state.positions)[:3, :3]
            linear, angular = rotation @ linear, rotation @ angular
        return Twist(linear, angular)

    def _publish(self, config, state, words, period):
        chain = config.chain
        now = self._node.get_clock().now()
        stamp = now.to_msg()
        positions, velocities = state.positions.tolist(), state.velocities.tolist()
        joint_state = JointState(name=list(chain.joint_names), position=positions,
                                 velocity=velocities)
        joint_state.header.stamp = stamp
        joint_state.header.frame_id = chain.base_frame
        output = config.values['servo_output']
        if output in ('command', 'both'):
            self._command_publisher.publish(Float64MultiArray(data=positions))
        self._state_publisher.publish(joint_state)
        if output in ('trajectory', 'both'):
            self._trajectory_publisher.publish(_window(chain, state, period, now))
        if words != self._status or time.monotonic() - self._status_said >= _STATUS_PERIOD:
            self._status, self._status_said = words, time.monotonic()
            level = 'ok' if words in _AT_EASE else 'warn'
            values = {'status': words, 'positions': str([round(p, 6) for p in positions])}
            if self.tick_work:
                work = np.array(self.tick_work[-1000:])
                late = np.array(self.tick_lateness[-len(work):])
                # On time: begun and done within the tick's own period.
                values.update(p99_tick_work_ms=float(np.percentile(work, 99) * 1e3),
                              on_time_share=float(np.mean(late + work <= period)),
                              late_ticks=int(np.sum(late + work > period)),
                              ticks_total=self.ticks, late_ticks_total=self.late_ticks)
            self._status_publisher.publish(diagnostic_status(self._name, level, words, stamp,
                                                             values))


def _limits(config, period):
    values = config.values
    return ServoLimits.for_chain(
        config.chain, 1.0 / period, values['servo_velocity_scaling'],
        values['path_max_velocity'], values['servo_max_acceleration'],
        values['servo_max_linear_speed'], values['servo_max_angular_speed'],
        values['servo_joint_limit_margin'], values['servo_collision_slowdown_distance'],
        values['servo_singularity_slowdown'], values['servo_singularity_halt'],
        values['position_tolerance'], values['orientation_tolerance'])


def _window(chain, state, period, now):
    """Return the next ticks as a trajectory: this state one tick ahead, then at its velocity."""
    trajectory = JointTrajectory(joint_names=list(chain.joint_names))
    trajectory.header.stamp = now.to_msg()
    for index in range(1, TRAJECTORY_POINTS + 1):
        point = JointTrajectoryPoint(
            positions=(state.positions + state.velocities * period * (index - 1)).tolist(),
            velocities=state.velocities.tolist())
        point.time_from_start = Duration(seconds=period * index).to_msg()
        trajectory.points.append(point)
    return trajectory
