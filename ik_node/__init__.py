"""ik_node: Newton inverse kinematics for serial arms, served over ROS 2."""
