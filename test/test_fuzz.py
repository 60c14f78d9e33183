"""
Property-based fuzzing of the whole core: random chains, goals of any magnitude, any seed.

Chains are random planar link vectors or random URDFs (random joint types, axes, origins
and limits); goals span 1e-300 to 1e300 m; seeds lie anywhere. Whatever comes in, the
solver raises only the documented ``IKError`` subclasses, answers are finite and within
limits, ``converged`` holds only when an independent FK agrees, and a batch gives bit for
bit the answers of single solves, for every method. Seeded (derandomized), so a failure
reproduces.
"""

import math

from hypothesis import event, given, HealthCheck, reject, settings, strategies as st
from ik_node.core import (chain_from_urdf, IKError, link_vector_chain, METHODS, Solver,
                          SolverSettings)
from ik_node.core.rotations import axis_angle_to_matrix, quaternion_to_matrix, rpy_to_matrix
import numpy as np
import pytest

_EXAMPLES = 2500
_magnitudes = st.floats(-300.0, 300.0)
_signs = st.sampled_from([-1.0, 1.0])


@st.composite
def _any_magnitude(draw):
    """Draw a number of any size from 1e-300 to 1e300, or 0, or an everyday one."""
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return 0.0
    if kind == 1:
        return draw(st.floats(-3.0, 3.0))
    return draw(_signs) * 10.0 ** draw(_magnitudes)


def _numbers(values):
    return ' '.join(repr(float(v)) for v in values)


@st.composite
def _urdf_chains(draw):
    count = draw(st.integers(1, 7))
    links = ''.join(f'<link name="l{i}"/>' for i in range(count + 2))
    joints = []
    for index in range(count):
        joint_type = draw(st.sampled_from(['revolute', 'continuous', 'prismatic', 'fixed']))
        axis = draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
            lambda a: math.sqrt(sum(v * v for v in a)) > 1e-3))
        xyz = draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
        rpy = draw(st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3))
        low = draw(st.floats(-4.0, 4.0))
        high = low + draw(st.floats(0.0, 7.0))
        joints.append(
            f'<joint name="j{index}" type="{joint_type}"><parent link="l{index}"/>'
            f'<child link="l{index + 1}"/><origin xyz="{_numbers(xyz)}" rpy="{_numbers(rpy)}"/>'
            f'<axis xyz="{_numbers(axis)}"/><limit lower="{low!r}" upper="{high!r}"/></joint>')
    tool = draw(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
    joints.append(f'<joint name="tool" type="fixed"><parent link="l{count}"/>'
                  f'<child link="l{count + 1}"/><origin xyz="{_numbers(tool)}"/></joint>')
    text = f'<robot name="fuzz">{links}{"".join(joints)}</robot>'
    try:
        return chain_from_urdf(text, 'l0', f'l{count + 1}')
    except IKError as error:
        # Only one refusal is possible here: every joint drawn was fixed.
        assert 'no movable joint' in str(error)
        reject()


@st.composite
def _planar_chains(draw):
    vectors = draw(st.lists(st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=2),
                            min_size=1, max_size=8))
    return link_vector_chain(vectors)


def _reference_tool(chain, q):
    """FK written from the chain's joints with numpy, independent of the compiled kernel."""
    frame = np.eye(4)
    for joint, value in zip(chain.joints, q):
        motion = np.eye(4)
        if joint.joint_type == 'prismatic':
            motion[:3, 3] = value * joint.axis
        else:
            motion[:3, :3] = axis_angle_to_matrix(joint.axis, value)
        frame = frame @ joint.origin @ motion
    return frame @ chain.tool


def _rotation_angle(a, b):
    cosine = (np.trace(a @ b.T) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cosine)))


