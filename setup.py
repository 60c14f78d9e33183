"""Install ik_node as an ament_python package (colcon) or a plain Python package (pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'ik_node'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench', 'bench.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml', 'README.md']),
        (f'share/{PACKAGE}/msg_examples', sorted(glob('msg_examples/*'))),
        (f'share/{PACKAGE}/robots', sorted(glob('robots/*.*'))),
        (f'share/{PACKAGE}/robots/meshes/panda', sorted(glob('robots/meshes/panda/*'))),
        (f'share/{PACKAGE}/robots/meshes/ur5', sorted(glob('robots/meshes/ur5/*'))),
    ],
    # ROS packages come from rosdep (package.xml) or, off a ROS machine, from the
    # ros-jazzy-* wheels of requirements-ros.txt that dev.sh installs.
    # numba compiles the solver's kernel (ik_node/core/kernel.py); trimesh reads the
    # collision meshes a URDF names (ik_node/core/collision.py).
    install_requires=['setuptools', 'numpy', 'PyYAML', 'numba', 'trimesh'],
    extras_require={
        'run': [],
        'test': ['pytest', 'hypothesis', 'colcon-common-extensions', 'flake8', 'flake8-builtins',
                 'flake8-comprehensions', 'flake8-docstrings', 'flake8-import-order',
                 'flake8-quotes', 'pydocstyle'],
        # pin (pinocchio + coal): the exact mesh collision check, the benchmark's truth.
        'bench': ['pytracik', 'ikpy', 'roboticstoolbox-python', 'matplotlib', 'pin'],
    },
    zip_safe=True,
    maintainer='ik_node developers',
    maintainer_email='dev@ik-node.invalid',
    description='Newton inverse kinematics for serial arms, served over ROS 2.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'ik_node = ik_node.node:main',
            'ik_request = ik_node.client:main',
        ],
    },
)
