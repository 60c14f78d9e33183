"""
The baseline for the node benchmark: ik_node's topics, QoS and messages, but no IK.

It answers every goal at once with a ``JointState`` and a ``DiagnosticStatus`` written by
the same conversions ik_node uses (serialized, as ik_node publishes them), so that the
difference between the two is the solver and nothing else: what remains is the floor
rclpy itself sets on this machine.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.conversions import joint_state_bytes, status_bytes
from ik_node.core import planar_chain
from ik_node.node import spin_until_shutdown, topic_qos
import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState


class EchoNode(Node):
    """Answer each goal with a fixed joint state, the goal's stamp and an OK status."""

    def __init__(self):
        """Open the same topics as ik_node, with the same QoS."""
        super().__init__('ik_node')
        self._chain = planar_chain([1.0, 1.0, 1.0])
        self._positions = np.zeros(3)
        self._solutions = self.create_publisher(JointState, 'solution', topic_qos())
        self._statuses = self.create_publisher(DiagnosticStatus, 'status', topic_qos())
        self.create_subscription(PointStamped, 'goal', self._answer, topic_qos())
        self.create_subscription(PoseStamped, 'goal_pose', self._answer, topic_qos())
        self._name = self.get_fully_qualified_name()

    def _answer(self, goal):
        stamp = goal.header.stamp
        self._solutions.publish(joint_state_bytes(self._chain, self._positions, stamp))
        self._statuses.publish(status_bytes(self._name, 'ok', 'echo', stamp, {
            'converged': True, 'solution_published': True}))


def main():
    """Spin the echo node until interrupted."""
    rclpy.init()
    spin_until_shutdown(EchoNode())


if __name__ == '__main__':
    main()
