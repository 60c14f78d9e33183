"""Install ik_node as an ament_python package (colcon) or a plain Python package (pip)."""

from glob import glob
import os
from pathlib import Path
import re
import subprocess
import sys

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

PACKAGE = 'ik_node'
MAPS = ['h5py', 'matplotlib', 'dask[distributed]']


def _version():
    """Return package.xml's version: said there only (a test holds ik_node.__version__ to it)."""
    text = (Path(__file__).resolve().parent / 'package.xml').read_text()
    return re.search(r'<version>\s*([^<\s]+)\s*</version>', text).group(1)


def _compile_kernels(library):
    """
    Compile the solver's kernels for the installed files, or load them from the cache.

    The compiled cache is keyed by a digest of the kernel sources (ik_node/core/
    kernel_cache.py), so an install of sources compiled before loads in a second, and
    the first ``ros2 run`` of new sources does not compile. A build that cannot compile
    (no numba yet) still installs: the node then compiles at its first start, and says so.
    """
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [library, os.environ.get('PYTHONPATH', '')]))
    done = subprocess.run([sys.executable, '-m', PACKAGE, 'warm'], env=env, cwd=library,
                          capture_output=True, text=True)
    print(done.stderr.strip() or f'{PACKAGE}: kernels not compiled at install (exit '
          f'{done.returncode}); they compile at the first start', file=sys.stderr)


class InstallAndCompile(install):
    """``setup.py install`` (colcon build), then the kernels compiled where installed."""

    def run(self):
        """Install, then compile unless this install only stages a wheel or a root."""
        super().run()
        if self.root is None:
            _compile_kernels(self.install_lib)


class DevelopAndCompile(develop):
    """``setup.py develop`` (colcon build --symlink-install), then the kernels compiled."""

    def run(self):
        """Link the sources, then compile them in place."""
        super().run()
        if not self.uninstall:
            _compile_kernels(os.path.abspath(os.path.dirname(__file__)))


setup(
    name=PACKAGE,
    version=_version(),
    packages=find_packages(exclude=['test', 'bench', 'bench.*']),
    # The sphere fits of the shipped robots (ik_node/core/spheres.py, SHIPPED_FITS).
    package_data={'ik_node.core': ['fits/*.npy']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml', 'README.md', 'CHANGELOG.rst']),
        (f'share/{PACKAGE}/msg_examples', sorted(glob('msg_examples/*'))),
        # The Fast DDS profile for large clouds (dds/large_data.xml says why).
        (f'share/{PACKAGE}/dds', ['dds/large_data.xml']),
        (f'share/{PACKAGE}/docs', sorted(glob('docs/*.md'))),
        (f'share/{PACKAGE}/robots', sorted(glob('robots/*.*'))),
        (f'share/{PACKAGE}/robots/meshes/panda', sorted(glob('robots/meshes/panda/*'))),
        (f'share/{PACKAGE}/robots/meshes/ur5', sorted(glob('robots/meshes/ur5/*'))),
    ],
    # ROS packages come from rosdep (package.xml) or, off a ROS machine, from the
    # ros-jazzy-* wheels of requirements-ros.txt that dev.sh installs.
    # numba compiles the solver's kernels (ik_node/core/kernel/); trimesh reads the
    # collision meshes a URDF names (ik_node/core/collision.py): STL, OBJ and PLY itself,
    # DAE (Collada) through pycollada; python-fcl checks the real meshes where the spheres
    # touch (ik_node/core/exact.py: the link pairs of a robot without an SRDF, the answers
    # the spheres refused).
    install_requires=['setuptools', 'numpy', 'PyYAML', 'numba', 'trimesh', 'pycollada',
                      'python-fcl'],
    extras_require={
        # Reachability maps (python -m ik_node reach): the file, its picture, clusters.
        # Extras, not dependencies: the node and the other commands never import them.
        'maps': MAPS,
        'run': MAPS,
        # pytest-xdist: dev.sh test runs three workers, each on a ROS domain of its own.
        'test': [*MAPS, 'pytest', 'pytest-xdist', 'hypothesis', 'colcon-common-extensions',
                 'flake8', 'flake8-builtins', 'flake8-comprehensions', 'flake8-docstrings',
                 'flake8-import-order', 'flake8-quotes', 'pydocstyle'],
        # pin (pinocchio + coal): the exact mesh collision check, the benchmark's truth;
        # eaik: the UR5's analytic branches, the truth of solve_all; toppra: the reference
        # of the trajectory timing (the node's own TOPP-RA is in the kernel);
        # example-robot-data: arms the package does not ship (bench/robot_bench.py);
        # scipy: the families of a Panda goal's answers (bench/prefer_bench.py).
        'bench': [*MAPS, 'pytracik', 'ikpy', 'roboticstoolbox-python', 'pin', 'eaik',
                  'toppra', 'example-robot-data', 'scipy'],
    },
    zip_safe=True,
    maintainer='ik_node developers',
    maintainer_email='dev@ik-node.invalid',
    description='Newton inverse kinematics for serial arms, served over ROS 2.',
    license='Apache-2.0',
    tests_require=['pytest'],
    cmdclass={'install': InstallAndCompile, 'develop': DevelopAndCompile},
    entry_points={
        'console_scripts': [
            'ik_node = ik_node.node:main',
            'ik_request = ik_node.client:main',
            'reach_markers = ik_node.reach_markers:main',
        ],
    },
)
