"""
The peers, run on the same goals and seeds as ik_node: TRAC-IK, robotics-toolbox, ikpy.

Each adapter turns a goal and a seed into a joint vector (or None) and claims nothing
else: success is judged by ``bench.chains.check``.
"""

import os
import re
import tempfile
import warnings

import numpy as np

# TRAC-IK as its own benchmark runs it: 5 ms budget, 1e-5 tolerance, Speed mode.
TRAC_IK_TIMEOUT = 0.005
TRAC_IK_EPSILON = 1e-5
# robotics-toolbox's default tol=1e-6 bounds E = e^T e / 2, which lets about half of its
# "successes" miss 1e-4 m; this bound makes its answers pass the same check as ours.
RTB_TOLERANCE = 1e-12


class TracIK:
    """TRAC-IK through pytracik."""

    name = 'TRAC-IK'
    detail = f'pytracik, {TRAC_IK_TIMEOUT * 1e3:g} ms, eps {TRAC_IK_EPSILON:g}, Speed'

    def __init__(self, bench_chain, mode='Speed'):
        """Load the chain; ``mode`` is TRAC-IK's SolveType: Speed, Distance, Manip1, ..."""
        import pytracik
        self._pytracik = pytracik
        self._solver = pytracik.TRAC_IK(bench_chain.base, bench_chain.tip, bench_chain.urdf,
                                        TRAC_IK_TIMEOUT, TRAC_IK_EPSILON,
                                        getattr(pytracik.SolveType, mode))
        # pytracik's parser can read limits as zero (the Panda's <safety_controller>).
        chain = bench_chain.chain
        pytracik.set_joint_limits(self._solver, list(chain.lower), list(chain.upper))

    def solve(self, position, quaternion, seed):
        """Return TRAC-IK's answer; pytracik puts its return code first."""
        out = self._pytracik.ik(self._solver, np.asarray(seed, dtype=float), *position,
                                *quaternion)
        return None if out[0] < 0 else out[1:]


class RoboticsToolbox:
    """robotics-toolbox-python's C++ ``ik_LM``."""

    name = 'rtb ik_LM'
    detail = f'roboticstoolbox-python C++ ik_LM, tol {RTB_TOLERANCE:g}'

    def __init__(self, bench_chain):
        import roboticstoolbox as rtb
        from roboticstoolbox.models.URDF.URDFRobot import _links_from_urdf
        from roboticstoolbox.tools.urdf import URDF
        # Loading by path runs xacro, which looks for mesh packages: hand it the text.
        text = re.sub(r'<(visual|collision)>.*?</\1>', '', bench_chain.urdf, flags=re.S)
        links, name = _links_from_urdf(URDF.loadstr(text, None))[:2]
        self._ets = rtb.Robot(links, name=name).ets(start=bench_chain.base,
                                                    end=bench_chain.tip)

    def solve(self, position, quaternion, seed):
        """Return ik_LM's answer for the pose."""
        from ik_node.core import quaternion_to_matrix
        target = np.eye(4)
        target[:3, :3] = quaternion_to_matrix(np.asarray(quaternion))
        target[:3, 3] = position
        solution = self._ets.ik_LM(target, q0=np.asarray(seed, dtype=float),
                                   tol=RTB_TOLERANCE, joint_limits=True)
        return solution.q if solution.success else None


class IKPy:
    """ikpy, full orientation mode."""

    name = 'ikpy'
    detail = 'ikpy, orientation_mode="all"'

    def __init__(self, bench_chain):
        warnings.filterwarnings('ignore', module='ikpy')
        import ikpy.chain
        handle, path = tempfile.mkstemp(suffix='.urdf')
        try:
            with os.fdopen(handle, 'w') as stream:
                stream.write(bench_chain.urdf)
            self._chain = ikpy.chain.Chain.from_urdf_file(path, base_elements=['bench_root'])
        finally:
            os.unlink(path)
        names = list(bench_chain.chain.joint_names)
        self._active = [link.name in names for link in self._chain.links]
        self._chain.active_links_mask = np.array(self._active)
        self._dof = len(names)

    def solve(self, position, quaternion, seed):
        """Return ikpy's answer for the pose."""
        from ik_node.core import quaternion_to_matrix
        initial = np.zeros(len(self._active))
        initial[np.array(self._active)] = seed
        full = self._chain.inverse_kinematics(
            target_position=np.asarray(position),
            target_orientation=quaternion_to_matrix(np.asarray(quaternion)),
            orientation_mode='all', initial_position=initial)
        return np.asarray(full)[np.array(self._active)]


PEERS = (TracIK, RoboticsToolbox, IKPy)
