"""
Speed to the limit: the rows of issue 43's table, measured in one run, on three goal sets.

Both arms (the UR5 and the Panda from their URDFs, no collision model, as the solver
benchmark runs them), full-pose goals, three goal sets of the same size: the solver
benchmark's (``make_goals``, random seeds), goals of new random configurations with
random seeds, and near seeds (a known answer within 0.05-1 rad of the seed on every
joint). On each: a single solve with ``prefer: first`` against TRAC-IK (Speed) and
robotics-toolbox's C++ ``ik_LM`` on the same goals and seeds; ``nearest`` against
``first``, single and batch; a batch against the fastest peer's single rate; a solve
whose seed is already an answer (0 iterations, the fastest of three passes); how often
``nearest`` is as near as the known answer. Success is judged by ``chains.check`` (our
FK and limits), never a flag. And the offline command against the library with the
same settings (``_offline``).
"""

from pathlib import Path
import subprocess
import sys
import tempfile
import time

from bench.chains import bench_chains, check, Goals, make_goals
from bench.peers import RoboticsToolbox, TracIK
from ik_node.core import forward_kinematics, matrix_to_quaternion, Solver, SolverSettings
from ik_node.core.warm import warm_up
import numpy as np

#: How much farther than the known answer (largest joint change) still counts as as near.
SLACK = 1e-3
TARGETS = {'TRAC-IK': 0.05, 'rtb': 0.15, 'zero': 3.0, 'batch': 40.0, 'nearest': 2.0,
           'near': 0.99, 'offline': 0.8}
#: The offline rows: Panda goals a file, and the goals of the run whose time is the
#: command's fixed cost (start-up and the kernels' first calls), taken off the rate.
OFFLINE_GOALS, OFFLINE_BASE = 20_000, 64
_PANDA = Path(__file__).resolve().parent.parent / 'msg_examples' / 'panda.yaml'


def _goal_sets(bench_chain, count):
    """Return {name: (Goals, seeds, known answers or None)}."""
    chain = bench_chain.chain
    benchmark = make_goals(bench_chain, count)
    rng = np.random.default_rng(43)
    sets = {"the solver benchmark's": (benchmark, benchmark.seeds['random'], None)}
    targets = chain.random_configurations(rng, count)
    sets['random seeds'] = (_goals(chain, targets), chain.random_configurations(rng, count),
                            targets)
    seeds, known = [], []
    while len(seeds) < count:
        seed = chain.random_configurations(rng, 1)[0]
        offset = rng.uniform(-1.0, 1.0, chain.dof)
        offset *= rng.uniform(0.05, 1.0) / np.abs(offset).max()
        if chain.within_limits(seed + offset):
            seeds.append(seed)
            known.append(seed + offset)
    sets['near seeds'] = (_goals(chain, np.array(known)), np.array(seeds), np.array(known))
    return sets


def _goals(chain, targets):
    # Contiguous rows, as a user's (n, 3) array has them: a row of the (n, 4, 4) poses'
    # slice is strided, and the solver copies such a goal (0.3 us of a 3 us solve).
    tool = forward_kinematics(chain, targets)
    return Goals(np.ascontiguousarray(tool[:, :3, 3]), matrix_to_quaternion(tool[:, :3, :3]),
                 tool[:, :3, :3], {})


def _singles(bench_chain, goals, seeds, solve):
    """Return (mean seconds, success share, answers) of one solve per goal."""
    answers, spent = [], 0.0
    for index, seed in enumerate(seeds):
        began = time.perf_counter()
        answer = solve(goals.positions[index], goals.quaternions[index], seed)
        spent += time.perf_counter() - began
        answers.append(answer)
    success = np.mean([check(bench_chain, goals, i, a) for i, a in enumerate(answers)])
    return spent / len(seeds), float(success), answers


def _batch_rate(solver, goals, seeds, repeat=8):
    """Return goals a second of ``solve_batch`` on the goal set repeated ``repeat`` times."""
    positions = np.tile(goals.positions, (repeat, 1))
    quaternions = np.tile(goals.quaternions, (repeat, 1))
    tiled = np.tile(seeds, (repeat, 1))
    solver.solve_batch(positions[:64], quaternions[:64], tiled[:64])
    began = time.perf_counter()
    solver.solve_batch(positions, quaternions, tiled)
    return len(positions) / (time.perf_counter() - began)


def _row(bench_chain, set_name, goals, seeds, known, peers, log):
    chain = bench_chain.chain
    solvers = {prefer: Solver(chain, SolverSettings(prefer=prefer))
               for prefer in ('first', 'nearest')}

    def ours(prefer):
        return lambda p, q, s: solvers[prefer].solve(p, q, s).positions
    first, first_ok, _ = _singles(bench_chain, goals, seeds, ours('first'))
    nearest, nearest_ok, nearest_answers = _singles(bench_chain, goals, seeds, ours('nearest'))
    theirs = {name: _singles(bench_chain, goals, seeds, peer.solve)[:2]
              for name, peer in peers.items()}
    fastest = min(seconds for seconds, _ in theirs.values())
    first_batch = _batch_rate(solvers['first'], goals, seeds)
    nearest_batch = _batch_rate(solvers['nearest'], goals, seeds)
    answers = known if known is not None else [
        solvers['first'].solve(p, q, s).positions
        for p, q, s in zip(goals.positions, goals.quaternions, seeds)]
    # The same work on every call: the fastest of three passes, as ``timeit`` takes it
    # (a pass is 1000 calls of a few microseconds, which one preemption moves by 20 %).
    zero = min(_singles(bench_chain, goals, answers, ours('first'))[0] for _ in range(3))
    near = '-'
    if known is not None:
        change = np.array([np.abs(np.asarray(a) - s).max() if check(bench_chain, goals, i, a)
                           else np.inf for i, (a, s) in enumerate(zip(nearest_answers, seeds))])
        near = f'{np.mean(change <= np.abs(known - seeds).max(axis=1) + SLACK):.1%}'
    log(f'speed: {bench_chain.name}, {set_name}: first {first * 1e6:.1f} us')
    return (f'| {bench_chain.name} | {set_name} | {first * 1e6:.1f} ({first_ok:.1%}) | '
            f'{theirs["TRAC-IK"][0] * 1e6:.0f} ({theirs["TRAC-IK"][1]:.1%}) | '
            f'{theirs["rtb"][0] * 1e6:.0f} ({theirs["rtb"][1]:.1%}) | '
            f'{first / theirs["TRAC-IK"][0]:.3f}x | {first / theirs["rtb"][0]:.3f}x | '
            f'{zero * 1e6:.1f} | {nearest / first:.2f}x ({nearest_ok:.1%}) | '
            f'{first_batch / nearest_batch:.2f}x | {first_batch:,.0f} | '
            f'{first_batch * fastest:.1f}x | {nearest_batch * fastest:.1f}x | {near} |')


