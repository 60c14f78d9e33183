"""
Solver benchmark: ik_node's methods beside TRAC-IK, robotics-toolbox and ikpy.

Per chain and solver: success rate (judged by ``bench.chains.check``), time per solve
(mean, median, p95) and mean iterations, on goals made by FK of uniformly random in-limit
configurations, seeded once from the middle of the joint ranges (the TRAC-IK protocol)
and once from other random in-limit configurations; then batch throughput. Every solver
sees the same goals and seeds in the same run. Compare ratios, not absolute times: the
machines are shared.
"""

import time

from bench.chains import bench_chains, check, make_goals
from bench.peers import PEERS
from ik_node.core import METHODS, Solver, SolverSettings
import numpy as np

SEEDINGS = ('middle', 'random')
BATCH_SIZES = (1, 100, 10000)


def _summary(name, seeding, successes, times, iterations=None):
    times = np.asarray(times) * 1e6
    return {'solver': name, 'seeds': seeding, 'success': float(np.mean(successes)),
            'mean': float(times.mean()), 'median': float(np.median(times)),
            'p95': float(np.percentile(times, 95)),
            'iterations': None if iterations is None else float(np.mean(iterations))}


def bench_method(bench_chain, goals, method, seeding):
    """Time ik_node's single solves of every goal with one method and seeding."""
    solver = Solver(bench_chain.chain, SolverSettings(method=method))
    seeds = goals.seeds[seeding]
    orientations = goals.quaternions if bench_chain.pose_goals else [None] * len(seeds)
    successes, times, iterations = [], [], []
    for index, seed in enumerate(seeds):
        start = time.perf_counter()
        result = solver.solve(goals.positions[index], orientations[index], seed)
        times.append(time.perf_counter() - start)
        successes.append(check(bench_chain, goals, index, result.positions))
        iterations.append(result.iterations)
    return _summary(f'ik_node {method}', seeding, successes, times, iterations)


def bench_peer(peer, bench_chain, goals, seeding):
    """Time a peer's solves of every goal with one seeding."""
    successes, times = [], []
    for index, seed in enumerate(goals.seeds[seeding]):
        start = time.perf_counter()
        answer = peer.solve(goals.positions[index], goals.quaternions[index], seed)
        times.append(time.perf_counter() - start)
        successes.append(check(bench_chain, goals, index, answer))
    return _summary(peer.name, seeding, successes, times)


def batch_throughput(bench_chain, goals_by_size):
    """Return solves per second of ``lm`` batch solves at each size, with the success rate."""
    solver = Solver(bench_chain.chain, SolverSettings())
    rates = {}
    for size, goals in goals_by_size.items():
        orientations = goals.quaternions if bench_chain.pose_goals else None
        seeds = goals.seeds['random']
        if size == 1:
            count = min(len(seeds), 300)
            start = time.perf_counter()
            results = [solver.solve_batch(goals.positions[i:i + 1],
                                          None if orientations is None else
                                          orientations[i:i + 1], seeds[i:i + 1])
                       for i in range(count)]
            elapsed = time.perf_counter() - start
            answers = [result.positions[0] for result in results]
        else:
            count = min(size, len(seeds))
            start = time.perf_counter()
            result = solver.solve_batch(goals.positions[:count], None if orientations is None
                                        else orientations[:count], seeds[:count])
            elapsed = time.perf_counter() - start
            answers = result.positions
        success = np.mean([check(bench_chain, goals, i, answers[i]) for i in range(count)])
        rates[size] = (count / elapsed, float(success))
    return rates


def convergence_trace(bench_chain, goals, index, method, iterations=60):
    """
    Return the best position error after k iterations, k = 0 .. ``iterations``, no restarts.

    The solver is deterministic, so the solve capped at k iterations is the prefix of
    the solve capped at k + 1: re-solving with growing caps traces one run.
    """
    trace = []
    orientation = goals.quaternions[index] if bench_chain.pose_goals else None
    for cap in range(1, iterations + 1):
        settings = SolverSettings(method=method, max_iterations=cap, max_restarts=0,
                                  timeout=10.0)
        result = Solver(bench_chain.chain, settings).solve(
            goals.positions[index], orientation, goals.seeds['middle'][index])
        trace.append(result.position_error + result.orientation_error)
        if result.converged:
            break
    return trace


