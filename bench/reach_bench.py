"""
Reachability maps: ``python -m ik_node reach`` timed as a user runs it, and checked.

1. The Panda and the UR5 (on its table, ``ur5_table.yaml``) at 10 and 5 cm, 50
   orientations, collision checking off and on, on 1 thread and on every core: each a
   fresh ``reach`` process (``NUMBA_NUM_THREADS``), its solve time and rate from its
   summary line, its peak RSS from ``wait4``.
2. The 5 cm Panda map (collision on) on a ``distributed.LocalCluster`` of 2 worker
   processes x 1 thread against the local 2-thread run, alternated twice: the Dask
   overhead, and whether the two maps are the same bit for bit.
3. The map's truth: for 1000 random in-limit configurations (free of collision where
   the map checks collisions), the voxel that holds the tool position must be in the
   map; and the sampled orientation nearest the tool's must be among the voxel's
   reached poses (the tool lies up to half a voxel from the centre, and the nearest
   sample up to tens of degrees from its orientation, so this share is a lower bound).
4. Peak RSS of a 2 cm Panda map (collision on).

Writes ``bench/reach_panda.png``, the picture of the 5 cm Panda map.
"""

import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / 'msg_examples'
PICTURE = Path(__file__).resolve().parent / 'reach_panda.png'
ARMS = (('Panda', 'panda.yaml'), ('UR5 on its table', 'ur5_table.yaml'))
# Linux keeps a process's peak RSS across fork and exec: a child of this big process
# would report at least this process's size. A small launcher starts the command and
# prints its peak RSS in [MB] from wait4.
LAUNCHER = r"""
import os, subprocess, sys
child = subprocess.Popen(sys.argv[1:])
_, status, usage = os.wait4(child.pid, 0)
print(usage.ru_maxrss / 1024.0)
sys.exit(os.waitstatus_to_exitcode(status))
"""
_SUMMARY = re.compile(r'reach: (\d+) voxels, (\d+) poses, ([\d.]+) % reached, ([\d.]+) s')


def _params(folder, name, collision):
    """Return a parameter file: the example, with collision checking on or off."""
    text = (EXAMPLES / name).read_text()
    path = Path(folder) / f'{Path(name).stem}_{"on" if collision else "off"}.yaml'
    path.write_text(text.rstrip('\n') + f'\n    collision_check: {str(collision).lower()}\n')
    return path


def _reach(params, resolution, out, threads=None, scheduler=None, plot=None):
    """Run ``reach`` in a fresh process; return its numbers and peak RSS in [MB]."""
    env = dict(os.environ)
    if threads:
        env['NUMBA_NUM_THREADS'] = str(threads)
    command = [sys.executable, '-m', 'ik_node', 'reach', '--params', str(params),
               '--resolution', str(resolution), '--orientations', '50', '--out', str(out)]
    if scheduler:
        command += ['--scheduler', scheduler]
    if plot:
        command += ['--plot', str(plot)]
    done = subprocess.run([sys.executable, '-c', LAUNCHER, *command], capture_output=True,
                          text=True, env=env)
    found = _SUMMARY.search(done.stderr)
    if done.returncode or not found:
        raise RuntimeError(f'reach failed ({done.returncode}): {done.stderr}')
    voxels, poses, share, seconds = found.groups()
    return {'voxels': int(voxels), 'poses': int(poses), 'share': float(share),
            'seconds': float(seconds), 'rss': float(done.stdout.split()[-1])}


def _maps_equal(first, second):
    import h5py
    with h5py.File(first, 'r') as a, h5py.File(second, 'r') as b:
        return all(a[name][()].tobytes() == b[name][()].tobytes()
                   for name in ('Spheres/sphere_dataset', 'Poses/poses_dataset'))


def _truth(params, path, count=1000):
    """Return (share of tool positions in a reached voxel, share at the nearest sample)."""
    import h5py
    from ik_node.core import forward_kinematics, matrix_to_quaternion
    from ik_node.core.reach import tool_orientations
    from ik_node.params import build_config, read_parameter_file
    config = build_config(read_parameter_file(params), base_dir=EXAMPLES)
    with h5py.File(path, 'r') as stream:
        attributes = dict(stream.attrs)
        poses = stream['Poses/poses_dataset'][()].astype(float)
    origin, resolution = attributes['grid_origin'], float(attributes['resolution'])
    shape = attributes['grid_shape']
    samples = tool_orientations(int(attributes['orientations']))
    cells = np.floor((poses[:, :3] - origin) / resolution).astype(int)
    voxel = np.ravel_multi_index(cells.T, shape)
    sample = np.argmax(np.abs(poses[:, 6:] @ samples.T), axis=1)
    reached_voxels = set(voxel.tolist())
    reached_poses = set(zip(voxel.tolist(), sample.tolist()))
    rng = np.random.default_rng(17)
    found = []
    while len(found) < count:
        draws = config.chain.random_configurations(rng, count)
        free = config.solver.collisions(draws) if attributes['collision_check'] else \
            [None] * len(draws)
        found += [q for q, hit in zip(draws, free) if hit is None]
    tool = forward_kinematics(config.chain, np.array(found[:count]))
    cell = np.floor((tool[:, :3, 3] - origin) / resolution).astype(int)
    inside = np.all((cell >= 0) & (cell < shape), axis=1)
    where = np.ravel_multi_index(np.clip(cell, 0, np.asarray(shape) - 1).T, shape)
    nearest = np.argmax(np.abs(matrix_to_quaternion(tool[:, :3, :3]) @ samples.T), axis=1)
    in_voxel = np.mean([ok and w in reached_voxels for ok, w in zip(inside, where)])
    at_sample = np.mean([ok and (w, n) in reached_poses
                         for ok, w, n in zip(inside, where, nearest)])
    return 100 * in_voxel, 100 * at_sample