_COMMAND = r"""
import statistics, sys, time
from ik_node.cli import main
params, base, goals, out = sys.argv[1:5]
def seconds(path):
    began = time.perf_counter()
    assert main(['solve', '--params', params, '--goals', path, '--out', out]) == 0
    return time.perf_counter() - began
seconds(base)
runs = [(seconds(base), seconds(goals)) for _ in range(int(sys.argv[5]))]
print(statistics.median(b for b, _ in runs), statistics.median(g for _, g in runs))
"""


def _offline(log, rounds=3):
    """
    Return the rows of ``python -m ik_node solve`` against the library, Panda goals.

    The command (its ``main``: CSV in, CSV out) on ``OFFLINE_GOALS`` goals and on the
    first ``OFFLINE_BASE`` of them, in turn in one process after a first call; its rate
    is the goals between the two over the time between their medians, so that what a
    call costs whatever its goals (the URDF read, the models built) is not counted, as
    the library's rate (``solve_batch`` of the goals in memory, after a first call) does
    not count it: the faster of its two counts (``throughput_bench._library_rate``). The
    settings of ``panda.yaml`` (prefer nearest, collision checking on), and with
    ``prefer: first``.
    """
    from bench.throughput_bench import _goals, _library_rate
    lines = []
    with tempfile.TemporaryDirectory(prefix='ik_node_speed_') as folder:
        folder = Path(folder)
        goals = _goals(folder, OFFLINE_GOALS)
        base = folder / 'base.csv'
        with open(goals) as stream:
            base.write_text(''.join(next(stream) for _ in range(OFFLINE_BASE + 1)))
        first = folder / 'first.yaml'
        first.write_text(_PANDA.read_text().replace('    method: lm\n',
                                                    '    method: lm\n    prefer: first\n'))
        for name, params in (('panda.yaml (prefer nearest)', _PANDA),
                             ('panda.yaml with prefer: first', first)):
            library = max(_library_rate(folder, params))
            done = subprocess.run([sys.executable, '-c', _COMMAND, str(params), str(base),
                                   str(goals), str(folder / 'out.csv'), str(rounds)],
                                  capture_output=True, text=True, check=True)
            fixed, whole = map(float, done.stdout.split())
            command = (OFFLINE_GOALS - OFFLINE_BASE) / (whole - fixed)
            log(f'speed: offline {name}: {command:,.0f} against {library:,.0f} goals/s')
            lines.append(f'| {name} | {library:,.0f} | {command:,.0f} | '
                         f'{command / library:.2f}x |')
    return ['', f'The offline command, {OFFLINE_GOALS:,} Panda goals (target: >= '
            f'{TARGETS["offline"]}x the library with the same settings). Its rate counts the '
            f'goals and time between its run on the whole file and on its first '
            f'{OFFLINE_BASE} goals (medians of 3, in one process after a first call), so '
            f'that what a call costs whatever its goals is not counted.',
            '', '| settings | library batch [goals/s] | `solve` command [goals/s] | command '
            '/ library |', '| --- | ---: | ---: | ---: |', *lines]


def run(count=1000, log=print):
    """Run the speed benchmark; return its Markdown section."""
    warm_up()
    lines = [f'{count} goals a set, full poses; a cell is ik_node against the peers on the '
             'same goals and seeds in this run. Targets (issue 43): a single solve <= '
             f'{TARGETS["TRAC-IK"]}x TRAC-IK and <= {TARGETS["rtb"]}x rtb, a 0-iteration solve '
             f'<= {TARGETS["zero"]:g} us, nearest <= {TARGETS["nearest"]:g}x first, batches '
             f'>= {TARGETS["batch"]:g}x the single rate of the fastest peer, nearest as near as '
             f'the known answer (+ {SLACK:g} rad) on >= {TARGETS["near"]:.0%}.', '',
             '| arm | goal set | first [us] (success) | TRAC-IK [us] | rtb [us] | / TRAC-IK | '
             '/ rtb | 0 iterations [us] | nearest / first, single | nearest / first, batch '
             '| first batch [goals/s] | first batch / fastest peer | nearest batch / fastest '
             'peer | nearest as near as known |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: '
             '| ---: | ---: |']
    for bench_chain in bench_chains():
        if not bench_chain.pose_goals:
            continue
        peers = {'TRAC-IK': TracIK(bench_chain), 'rtb': RoboticsToolbox(bench_chain)}
        for set_name, (goals, seeds, known) in _goal_sets(bench_chain, count).items():
            lines.append(_row(bench_chain, set_name, goals, seeds, known, peers, log))
    return '\n'.join(lines + _offline(log))