def convergence_plot(bench_chain, goals, path):
    """Plot error against iteration for every method on the goal ``lm`` finds hardest."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    solver = Solver(bench_chain.chain, SolverSettings(max_restarts=0))
    orientations = goals.quaternions if bench_chain.pose_goals else [None] * len(goals.positions)
    iterations = []
    for index in range(min(200, len(goals.positions))):
        result = solver.solve(goals.positions[index], orientations[index],
                              goals.seeds['middle'][index])
        iterations.append(result.iterations if result.converged else -1)
    hardest = int(np.argmax(iterations))
    figure, axes = plt.subplots(figsize=(7, 4.5))
    for method in METHODS:
        trace = convergence_trace(bench_chain, goals, hardest, method)
        axes.semilogy(range(1, len(trace) + 1), np.maximum(trace, 1e-16), label=method,
                      marker='.')
    axes.axhline(1e-5, color='grey', linestyle=':', label='tolerance')
    axes.set_xlabel('Newton iteration (one attempt from the middle seed, no restart)')
    axes.set_ylabel('best iterate: position [m] + orientation [rad] error')
    axes.set_title(f'{bench_chain.name} goal #{hardest}, the hardest for lm of the first 200')
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return hardest


def _format_table(rows):
    lines = ['| solver | seeds | success | mean [us] | median [us] | p95 [us] | iterations |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: |']
    for row in rows:
        iterations = '' if row['iterations'] is None else f'{row["iterations"]:.1f}'
        lines.append(f'| {row["solver"]} | {row["seeds"]} | {100 * row["success"]:.1f} % | '
                     f'{row["mean"]:.0f} | {row["median"]:.0f} | {row["p95"]:.0f} | '
                     f'{iterations} |')
    return '\n'.join(lines)


def run(count=1000, plot_path=None, log=print):
    """Run the whole solver benchmark; return its Markdown section."""
    sections = []
    summary = {}
    for bench_chain in bench_chains():
        log(f'{bench_chain.name}: {count} goals')
        goals = make_goals(bench_chain, count)
        rows = []
        for seeding in SEEDINGS:
            for method in METHODS:
                rows.append(bench_method(bench_chain, goals, method, seeding))
                log(f'  {rows[-1]["solver"]} {seeding}: {100 * rows[-1]["success"]:.1f} %, '
                    f'{rows[-1]["mean"]:.0f} us')
            if bench_chain.pose_goals:
                for peer_class in PEERS:
                    peer = peer_class(bench_chain)
                    rows.append(bench_peer(peer, bench_chain, goals, seeding))
                    log(f'  {rows[-1]["solver"]} {seeding}: {100 * rows[-1]["success"]:.1f} %,'
                        f' {rows[-1]["mean"]:.0f} us')
        big = make_goals(bench_chain, max(BATCH_SIZES), seed=7)
        rates = batch_throughput(bench_chain, {1: goals, 100: goals, 10000: big})
        summary[bench_chain.name] = (rows, rates)
        text = [f'### {bench_chain.name} ({bench_chain.chain.dof} joints, '
                f'{"full pose" if bench_chain.pose_goals else "2-D position"} goals)', '',
                _format_table(rows), '',
                '| batch size | lm solves/s (random seeds) | success |',
                '| ---: | ---: | ---: |']
        text += [f'| {size} | {rate:,.0f} | {100 * success:.1f} % |'
                 for size, (rate, success) in rates.items()]
        if bench_chain.name == 'Panda' and plot_path is not None:
            hardest = convergence_plot(bench_chain, goals, plot_path)
            text += ['', f'Convergence on the Panda goal #{hardest}, the one `lm` needs most '
                     f'iterations for: [{plot_path.name}]({plot_path.name})',
                     '', f'![convergence]({plot_path.name})']
        sections.append('\n'.join(text))
    return '\n\n'.join(sections), summary