@st.composite
def _cases(draw):
    chain = draw(st.one_of(_urdf_chains(), _planar_chains()))
    method = draw(st.sampled_from(METHODS))
    respect_limits = draw(st.booleans())
    count = 3
    positions = [[draw(_any_magnitude()) for _ in range(chain.goal_size)] for _ in range(count)]
    pose = not chain.planar and draw(st.booleans())
    orientations = [[draw(_any_magnitude()) for _ in range(4)] for _ in range(count)] \
        if pose else None
    seeds = [[draw(st.floats(-10.0, 10.0)) for _ in range(chain.dof)] for _ in range(count)]
    return chain, method, respect_limits, positions, orientations, seeds


@settings(max_examples=_EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(_cases())
def test_any_input_gives_a_documented_error_or_an_honest_answer(case):
    chain, method, respect_limits, positions, orientations, seeds = case
    # A budget the clock never ends, so batch and single answers must agree exactly.
    solver = Solver(chain, SolverSettings(method=method, max_iterations=40, max_restarts=2,
                                          timeout=30.0, respect_limits=respect_limits))
    accepted, singles = [], []
    for index in range(len(positions)):
        orientation = None if orientations is None else orientations[index]
        try:
            singles.append(solver.solve(positions[index], orientation, seeds[index]))
        except IKError:
            continue  # documented: a goal beyond the magnitude limit, or a zero quaternion
        accepted.append(index)
    event(f'{len(accepted)} of {len(positions)} goals accepted')
    if len(accepted) < len(positions):
        with pytest.raises(IKError):
            solver.solve_batch(positions, orientations, seeds)
    if not accepted:
        return
    kept_orientations = None if orientations is None else np.asarray(orientations)[accepted]
    batch = solver.solve_batch(np.asarray(positions)[accepted], kept_orientations,
                               np.asarray(seeds)[accepted])
    for row, (index, single) in enumerate(zip(accepted, singles)):
        event(f'converged: {single.converged}')
        assert np.array_equal(single.positions, batch.positions[row])
        assert (single.converged, single.reason, single.iterations, single.restarts) == (
            bool(batch.converged[row]), batch.reasons[row], batch.iterations[row],
            batch.restarts[row])
        assert single.position_error == batch.position_error[row]
        assert single.orientation_error == batch.orientation_error[row]
        assert np.all(np.isfinite(single.positions))
        assert math.isfinite(single.position_error) and math.isfinite(single.orientation_error)
        if respect_limits:
            assert chain.within_limits(single.positions)
        tool = _reference_tool(chain, single.positions)
        reached = np.linalg.norm(tool[:chain.goal_size, 3] - np.asarray(positions[index]))
        # The reported error is the true one, converged or not.
        assert abs(reached - single.position_error) <= 1e-9 * max(1.0, reached)
        if single.converged:
            assert reached < solver.settings.position_tolerance
            if orientations is not None:
                quaternion = np.asarray(orientations[index], dtype=float)
                quaternion = quaternion / np.max(np.abs(quaternion))
                goal = quaternion_to_matrix(quaternion / np.linalg.norm(quaternion))
                assert _rotation_angle(tool[:3, :3], goal) < \
                    solver.settings.orientation_tolerance + 1e-9


def test_the_reference_fk_is_the_urdf_convention():
    """The fuzz test's own FK, checked once by hand: rpy then a turn about z."""
    chain = chain_from_urdf(
        '<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<origin xyz="1 0 0" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 1"/>'
        '<limit lower="-3" upper="3"/></joint>'
        '<joint name="t" type="fixed"><parent link="b"/><child link="c"/>'
        '<origin xyz="0.5 0 0"/></joint></robot>', 'a', 'c')
    tool = _reference_tool(chain, [math.pi / 2])
    # The base turns the frame by 90 degrees, the joint by 90 more: the tool points -x.
    assert np.allclose(tool[:3, 3], [0.5, 0.0, 0.0], atol=1e-12)
    assert np.allclose(tool[:3, :3], rpy_to_matrix(0.0, 0.0, math.pi), atol=1e-12)
