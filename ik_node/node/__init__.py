"""
The ROS 2 node ``ik_node``: goals and paths in, joint states and trajectories out.

Six rooms, each a module of this package:

- ``robot.RobotModel`` owns the robot model (the chain and solver of a ``Config``) and
  swaps it whole, fed by parameters, ``robot_description`` and ``joint_states``;
- ``goals.GoalServer`` serves ``goal`` and ``goal_pose`` on ``solution`` (queue,
  batches, long solves);
- ``paths.PathServer`` serves ``goal_path`` on ``trajectory``;
- ``cloud.CloudListener`` takes ``collision_cloud`` (PointCloud2), builds each cloud
  off the executor and swaps it into the robot model;
- ``servo.ServoRoom`` turns a stream of ``servo_pose``, ``servo_twist`` and
  ``servo_joint_jog`` commands into a joint command every tick (``servo_command``,
  ``servo_state``), within every limit;
- ``diagnostics.Diagnostics`` answers every goal and path on ``status`` with its stamp
  and reports on /diagnostics; ``answers.AnswerMemory`` keeps the recent answers, so a
  resent request is answered again, not solved again.

The node is glue: parameters -> ``Config`` (``params``), message -> goal array
(``conversions``), solve (``core``), result -> messages (``conversions``).
"""

import time

from ik_node.core import IKError
from ik_node.core.warm import kernels_cached, warm_up
from ik_node.node.cloud import CloudListener
from ik_node.node.diagnostics import Diagnostics, Report
from ik_node.node.goals import GoalServer
from ik_node.node.paths import PathServer
from ik_node.node.robot import RobotModel
from ik_node.node.servo import ServoRoom
from ik_node.node.topics import (DIAGNOSTICS_PERIOD, INLINE_SECONDS, JOINT_STATE_MAX_AGE,
                                 PATH_QUEUE_DEPTH, QUEUE_DEPTH, topic_qos)
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

__all__ = ['COMPILE_SECONDS', 'DIAGNOSTICS_PERIOD', 'IKNode', 'INLINE_SECONDS', 'USAGE',
           'JOINT_STATE_MAX_AGE', 'main', 'PATH_QUEUE_DEPTH', 'QUEUE_DEPTH',
           'spin_until_shutdown', 'topic_qos']

#: What ``ik_node --help`` prints.
USAGE = """usage: ros2 run ik_node ik_node [--ros-args -p NAME:=VALUE ... --params-file FILE]

Serve Newton IK for one serial arm over ROS 2: goals (goal, goal_pose), Cartesian paths
(goal_path), servo streams (servo_pose, servo_twist, servo_joint_jog), obstacles
(collision_objects) and camera clouds (collision_cloud) in; solution, trajectory,
servo_command, status and /diagnostics out. With no arguments: a planar chain of three
1 m links.

  --ros-args -p urdf_file:=arm.urdf -p base_link:=base -p tip_link:=tool0
  --ros-args --params-file share/ik_node/msg_examples/panda.yaml

Every parameter, with its unit and range: docs/parameters.md (or ros2 param describe).
Large camera clouds: FASTRTPS_DEFAULT_PROFILES_FILE=share/ik_node/dds/large_data.xml.
Documentation: README.md and docs/ in the package's share folder."""
#: What a first compile of the kernels takes on a 2-core machine, in [s], for the log
#: (two processes, ``warm``; 220 s on one core).
COMPILE_SECONDS = 120


class IKNode(Node):
    """Serve Newton IK solutions for one robot model, rebuilt whole when it changes."""

    def __init__(self, **kwargs):
        """
        Declare every parameter, build the robot model, and open the topics.

        :raises IKError: the parameters do not describe a usable chain
        :raises ParameterException: a parameter override has the wrong type or range
        """
        super().__init__('ik_node', **kwargs)
        self.robot = RobotModel(self, Report())
        # Compile the solver's kernels, or load them from numba's cache, before the goal
        # topics open: the first goal is answered as fast as the hundredth.
        if not kernels_cached():
            self.get_logger().info(
                f'compiling solver kernels (first start on this machine, about '
                f'{COMPILE_SECONDS} s; `python -m ik_node warm` fills the cache ahead)')
        start = time.perf_counter()
        warm_up()
        self.get_logger().info(f'solver kernels ready in {time.perf_counter() - start:.2f} s')
        self.diagnostics = Diagnostics(self, self.robot)
        self.robot.start(self.diagnostics)
        self.cloud = CloudListener(self, self.robot, self.diagnostics)
        self.goals = GoalServer(self, self.robot, self.diagnostics, self.cloud)
        self.paths = PathServer(self, self.robot, self.diagnostics, self.cloud)
        self.servo = ServoRoom(self, self.robot)
        self.robot.world_changed = self.goals.show_world
        self.get_logger().info(f'serving {self.robot.describe(self.robot.config)}')

    def destroy_node(self):
        """Stop the solver and path threads, then destroy the node."""
        self.goals.stop()
        self.paths.stop()
        self.servo.stop()
        self.cloud.stop()
        return super().destroy_node()


def main(args=None):
    """
    Run the node until shut down; return the exit status.

    :param args: command-line arguments for rclpy; default ``sys.argv``
    :return: 0 after a clean shutdown, 1 when the parameters describe no usable chain
    """
    import sys
    arguments = sys.argv[1:] if args is None else list(args)
    own = arguments[:arguments.index('--ros-args')] if '--ros-args' in arguments else arguments
    if '-h' in own or '--help' in own:
        print(USAGE)
        return 0
    rclpy.init(args=args)
    try:
        node = IKNode()
    except (IKError, ParameterException) as error:
        rclpy.logging.get_logger('ik_node').error(f'cannot start: {error}')
        rclpy.try_shutdown()
        return 1
    except KeyboardInterrupt:  # Ctrl-C while starting (a fit, a compile): a clean exit
        rclpy.try_shutdown()
        return 0
    spin_until_shutdown(node)
    return 0


def spin_until_shutdown(node):
    """Spin ``node`` until Ctrl-C or an external shutdown, then destroy it and shut down."""
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