def run():
    """Run the map benchmark; return its Markdown."""
    cores = os.cpu_count()
    rows, truths = [], []
    with tempfile.TemporaryDirectory(prefix='ik_node_reach_') as folder:
        folder = Path(folder)
        maps = {}
        for arm, name in ARMS:
            for collision in (False, True):
                params = _params(folder, name, collision)
                for resolution in (0.10, 0.05):
                    for threads in (1, cores):
                        out = folder / f'{params.stem}_{resolution}_{threads}.h5'
                        plot = PICTURE if (name == 'panda.yaml' and collision and
                                           resolution == 0.05 and threads == cores) else None
                        numbers = _reach(params, resolution, out, threads, plot=plot)
                        maps[(name, collision, resolution, threads)] = out
                        rows.append((arm, collision, resolution, threads, numbers))
                        print(arm, collision, resolution, threads, numbers, file=sys.stderr)
                if collision:
                    truths.append((arm, _truth(params, maps[(name, True, 0.05, cores)])))
        panda = _params(folder, 'panda.yaml', True)
        dask_rows = _dask_runs(panda, folder, cores)
        fine = _reach(panda, 0.02, folder / 'panda_2cm.h5', cores)
        print('2 cm', fine, file=sys.stderr)
    return _markdown(rows, truths, dask_rows, fine, cores)


def _dask_runs(params, folder, cores):
    from distributed import LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    try:
        runs = []
        for attempt in range(2):
            local = _reach(params, 0.05, folder / f'local_{attempt}.h5', cores)
            remote = _reach(params, 0.05, folder / f'dask_{attempt}.h5',
                            scheduler=cluster.scheduler_address)
            same = _maps_equal(folder / f'local_{attempt}.h5', folder / f'dask_{attempt}.h5')
            runs.append((local, remote, same))
            print('dask', local, remote, same, file=sys.stderr)
            time.sleep(1.0)
        return runs
    finally:
        cluster.close()


def _markdown(rows, truths, dask_rows, fine, cores):
    lines = ['Each map: `python -m ik_node reach --resolution R --orientations 50` in a '
             'fresh process; time and rate of the solve (the summary line), peak RSS of '
             'the process (`wait4`). UR5: `ur5_table.yaml` (the table as an obstacle); '
             'collision off: the same file with `collision_check: false`.', '',
             '| arm | collision | resolution | threads | voxels | poses | reached | seconds '
             '| poses/s | peak RSS [MB] |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for arm, collision, resolution, threads, n in rows:
        lines.append(f'| {arm} | {"on" if collision else "off"} | {resolution * 100:g} cm | '
                     f'{threads} | {n["voxels"]} | {n["poses"]} | {n["share"]:.1f}% | '
                     f'{n["seconds"]:.1f} | {n["poses"] / n["seconds"]:,.0f} | '
                     f'{n["rss"]:.0f} |')
    lines += ['', f'Dask: the 5 cm Panda map (collision on) on a LocalCluster of 2 worker '
              f'processes x 1 thread against the local run on {cores} threads, alternated:',
              '', '| run | local poses/s | Dask poses/s | Dask / local | same map bit for bit |',
              '| ---: | ---: | ---: | ---: | --- |']
    for index, (local, remote, same) in enumerate(dask_rows, 1):
        local_rate = local['poses'] / local['seconds']
        remote_rate = remote['poses'] / remote['seconds']
        lines.append(f'| {index} | {local_rate:,.0f} | {remote_rate:,.0f} | '
                     f'{remote_rate / local_rate:.3f} | {"yes" if same else "NO"} |')
    lines += ['', 'Truth: 1000 random in-limit configurations (free of collision) per arm, '
              'against its 5 cm map with collision checking:', '',
              '| arm | tool position in a reached voxel | nearest sampled orientation '
              'reached there |', '| --- | ---: | ---: |']
    for arm, (in_voxel, at_sample) in truths:
        lines.append(f'| {arm} | {in_voxel:.1f}% | {at_sample:.1f}% |')
    lines += ['', f'Memory: the 2 cm Panda map (collision on, {cores} threads): '
              f'{fine["voxels"]} voxels, {fine["poses"]} poses, {fine["share"]:.1f}% reached, '
              f'{fine["seconds"]:.0f} s ({fine["poses"] / fine["seconds"]:,.0f} poses/s), '
              f'peak RSS {fine["rss"]:.0f} MB.', '',
              '![The 5 cm Panda map](reach_panda.png)']
    return '\n'.join(lines)
