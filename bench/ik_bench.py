"""
Solver benchmark: ik_node's methods beside TRAC-IK, robotics-toolbox and ikpy.

Per chain and solver: success rate (judged by ``bench.chains.check``), time per solve
(mean, median, p95) and mean iterations, on goals made by FK of uniformly random in-limit
configurations, seeded once from the middle of the joint ranges (the TRAC-IK protocol)
and once from other random in-limit configurations; then batch throughput. Every solver
sees the same goals and seeds in the same run. ik_node runs with ``prefer: first`` (the
first answer met, as TRAC-IK's Speed mode returns): this benchmark measures how fast and
how often a solver meets a goal; which answer it gives is ``prefer_bench``'s. Compare
ratios, not absolute times: the machines are shared.
"""

import resource
import time

from bench.chains import bench_chains, check, make_goals
from bench.peers import PEERS
from ik_node.core import METHODS, planar_chain, Solver, SolverSettings
from ik_node.core.warm import warm_up
import numba
import numpy as np

SEEDINGS = ('middle', 'random')
BATCH_SIZES = (1, 100, 10000, 100000)
CHAIN_LENGTHS = (3, 10, 30, 100)
FIRST = 'first'


def _summary(name, seeding, successes, times, iterations=None):
    times = np.asarray(times) * 1e6
    return {'solver': name, 'seeds': seeding, 'success': float(np.mean(successes)),
            'mean': float(times.mean()), 'median': float(np.median(times)),
            'p95': float(np.percentile(times, 95)),
            'iterations': None if iterations is None else float(np.mean(iterations))}


def bench_method(bench_chain, goals, method, seeding):
    """Time ik_node's single solves of every goal with one method and seeding."""
    solver = Solver(bench_chain.chain, SolverSettings(method=method, prefer=FIRST))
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


def batch_throughput(bench_chain, goals):
    """
    Return ``lm`` batch solves per second at each size, on one thread and on all cores.

    Every size solves the first ``size`` goals of ``goals`` (random seeds); size 1 is a
    loop of single solves. Success is judged by ``check``; the process's peak resident
    memory is read after each run.
    """
    solver = Solver(bench_chain.chain, SolverSettings(prefer=FIRST))
    orientations = goals.quaternions if bench_chain.pose_goals else None
    seeds = goals.seeds['random']
    cores = numba.config.NUMBA_NUM_THREADS
    rows = []
    for size in BATCH_SIZES:
        for threads in sorted({1, cores}):
            if size == 1 and threads > 1:
                continue
            numba.set_num_threads(threads)
            count = 2000 if size == 1 else size
            # The first call after a change of thread count starts numba's pool: untimed.
            solver.solve_batch(goals.positions[:8], None if orientations is None
                               else orientations[:8], seeds[:8])
            start = time.perf_counter()
            if size == 1:
                answers = [solver.solve(goals.positions[i], None if orientations is None
                                        else orientations[i], seeds[i]).positions
                           for i in range(count)]
            else:
                answers = solver.solve_batch(goals.positions[:count], None if orientations
                                             is None else orientations[:count],
                                             seeds[:count]).positions
            elapsed = time.perf_counter() - start
            success = np.mean([check(bench_chain, goals, i, answers[i]) for i in range(count)])
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            rows.append((size, threads, count / elapsed, float(success), peak))
    numba.set_num_threads(cores)
    return rows


def iteration_cost(lengths=CHAIN_LENGTHS, goals=200):
    """
    Return microseconds per Newton iteration (lm, one thread) on planar chains.

    Each chain is 1 m long and chases unreachable goals 2 m away, so every solve runs
    attempts and restarts until its iteration budget, never converging early: the time
    per iteration includes FK, the Jacobian, the step and the restart bookkeeping.
    """
    numba.set_num_threads(1)
    rows = []
    for length in lengths:
        chain = planar_chain([1.0 / length] * length)
        solver = Solver(chain, SolverSettings(max_restarts=50, timeout=10.0, prefer=FIRST))
        angles = np.linspace(0.0, 2 * np.pi, goals, endpoint=False)
        targets = 2.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        best = np.inf
        for _ in range(3):
            start = time.perf_counter()
            result = solver.solve_batch(targets)
            best = min(best, time.perf_counter() - start)
        rows.append((length, best / result.iterations.sum() * 1e6))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return rows


