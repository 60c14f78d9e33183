"""ik_node: Newton inverse kinematics for serial arms, served over ROS 2."""

#: The release, as package.xml and setup.py give it.
__version__ = '0.2.5'
