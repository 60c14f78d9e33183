"""
``ros2 run ik_node reach_markers MAP.h5``: a reachability map in RViz.

A small node of its own, not a room of ``ik_node``'s: it reads the map once, publishes
it on ``reachability`` as a latched (transient local) ``visualization_msgs/MarkerArray``
in the map's base frame, so an RViz started later still gets it, and spins until
Ctrl-C. A corrupt or foreign file is one line on stderr and exit status 2.
"""

import argparse
import sys

from ik_node.conversions import reachability_markers
from ik_node.files import CommandError
from ik_node.maps import read_map

__all__ = ['main', 'TOPIC']

TOPIC = 'reachability'


def main(argv=None):
    """
    Publish a map until Ctrl-C; return the exit status.

    :param argv: arguments without the program name (ROS arguments allowed)
    :return: 0 after Ctrl-C, 2 on a bad map file
    """
    import rclpy
    from rclpy.utilities import remove_ros_args
    arguments = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(
        prog='reach_markers', description='Publish a reachability map (HDF5) as RViz markers '
                                          f'on {TOPIC} (transient local).')
    parser.add_argument('map', help='HDF5 map written by python -m ik_node reach')
    options = parser.parse_args(remove_ros_args(['reach_markers', *arguments])[1:])
    try:
        reach_map = read_map(options.map)
    except CommandError as error:
        print(f'reach_markers: error: {error}', file=sys.stderr)
        return 2
    from ik_node.node import spin_until_shutdown
    from ik_node.node.topics import latched_qos
    from visualization_msgs.msg import MarkerArray
    rclpy.init(args=['reach_markers', *arguments])
    node = rclpy.create_node('reach_markers')
    try:
        publisher = node.create_publisher(MarkerArray, TOPIC, latched_qos())
        publisher.publish(reachability_markers(reach_map.centres, reach_map.index,
                                               reach_map.resolution, reach_map.base_frame,
                                               node.get_clock().now().to_msg()))
        node.get_logger().info(f'published {len(reach_map.index)} voxels of {options.map} '
                               f'on {TOPIC} in frame {reach_map.base_frame}')
    except KeyboardInterrupt:  # Ctrl-C before the spin: as clean an exit as during it
        node.destroy_node()
        rclpy.try_shutdown()
        return 0
    spin_until_shutdown(node)
    return 0