def compile_times():
    """Return (first compile, cached load) of the kernels in [s], each in a fresh process."""
    import os
    import shutil
    import subprocess
    import sys
    import tempfile
    cache = tempfile.mkdtemp(prefix='ik_node_bench_cache_')
    script = ('import time; t = time.perf_counter(); from ik_node.core.warm import warm_up; '
              'warm_up(); print(time.perf_counter() - t)')
    try:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        times = [float(subprocess.run([sys.executable, '-c', script], env=env, check=True,
                                      capture_output=True, text=True).stdout)
                 for _ in range(2)]
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    return times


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
                                  timeout=10.0, prefer=FIRST)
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
    solver = Solver(bench_chain.chain, SolverSettings(max_restarts=0, prefer=FIRST))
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
    """Run the whole solver benchmark; return its Markdown section and the raw rows."""
    warm_up()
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
        rates = batch_throughput(bench_chain, big)
        log(f'  batches: {rates}')
        summary[bench_chain.name] = (rows, rates)
        text = [f'### {bench_chain.name} ({bench_chain.chain.dof} joints, '
                f'{"full pose" if bench_chain.pose_goals else "2-D position"} goals)', '',
                _format_table(rows), '',
                '| batch size | threads | lm solves/s (random seeds) | success | peak RSS [MB] |',
                '| ---: | ---: | ---: | ---: | ---: |']
        text += [f'| {size} | {threads} | {rate:,.0f} | {100 * success:.1f} % | {peak:.0f} |'
                 for size, threads, rate, success, peak in rates]
        if bench_chain.name == 'Panda' and plot_path is not None:
            hardest = convergence_plot(bench_chain, goals, plot_path)
            text += ['', f'Convergence on the Panda goal #{hardest}, the one `lm` needs most '
                     f'iterations for: [{plot_path.name}]({plot_path.name})',
                     '', f'![convergence]({plot_path.name})']
        sections.append('\n'.join(text))
    lengths = iteration_cost()
    log(f'iteration cost: {lengths}')
    summary['lengths'] = lengths
    sections.append('\n'.join(
        ['### Cost of an iteration against chain length (planar, lm, one thread)', '',
         '| links | us per iteration | x the 10-link cost |', '| ---: | ---: | ---: |'] +
        [f'| {length} | {cost:.2f} | {cost / dict(lengths)[10]:.1f} |'
         for length, cost in lengths]))
    first, cached = compile_times()
    summary['compile'] = (first, cached)
    sections.append(f'### Start-up\n\nKernels compiled in a fresh process with an empty '
                    f'cache: {first:.1f} s; loaded from the on-disk cache: {cached:.2f} s.')
    sections.append(targets(summary))
    return '\n\n'.join(sections), summary


def _row(rows, solver, seeds='random'):
    return next(row for row in rows if row['solver'] == solver and row['seeds'] == seeds)


def targets(summary):
    """Return the issue's targets, each with the measured numbers and met or not."""
    lines = ['### Targets (from this run)', '']

    def verdict(ok):
        return 'MET' if ok else 'NOT MET'
    for name in ('Panda', 'UR5'):
        rows = summary[name][0]
        ours, trac, rtb = (_row(rows, 'ik_node lm'), _row(rows, 'TRAC-IK'),
                           _row(rows, 'rtb ik_LM'))
        ratio_trac, ratio_rtb = ours['mean'] / trac['mean'], ours['mean'] / rtb['mean']
        lines.append(f'- {name}, random seeds: lm mean {ours["mean"]:.0f} us = '
                     f'{ratio_trac:.2f}x TRAC-IK ({trac["mean"]:.0f} us; target <= 0.1x: '
                     f'{verdict(ratio_trac <= 0.1)}) and {ratio_rtb:.2f}x rtb ik_LM '
                     f'({rtb["mean"]:.0f} us; target <= 0.2x: {verdict(ratio_rtb <= 0.2)})')
    panda_rows, panda_rates = summary['Panda']
    cores = max(threads for _, threads, _, _, _ in panda_rates)
    best = max(rate for size, threads, rate, _, _ in panda_rates if threads == cores)
    peers = [row for row in panda_rows if row['seeds'] == 'random'
             and not row['solver'].startswith('ik_node')]
    fastest = min(peers, key=lambda row: row['mean'])
    peer_rate = 1e6 / fastest['mean']
    lines.append(f'- Panda batch, random seeds, all {cores} cores: {best:,.0f} solves/s '
                 f'(target >= 100,000: {verdict(best >= 100000)}); {best / peer_rate:.1f}x the '
                 f'fastest peer\'s single-thread rate ({fastest["solver"]}, {peer_rate:,.0f}/s;'
                 f' target >= 40x: {verdict(best >= 40 * peer_rate)})')
    lengths = dict(summary['lengths'])
    ratio = lengths[100] / lengths[10]
    lines.append(f'- A 100-link iteration costs {ratio:.1f}x a 10-link one (target <= 15x: '
                 f'{verdict(ratio <= 15)})')
    worst = min(row['success'] for name in ('planar 3-link', 'planar 10-link', 'UR5', 'Panda')
                for row in summary[name][0] if row['solver'] != 'ik_node transpose'
                and row['solver'].startswith('ik_node'))
    lines.append(f'- Success of lm, dls, pinv and svd on every chain and seeding: worst '
                 f'{100 * worst:.1f} % (target >= 99.9 %: {verdict(worst >= 0.999)}); every '
                 f'answer is judged by our own FK and limits')
    return '\n'.join(lines)
