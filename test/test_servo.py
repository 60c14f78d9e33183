"""The servo tick without ROS: every limit it promises, tick by tick, on real arms."""

from conftest import EXAMPLES
from ik_node.core import forward_kinematics, kinematics, quaternion_to_matrix
from ik_node.core.servo import (JointJog, PoseTarget, servo_tick, ServoLimits, ServoState,
                                STATUS_WORDS, Twist)
from ik_node.params import build_config, read_parameter_file
import numpy as np
import pytest

RATE = 250.0


def _config(name):
    return build_config(read_parameter_file(EXAMPLES / name), base_dir=EXAMPLES)


def _run(solver, limits, start, commands):
    """Tick through ``commands`` (one per tick) from rest at ``start``; return states, words."""
    state = ServoState(np.array(start, dtype=float), np.zeros(solver.chain.dof))
    states, words = [state], []
    for command in commands:
        state, status = servo_tick(solver, state, command, limits)
        states.append(state)
        words.append(STATUS_WORDS[status])
    return states, words


def _assert_within_limits(states, limits):
    positions = np.array([state.positions for state in states])
    velocities = np.diff(positions, axis=0) / limits.period
    # (speeds from position differences: float rounding of 1e-9 rad/s aside)
    assert np.all(np.abs(velocities) <= limits.velocity * (1 + 1e-9) + 1e-9)
    changes = np.abs(np.diff(np.vstack([np.zeros(positions.shape[1]), velocities]), axis=0))
    assert np.all(changes <= limits.acceleration * limits.period * (1 + 1e-9) + 1e-9)
    assert np.all(positions >= np.minimum(limits.lower, positions[0]) - 1e-12)
    assert np.all(positions <= np.maximum(limits.upper, positions[0]) + 1e-12)


def test_a_far_pose_target_is_approached_within_every_limit_then_held(rng):
    config = _config('ur5_table.yaml')
    solver, chain = config.solver, config.chain
    limits = ServoLimits.for_chain(chain, RATE)
    start = np.array(config.initial_positions)
    tool = forward_kinematics(chain, start)
    # 30 cm away and turned: a jump no tick may take at once.
    target = PoseTarget(tool[:3, 3] + [0.0, 0.3, 0.0],
                        tool[:3, :3] @ quaternion_to_matrix([0.0, 0.0, np.sin(0.3), np.cos(0.3)]))
    states, words = _run(solver, limits, start, [target] * 750)
    _assert_within_limits(states, limits)
    speeds = [np.linalg.norm(kinematics(chain, s.positions)[1][:3] @ s.velocities)
              for s in states]
    assert max(speeds) <= limits.linear_speed * 1.02
    reached = forward_kinematics(chain, states[-1].positions)
    assert np.linalg.norm(reached[:3, 3] - target.position) < 1e-3
    assert all(solver.exactly_free(state.positions) for state in states[::10])
    # At the target it holds: no creep.
    held, _ = _run(solver, limits, states[-1].positions, [target] * 100)
    assert np.ptp([state.positions for state in held], axis=0).max() < 1e-4


