"""
The servo, RelaxedIK-style: target streams in, the commanded joint stream judged.

Streams on the UR5 on its table and the Panda before its shelf, a target every tick at
250 Hz: figure-eights and a circle at two speeds, teleoperation (a jittery device's random
walk, and a hand's smooth one), a pass
through a wrist singularity, a target driven into the obstacle, and a 30 cm jump. The
commanded stream is judged by what a controller sees: position and orientation error on
the feasible ticks (the target has a collision-free answer and moves no faster than the
tool may), jerk, steps beyond a joint's velocity limit (discontinuities), velocity changes
beyond the acceleration limit, states in collision by pinocchio + coal (self and world).
Peer on the same streams: TRAC-IK solving every tick from its last answer (what a user
gets from an IK solver called at the controller's rate, RelaxedIK's baseline). Then the
node over DDS: one stream sent from another process to the servo and to the node's own
goal topic (the other peer: what a user streaming targets at the node got before the
servo), and the ticks' work and lateness at 250 and 1000 Hz, collision checking on.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from bench.chains import BenchChain, path_only_urdf
from bench.collision_bench import ExactCheck, EXAMPLES, ROOT
from bench.peers import TracIK
from ik_node.core import forward_kinematics, matrix_to_quaternion, quaternion_to_matrix
from ik_node.core.rotations import rotation_error
from ik_node.core.servo import (moving_target, PoseTarget, servo_tick, ServoLimits, ServoState,
                                STATUS_WORDS)
from ik_node.params import build_config, read_parameter_file
import numpy as np

RATE = 250.0
SCENES = (('UR5 on a table', 'ur5_table.yaml', 4), ('Panda before a shelf', 'panda_shelf.yaml', 5))
#: Where a stream starts: the UR5 at its initial_positions, the Panda at its ready pose
#: (franka's), free of the shelf in front of it.
READY = {'panda_hand': [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]}


def _turned(rotation, vector):
    """Return ``rotation`` turned by a rotation vector given in the base frame."""
    angle = np.linalg.norm(vector)
    if angle == 0.0:
        return rotation
    axis = vector / angle
    quaternion = [*(np.sin(angle / 2) * axis), np.cos(angle / 2)]
    return quaternion_to_matrix(quaternion) @ rotation


def _axis_turn(angle):
    return quaternion_to_matrix([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def _streams(config, wrist, rng):
    """Return {name: (T, 3) positions, (T, 3, 3) rotations} of target streams at RATE."""
    chain = config.chain
    start = np.array(READY.get(chain.tip_frame, config.initial_positions), dtype=float)
    home = forward_kinematics(chain, start)
    centre, rotation = home[:3, 3], home[:3, :3]
    streams = {}
    for name, size, period in (('figure-eight 10 cm, 8 s', 0.10, 8.0),
                               ('figure-eight 10 cm, 3 s', 0.10, 3.0),
                               ('circle 8 cm, 4 s', 0.08, 4.0)):
        t = np.arange(int(period * RATE)) / RATE
        phase = 2 * np.pi * t / period
        if name.startswith('circle'):
            offsets = np.column_stack([size * np.sin(phase), size * (1 - np.cos(phase)),
                                       np.zeros_like(t)])
        else:
            offsets = np.column_stack([np.zeros_like(t), size * np.sin(phase),
                                       0.5 * size * np.sin(2 * phase)])
        turns = np.array([rotation @ _axis_turn(0.2 * np.sin(p)) for p in phase])
        streams[name] = (centre + offsets, turns)
    # A teleoperator's hand: a velocity that wanders, bounded at 0.2 m/s, its changes
    # white noise of 5 m/s^2 a tick (a jittery device: no arm at 5 rad/s^2 follows it
    # exactly), then a hand's own motion, its acceleration wandering smoothly (a quarter
    # second's memory, some 1 m/s^2), from rest.
    for name, smooth in (('random-walk teleop, 8 s', False), ('smooth teleop, 8 s', True)):
        velocity, acceleration, position, positions = np.zeros(3), np.zeros(3), centre.copy(), []
        for _ in range(int(8 * RATE)):
            if smooth:
                acceleration += -acceleration * 4.0 / RATE + rng.normal(0, 0.1, 3)
                velocity = np.clip(velocity + acceleration / RATE, -0.2, 0.2)
            else:
                velocity = np.clip(velocity + rng.normal(0, 0.02, 3), -0.2, 0.2)
            velocity -= 0.5 * (position - centre) / RATE  # drawn back towards the middle
            position = position + velocity / RATE
            positions.append(position.copy())
        streams[name] = (np.array(positions), np.repeat(rotation[None], len(positions), axis=0))
    # Through a wrist singularity: the pose of the start with the wrist straightened.
    singular = start.copy()
    singular[wrist] = 0.0
    through = forward_kinematics(chain, singular)
    line = np.linspace(0.0, 1.0, int(3 * RATE))[:, None]
    turn = rotation_error(rotation, through[:3, :3])  # the turn between, in the base frame
    streams['through a wrist singularity, 3 s'] = (
        centre + line * (through[:3, 3] - centre),
        np.array([_turned(rotation, share * turn) for share in line[:, 0]]))
    # Into the obstacle: 60 cm towards the nearest one's centre.
    nearest = min(config.solver.world.obstacles,
                  key=lambda item: np.linalg.norm(item.pose[:3, 3] - centre))
    heading = nearest.pose[:3, 3] - centre
    into = centre + line * 0.6 * heading / np.linalg.norm(heading)
    streams['into the obstacle, 3 s'] = (into, np.repeat(rotation[None], len(into), axis=0))
    # A 30 cm jump after half a second, then held for 2.5 s.
    jump = np.repeat(centre[None], int(3 * RATE), axis=0)
    jump[int(0.5 * RATE):] += [0.0, 0.3, 0.0]
    streams['30 cm jump'] = (jump, np.repeat(rotation[None], len(jump), axis=0))
    return start, streams


def _feasible(config, positions, rotations, limits):
    """Tell, per tick, whether the target can be followed: free answer, trackable speed."""
    solver = config.solver
    speed = np.linalg.norm(np.diff(positions, axis=0, prepend=positions[:1]), axis=1) * RATE
    # The tool catches up after a move faster than it may go: not feasible for 2 s.
    fast = np.convolve(speed > limits.linear_speed * 1.01, np.ones(int(2 * RATE)),
                       mode='full')[:len(speed)] > 0
    feasible = np.zeros(len(positions), dtype=bool)
    seed = np.array(READY.get(config.chain.tip_frame, config.initial_positions), dtype=float)
    for index in range(0, len(positions), 10):
        result = solver.solve(positions[index], matrix_to_quaternion(rotations[index]), seed)
        ok = result.converged
        if ok:
            seed = result.positions
        feasible[index:index + 10] = ok
    return feasible & ~fast


def _judge(config, exact, joint_stream, positions, rotations, feasible, limits):
    """Judge a stream of the start then one state a tick against the targets."""
    chain = config.chain
    tool = forward_kinematics(chain, joint_stream[1:])
    position_error = np.linalg.norm(tool[:, :3, 3] - positions, axis=1)
    orientation_error = np.linalg.norm(rotation_error(tool[:, :3, :3], rotations), axis=1)
    # From rest at the start: velocities a tick, then their changes.
    velocity = np.vstack([np.zeros(chain.dof), np.diff(joint_stream, axis=0) * RATE])
    acceleration = np.diff(velocity, axis=0) * RATE
    jerk = np.diff(acceleration, axis=0) * RATE
    discontinuities = int(np.sum(np.any(np.abs(velocity) > limits.velocity * (1 + 1e-6) + 1e-9,
                                        axis=1)))
    acceleration_violations = int(np.sum(np.any(
        np.abs(acceleration) > limits.acceleration * (1 + 1e-6) + 1e-6, axis=1)))
    collisions = int(sum(exact.collides(q) for q in joint_stream[1:]))
    chosen = feasible if np.any(feasible) else np.zeros(len(feasible), dtype=bool)
    return {
        'mean position error [mm]': 1e3 * position_error[chosen].mean() if chosen.any()
        else np.nan,
        'p95 position error [mm]': 1e3 * np.percentile(position_error[chosen], 95)
        if chosen.any() else np.nan,
        'mean orientation error [deg]': np.degrees(orientation_error[chosen].mean())
        if chosen.any() else np.nan,
        'mean jerk [rad/s^3]': float(np.mean(np.linalg.norm(jerk, axis=1))),
        'discontinuities': discontinuities,
        'acceleration violations': acceleration_violations,
        'collisions': collisions,
    }


def _servo_stream(config, start, positions, rotations, limits):
    state = ServoState(start.copy(), np.zeros(config.chain.dof))
    states, works, statuses = [], [], set()
    previous = None
    for position, rotation in zip(positions, rotations):
        began = time.perf_counter()
        # As the node does: the stream's velocity from the last target, fed forward.
        target = moving_target(previous, PoseTarget(position, rotation), 1.0 / RATE, limits)
        previous = target
        state, status = servo_tick(config.solver, state, target, limits)
        works.append(time.perf_counter() - began)
        states.append(state.positions)
        statuses.add(STATUS_WORDS[status])
    # The start first: the first tick's step is judged as every other.
    return np.vstack([start, states]), np.array(works), statuses


def _trac_ik_stream(peer, start, positions, rotations):
    answer, states, works = start.copy(), [], []
    for position, rotation in zip(positions, rotations):
        began = time.perf_counter()
        solved = peer.solve(position, matrix_to_quaternion(rotation), answer)
        works.append(time.perf_counter() - began)
        if solved is not None:
            answer = np.asarray(solved, dtype=float)
        states.append(answer.copy())
    return np.vstack([start, states]), np.array(works)


def _scene(title, file, wrist, log):
    values = read_parameter_file(EXAMPLES / file)
    config = build_config({**values, 'prefer': 'nearest'}, base_dir=EXAMPLES)
    chain = config.chain
    exact = ExactCheck(config, ROOT / values['srdf_file'].replace('package://ik_node/', ''))
    limits = ServoLimits.for_chain(chain, RATE)
    peer = TracIK(BenchChain(title, chain, path_only_urdf(config.urdf_text, chain.base_frame,
                                                          chain.tip_frame),
                             chain.base_frame, chain.tip_frame))
    rng = np.random.default_rng(40)
    start, streams = _streams(config, wrist, rng)
    lines = [f'### {title}', '',
             '| stream | who | mean / p95 position error [mm] | mean orientation error [deg] '
             '| mean jerk [rad/s^3] | discontinuities | acceleration violations | '
             'collisions (coal) | work per tick, mean / p99 [us] |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for name, (positions, rotations) in streams.items():
        log(f'{title}: {name}')
        feasible = _feasible(config, positions, rotations, limits)
        ours, works, said = _servo_stream(config, start, positions, rotations, limits)
        theirs, their_works = _trac_ik_stream(peer, start, positions, rotations)
        for who, stream, spent in ((f'ik_node servo ({", ".join(sorted(said))})', ours, works),
                                   ('TRAC-IK every tick', theirs, their_works)):
            judged = _judge(config, exact, stream, positions, rotations, feasible, limits)
            lines.append(
                f'| {name} ({100 * feasible.mean():.0f} % feasible) | {who} | '
                f'{judged["mean position error [mm]"]:.2f} / '
                f'{judged["p95 position error [mm]"]:.2f} | '
                f'{judged["mean orientation error [deg]"]:.2f} | '
                f'{judged["mean jerk [rad/s^3]"]:.3g} | {judged["discontinuities"]} | '
                f'{judged["acceleration violations"]} | {judged["collisions"]} | '
                f'{1e6 * spent.mean():.0f} / {1e6 * np.percentile(spent, 99):.0f} |')
    return '\n'.join(lines)


def _node(rate):
    """Start the node on the UR5 on its table, its servo at ``rate``; return the process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([str(Path(sys.executable).with_name('ik_node')), '--ros-args',
                             '--params-file', str(EXAMPLES / 'ur5_table.yaml'), '-p',
                             f'servo_rate:={rate:.1f}'], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stopped(process):
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()


def _streamed(topic, answers, positions, rotations, rate=100.0, rest=1.0, servo_rate=RATE):
    """
    Stream targets to the node at ``rate`` (the target of the moment, from a RATE stream).

    :param topic: ``servo_pose`` or ``goal_pose``
    :param answers: ``servo_state`` or ``solution``: the JointStates to collect; None: none
    :return: ((k, dof) positions answered, (k,) when each came [s from the start], (k,) the
        index of the target then in force, the node's last servo_status values)
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PoseStamped
    from ik_node.conversions import status_values
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    process = _node(servo_rate)
    node = rclpy.create_node(f'servo_bench_{os.getpid()}_{topic}_{int(servo_rate)}')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    came, statuses, clock = [], [], {'began': None, 'index': 0}

    def take(message):
        if clock['began'] is not None:
            came.append((np.array(message.position), time.monotonic() - clock['began'],
                         clock['index']))
    if answers is not None:
        node.create_subscription(JointState, answers, take, qos)
    node.create_subscription(DiagnosticStatus, 'servo_status',
                             lambda status: statuses.append(status_values(status)), qos)
    publisher = node.create_publisher(PoseStamped, topic, qos)
    try:
        deadline = time.monotonic() + 60.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        time.sleep(1.0)  # the node's first goal may load the kernels: not the stream's
        clock['began'] = began = time.monotonic()
        sent = 0
        while True:
            now = time.monotonic() - began
            index = int(now * RATE)
            if index >= len(positions):
                break
            if now >= sent / rate:
                clock['index'] = index
                message = PoseStamped()
                message.header.frame_id = 'base_link'
                message.header.stamp = node.get_clock().now().to_msg()
                point, quaternion = positions[index], matrix_to_quaternion(rotations[index])
                (message.pose.position.x, message.pose.position.y,
                 message.pose.position.z) = point
                (message.pose.orientation.x, message.pose.orientation.y,
                 message.pose.orientation.z, message.pose.orientation.w) = quaternion
                publisher.publish(message)
                sent += 1
            rclpy.spin_once(node, timeout_sec=max(0.0, min(0.002, sent / rate - now)))
        end = time.monotonic() + rest
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        node.destroy_node()
        _stopped(process)
    states = np.array([item[0] for item in came])
    return (states, np.array([item[1] for item in came]),
            np.array([item[2] for item in came], dtype=int), statuses[-1] if statuses else {})


def _node_peers(config, exact, limits, positions, rotations, log):
    """Return table rows: the same stream to the servo and to the goal topic, over DDS."""
    rows = []
    for who, topic, answers in (('ik_node servo_pose (servo_state)', 'servo_pose', 'servo_state'),
                                ('ik_node goal_pose (solution)', 'goal_pose', 'solution')):
        log(f'the node: {topic}')
        states, times, targets, _ = _streamed(topic, answers, positions, rotations)
        steps = np.abs(np.diff(states, axis=0))
        # The servo's steps are judged at its nominal tick (the controller's view); the
        # goal topic's answers, more kindly, over the time between them.
        allowed = 1.0 / RATE if topic == 'servo_pose' else np.maximum(np.diff(times), 1.0 / RATE)
        ratio = np.max(steps / (limits.velocity * np.reshape(allowed, (-1, 1))), axis=1)
        tool = forward_kinematics(config.chain, states)
        error = np.linalg.norm(tool[:, :3, 3] - positions[targets], axis=1)
        collisions = sum(exact.collides(q) for q in states)
        rows.append(f'| {who} | {len(states) / times[-1]:.0f} | {int(np.sum(ratio > 1 + 1e-6))} | '
                    f'{ratio.max():.2f}x | {1e3 * np.median(error):.1f} | {collisions} |')
    return rows


def _unshipped(log):
    """
    Return the table of the servo on arms the package never shipped, judged tick by tick.

    From initial_positions (the middle of the joint ranges where that is not free): each joint
    jogged at 0.5 rad/s for 150 ticks then left to rest, three pose targets (tools of
    random free configurations, 1,000 ticks each), and a 0.1 m/s twist up.
    """
    import tempfile
    from bench.robot_bench import ROBOTS, _robots_folder, _urdf
    from ik_node.core.servo import JointJog, Twist
    from ik_node.node.servo import _limits
    folder, scratch = _robots_folder(), tempfile.mkdtemp()
    rng = np.random.default_rng(49)
    lines = ['### Arms it never shipped', '',
             "example-robot-data's arms and the shipped two, from their URDFs without an SRDF, "
             "the node's default servo parameters, collision checking on (self), at 250 Hz: "
             'each joint jogged at 0.5 rad/s for 150 ticks then left to rest, three pose '
             'targets (the tools of random free configurations, 1,000 ticks each, 100 at rest '
             'after), a 0.1 m/s twist up. Velocity change and speed as shares of their limits '
             '(1.000: at the limit); collisions by the exact check (python-fcl) every 10th '
             "tick and at each stream's end; a pose reached within 1 mm (a servo stops at a "
             'singularity or an obstacle rather than going round it).', '',
             '| arm | joints (unbounded) | ticks | mean tick [us] | largest velocity change '
             '/ limit | largest speed / limit | beyond a bound | in collision | poses '
             'reached | statuses said |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |']
    for name, where, base, tip in ROBOTS:
        log(f'servo: {name}')
        config = build_config({'urdf_file': str(_urdf(where, folder, scratch)),
                               'base_link': base, 'tip_link': tip})
        chain, solver = config.chain, config.solver
        limits = _limits(config, 1.0 / RATE)
        step = limits.acceleration * limits.period
        start = np.array(config.initial_positions, dtype=float)
        if not solver.exactly_free(start):
            start = chain.middle_configuration()
        tally = {'change': 0.0, 'speed': 0.0, 'beyond': 0, 'collisions': 0, 'ticks': 0,
                 'seconds': 0.0}
        words = set()

        def run_stream(state, command, count):
            for index in range(count):
                began = time.perf_counter()
                new, status = servo_tick(solver, state, command, limits)
                tally['seconds'] += time.perf_counter() - began
                tally['ticks'] += 1
                words.add(STATUS_WORDS[status])
                tally['change'] = max(tally['change'],
                                      np.max(np.abs(new.velocities - state.velocities)) / step)
                tally['speed'] = max(tally['speed'],
                                     np.max(np.abs(new.velocities) / limits.velocity))
                tally['beyond'] += int(np.any(chain.limited & (
                    (new.positions < chain.lower - 1e-9) | (new.positions > chain.upper + 1e-9))))
                if index % 10 == 0 or index == count - 1:
                    tally['collisions'] += int(not solver.exactly_free(new.positions))
                state = new
            return state
        state = ServoState(start.copy(), np.zeros(chain.dof))
        for joint in range(chain.dof):
            jog = np.zeros(chain.dof)
            jog[joint] = 0.5 * rng.choice([-1.0, 1.0])
            state = run_stream(run_stream(state, JointJog(jog), 150), None, 100)
        reached, tried = 0, 0
        while tried < 3:
            target = chain.random_configurations(rng, 1)[0]
            if not solver.exactly_free(target):
                continue
            tried += 1
            tool = forward_kinematics(chain, target)
            state = run_stream(state, PoseTarget(tool[:3, 3], tool[:3, :3]), 1000)
            reached += int(np.linalg.norm(forward_kinematics(chain, state.positions)[:3, 3] -
                                          tool[:3, 3]) < 1e-3)
            state = run_stream(state, None, 100)
        run_stream(run_stream(state, Twist(np.array([0.0, 0.0, 0.1]), np.zeros(3)), 250),
                   None, 100)
        lines.append(f'| {name} | {chain.dof} ({int(np.sum(~chain.limited))}) | '
                     f'{tally["ticks"]} | {tally["seconds"] / tally["ticks"] * 1e6:.0f} | '
                     f'{tally["change"]:.3f} | {tally["speed"]:.3f} | {tally["beyond"]} | '
                     f'{tally["collisions"]} | {reached} of 3 | {", ".join(sorted(words))} |')
    return '\n'.join(lines)


def run(log=print):
    """Run the servo benchmark; return its Markdown section."""
    import rclpy
    sections = [_scene(title, file, wrist, log) for title, file, wrist in SCENES]
    rclpy.init()
    try:
        values = read_parameter_file(EXAMPLES / 'ur5_table.yaml')
        config = build_config(values, base_dir=EXAMPLES)
        exact = ExactCheck(config, ROOT / values['srdf_file'].replace('package://ik_node/', ''))
        limits = ServoLimits.for_chain(config.chain, RATE)
        start, streams = _streams(config, 4, np.random.default_rng(40))
        chosen = ('figure-eight 10 cm, 3 s', '30 cm jump', 'into the obstacle, 3 s')
        positions = np.concatenate([streams[name][0] for name in chosen])
        rotations = np.concatenate([streams[name][1] for name in chosen])
        lines = ['### The node over DDS (UR5 on its table)', '',
                 'One stream sent at 100 Hz from another process: ' + ', then '.join(chosen) +
                 ', then 1 s of silence; the same stream to the servo (ticking at 250 Hz) and '
                 'to the goal topic (each goal solved from the last answer, as a user streaming '
                 'targets at the node gets them). A step beyond a joint velocity limit: for '
                 'the servo at its nominal tick, for the goal topic over the time between two '
                 'answers. Error: the tool from the target sent when the answer came.', '',
                 '| who | answers/s | steps beyond the velocity limit | largest step / limit '
                 '| median error [mm] | collisions (coal) |',
                 '| --- | ---: | ---: | ---: | ---: | ---: |']
        lines += _node_peers(config, exact, limits, positions, rotations, log)
        lines += ['', 'Ticks on time: the figure-eight streamed at 100 Hz for 6 s; collision '
                  'checking on; the tick thread under SCHED_FIFO (servo_thread_priority 40). '
                  'A tick is on time when begun and done within its period (a tick missed '
                  'is late); p99 work over the last 1,000 ticks. The stream comes from a '
                  'Python process, which also takes every servo_state in the second row of '
                  'each rate (rclpy spends some 0.3 ms of a core per message: on 2 cores, '
                  'the load a C++ controller would not add).', '',
                  '| servo_rate | who takes the states | ticks | on time | p99 tick work [ms] |',
                  '| ---: | --- | ---: | ---: | ---: |']
        eight = streams['figure-eight 10 cm, 3 s']
        for rate in (250.0, 1000.0):
            for taker in (None, 'servo_state'):
                log(f'the node at {rate:g} Hz, {taker or "no subscriber"}')
                repeated = [np.concatenate([part] * 2) for part in eight]
                *_, status = _streamed('servo_pose', taker, *repeated, rest=0.0,
                                       servo_rate=rate)
                ticks = int(status.get('ticks_total', 0))
                late = int(status.get('late_ticks_total', 0))
                share = f'{100 * (ticks - late) / ticks:.1f} %' if ticks else '-'
                work = status.get('p99_tick_work_ms')
                lines.append(f'| {rate:g} Hz | {taker or "nobody"} | {ticks} | {share} | '
                             + (f'{float(work):.2f} |' if work else '- |'))
        sections.append('\n'.join(lines))
    finally:
        rclpy.try_shutdown()
    sections.append(_unshipped(log))
    return '\n\n'.join(sections)