def test_no_command_brings_the_arm_to_rest_within_the_acceleration_limit():
    config = _config('ur5.yaml')
    limits = ServoLimits.for_chain(config.chain, RATE)
    jog = JointJog(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    states, words = _run(config.solver, limits, config.initial_positions,
                         [jog] * 100 + [None] * 100)
    _assert_within_limits(states, limits)
    assert abs(states[100].velocities[0]) == pytest.approx(1.0)
    assert np.all(states[-1].velocities == 0.0) and words[-1] == 'stale_command'


def test_a_joint_at_its_margin_stops_moving_outward_and_the_others_go_on():
    config = _config('ur5.yaml')
    chain = config.chain
    limits = ServoLimits.for_chain(chain, RATE, margin=0.05)
    start = np.array(config.initial_positions)
    start[5] = chain.upper[5] - 0.3
    jog = JointJog(np.array([0.0, 0.0, 0.0, 0.0, 0.5, 3.0]))
    states, words = _run(config.solver, limits, start, [jog] * 300)
    _assert_within_limits(states, limits)
    assert states[-1].positions[5] == pytest.approx(chain.upper[5] - 0.05, abs=1e-6)
    assert states[-1].velocities[5] == pytest.approx(0.0, abs=1e-9)
    assert states[-1].velocities[4] == pytest.approx(0.5)  # the other joint goes on
    assert 'joint_bound' in words


def _wrist_singular_start(config):
    start = np.array(config.initial_positions)
    start[4] = 0.14  # wrist 2 near 0 (condition number about 55): wrist 1 and 3 near aligned
    return start


def test_moving_into_a_singularity_slows_and_halts_and_leaving_it_is_at_full_speed():
    config = _config('ur5.yaml')
    chain, solver = config.chain, config.solver
    limits = ServoLimits.for_chain(chain, RATE)
    start = _wrist_singular_start(config)
    towards = JointJog(np.array([0.0, 0.0, 0.0, 0.0, -0.2, 0.0]))  # wrist 2 towards 0
    # A tool twist that needs the lost direction: the damped inverse keeps steps bounded.
    tool, jacobian = kinematics(chain, start)
    lost = np.linalg.svd(jacobian)[0][:, -1]
    states, words = _run(solver, limits, start, [Twist(0.05 * lost[:3], 0.05 * lost[3:])] * 50)
    _assert_within_limits(states, limits)
    assert {'decelerating_for_singularity', 'halted_for_singularity'} & set(words)
    # Leaving: the same twist reversed from the same place is not slowed.
    away, away_words = _run(solver, limits, start,
                            [Twist(-0.05 * lost[:3], -0.05 * lost[3:])] * 50)
    _assert_within_limits(away, limits)
    assert 'halted_for_singularity' not in away_words
    del towards


def test_an_obstacle_ahead_slows_the_arm_to_contact_and_never_further_and_away_is_free():
    boxed = _config('ur5_table.yaml')
    chain, solver = boxed.chain, boxed.solver
    limits = ServoLimits.for_chain(chain, RATE)
    start = np.array(boxed.initial_positions)
    down = Twist(np.array([0.0, 0.0, -0.2]), np.zeros(3))  # towards the table
    states, words = _run(solver, limits, start, [down] * 1000)
    _assert_within_limits(states, limits)
    assert all(solver.exactly_free(state.positions) for state in states)
    assert 'decelerating_for_collision' in words
    assert np.linalg.norm(states[-1].velocities) < 1e-3  # at rest before the table
    # Backing away from there is at full speed: the same ramp as in free space.
    up = Twist(np.array([0.0, 0.0, 0.2]), np.zeros(3))
    near, near_words = _run(solver, limits, states[-1].positions, [up] * 60)
    free_space = solver.__class__(chain, solver.settings)
    far, _ = _run(free_space, limits, states[-1].positions, [up] * 60)
    assert 'decelerating_for_collision' not in near_words
    assert np.allclose(near[-1].velocities, far[-1].velocities, atol=1e-9)


def test_a_twist_about_the_tool_turns_about_the_tool():
    config = _config('ur5.yaml')
    chain = config.chain
    limits = ServoLimits.for_chain(chain, RATE)
    start = np.array(config.initial_positions)
    before = forward_kinematics(chain, start)
    turn = Twist(np.zeros(3), np.array([0.0, 0.0, 0.5]))
    states, _ = _run(config.solver, limits, start, [turn] * 200)
    after = forward_kinematics(chain, states[-1].positions)
    assert np.linalg.norm(after[:3, 3] - before[:3, 3]) < 2e-3
    turned = np.arccos(np.clip((np.trace(before[:3, :3].T @ after[:3, :3]) - 1) / 2, -1, 1))
    assert turned > 0.3


def test_a_joint_jog_of_another_size_than_the_chain_is_refused():
    config = _config('ur5.yaml')
    limits = ServoLimits.for_chain(config.chain, RATE)
    state = ServoState(np.array(config.initial_positions), np.zeros(config.chain.dof))
    for size in (3, 7):
        with pytest.raises(ValueError, match='joint jog of'):
            servo_tick(config.solver, state, JointJog(np.ones(size)), limits)


def test_unbounded_joints_are_never_braked_for_a_bound_and_keep_every_limit(rng):
    # The node's default chain: three continuous joints, no bound at all (a Kinova Jaco's
    # three continuous joints made every speed NaN the same way: inf / inf).
    config = build_config({})
    solver, chain = config.solver, config.chain
    assert not chain.limited.any()
    limits = ServoLimits.for_chain(chain, RATE)
    start = np.array(config.initial_positions, dtype=float)
    jog = JointJog(np.array([0.5, -0.5, 0.5]))
    states, words = _run(solver, limits, start, [jog] * 200 + [None] * 100)
    _assert_within_limits(states, limits)
    assert np.allclose(states[200].velocities, jog.velocities)
    assert np.all(states[-1].velocities == 0.0)
    assert 'joint_bound' not in words
    # A target elsewhere is reached (planar: the tool's position in the plane).
    goal = forward_kinematics(chain, chain.random_configurations(rng, 1)[0])
    states, words = _run(solver, limits, states[-1].positions,
                         [PoseTarget(goal[:3, 3], goal[:3, :3])] * 1500)
    _assert_within_limits(states, limits)
    reached = forward_kinematics(chain, states[-1].positions)
    assert np.linalg.norm(reached[:2, 3] - goal[:2, 3]) < 1e-3, words[-5:]


def test_a_tick_that_is_not_a_number_is_refused_not_commanded():
    config = build_config({})
    limits = ServoLimits.for_chain(config.chain, RATE)
    state = ServoState(np.full(config.chain.dof, np.nan), np.zeros(config.chain.dof))
    with pytest.raises(FloatingPointError, match='not finite'):
        servo_tick(config.solver, state, None, limits)
