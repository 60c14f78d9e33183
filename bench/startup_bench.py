"""
Start-up: the kernels' compile, kernel by kernel, and a new user's first goal.

1. Compile time of each kernel, from an empty numba cache, in a fresh process: the code
   of this tree against the code of ``BASELINE`` (the last commit before the start-up
   work), checked out into a temporary folder and measured in the same run. Times are
   exclusive (a kernel's own compile, without the kernels it calls), from numba's
   ``numba:compile`` events.
2. A new user's way: ``colcon build`` of the package into a fresh workspace (the build
   compiles the kernels), then ``ros2 run ik_node ik_node`` with ``panda.yaml`` twice,
   timing the first pose goal's answer from the process start.
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
# The code before this work: numba's parfor batch kernel, duplicate specialisations.
BASELINE = '2bc8d97'

_PROBE = r"""
import collections, json, sys, time
from numba.core import event
records = []
class Listener(event.Listener):
    def on_start(self, ev):
        records.append((ev.data['dispatcher'].py_func.__name__, time.perf_counter(), 's'))
    def on_end(self, ev):
        records.append((ev.data['dispatcher'].py_func.__name__, time.perf_counter(), 'e'))
event.register('numba:compile', Listener())
start = time.perf_counter()
from ik_node.core.warm import warm_up
warm_up()
total = time.perf_counter() - start
stack, own, count = [], collections.Counter(), collections.Counter()
for name, stamp, kind in records:
    if kind == 's':
        stack.append([name, stamp, 0.0])
        count[name] += 1
    else:
        name, begun, inner = stack.pop()
        own[name] += stamp - begun - inner
        if stack:
            stack[-1][2] += stamp - begun
print(json.dumps({'total': total, 'own': own, 'count': count}))
"""


def _compile_profile(tree, python=sys.executable, helper=False):
    """
    Return (total seconds, {kernel: own seconds}, {kernel: compiles}) from empty caches.

    Without the warm-up's helper process, every kernel compiles in the one process that
    records numba's events; with it (``helper``), only the total means anything.
    """
    with tempfile.TemporaryDirectory(prefix='ik_node_numba_') as cache:
        env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=cache,
                   IK_NODE_CACHE=os.path.join(cache, 'ik_node'),
                   IK_NODE_WARM_HELPER='1' if helper else '0')
        done = subprocess.run([python, '-c', _PROBE], env=env, cwd=tree, capture_output=True,
                              text=True, timeout=900)
    if done.returncode:
        raise RuntimeError(done.stderr[-2000:])
    result = json.loads(done.stdout.splitlines()[-1])
    return result['total'], result['own'], result['count']


def _kernel_table(log):
    with tempfile.TemporaryDirectory(prefix='ik_node_baseline_') as baseline:
        archive = subprocess.run(['git', 'archive', BASELINE, 'ik_node'], cwd=ROOT,
                                 capture_output=True, check=True).stdout
        subprocess.run(['tar', '-x', '-C', baseline], input=archive, check=True)
        log(f'compile profile: {BASELINE}')
        before = _compile_profile(Path(baseline))
    log('compile profile: this tree')
    after = _compile_profile(ROOT)
    log('compile: this tree, with the helper process')
    helped = _compile_profile(ROOT, helper=True)[0]
    names = sorted(set(before[1]) | set(after[1]),
                   key=lambda n: -max(before[1].get(n, 0.0), after[1].get(n, 0.0)))
    # numba's own overloads (numpy, unicode) are many small ones: one row for them all.
    ours = [n for n in names if not n.startswith(('<', '_impl')) and n not in _NUMBA_OWN]
    rows = ['| kernel | before: compiles | before [s] | now: compiles | now [s] |',
            '| --- | ---: | ---: | ---: | ---: |']
    for name in ours:
        if max(before[1].get(name, 0.0), after[1].get(name, 0.0)) < 0.3:
            continue
        rows.append(f'| `{name}` | {before[2].get(name, 0)} | {before[1].get(name, 0.0):.2f} | '
                    f'{after[2].get(name, 0)} | {after[1].get(name, 0.0):.2f} |')
    rest = [sum(v for n, v in side[1].items() if n not in ours or v < 0.3)
            for side in (before, after)]
    rows.append(f"| everything else (numba's own overloads, small kernels) | | {rest[0]:.2f} | "
                f'| {rest[1]:.2f} |')
    rows.append(f'| **warm-up, empty cache, in all** | | **{before[0]:.1f}** | | '
                f'**{after[0]:.1f}** |')
    rows.append(f'| **warm-up with its helper process (two cores), in all** | | | | '
                f'**{helped:.1f}** |')
    return '\n'.join(rows), before[0], after[0], helped


# numba's implementations of numpy and str functions, compiled on the way.
_NUMBA_OWN = {'impl', 'concat_impl', 'len_impl', '_set_code_point', '_get_code_point',
              '_kind_to_byte_width', '_pick_kind', '_pick_ascii', '_empty_string'}


def _first_goal_seconds(executable, env, params):
    """Start the node; return seconds from the start to its first pose goal's answer."""
    import rclpy
    from ik_node.client import IKClient
    from ik_node.core import chain_from_urdf_file, forward_kinematics, matrix_to_quaternion
    chain = chain_from_urdf_file(ROOT / 'robots' / 'panda.urdf', 'panda_link0', 'panda_hand')
    tool = forward_kinematics(chain, chain.middle_configuration() + 0.1)
    node = rclpy.create_node(f'startup_bench_{os.getpid()}_{time.monotonic_ns()}')
    client = IKClient(node)
    start = time.perf_counter()
    process = subprocess.Popen([str(executable), '--ros-args', '--params-file', str(params)],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        while not client.connected(pose=True):
            rclpy.spin_once(node, timeout_sec=0.01)
            if process.poll() is not None or time.perf_counter() - start > 300:
                raise RuntimeError('the node did not come up')
        answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), timeout=60.0)
        seconds = time.perf_counter() - start
        if not answer.converged:
            raise RuntimeError(f'first goal not met: {answer.status}')
        return seconds
    finally:
        process.terminate()
        process.wait(timeout=20)
        node.destroy_node()


def _new_user(log):
    import rclpy
    colcon = shutil.which('colcon') or str(Path(sys.executable).with_name('colcon'))
    workspace = Path(tempfile.mkdtemp(prefix='ik_node_workspace_'))
    try:
        env = dict(os.environ)
        env['AMENT_PREFIX_PATH'] = os.environ.get('AMENT_PREFIX_PATH', sys.prefix)
        # A new user's machine: no compiled kernels, sphere fits or sampled pairs cached.
        env['IK_NODE_CACHE'] = str(workspace / 'cache')
        env['NUMBA_CACHE_DIR'] = str(workspace / 'numba')
        log('colcon build')
        start = time.perf_counter()
        subprocess.run([colcon, 'build', '--base-paths', str(ROOT), '--build-base',
                        str(workspace / 'build'), '--install-base', str(workspace / 'install')],
                       cwd=workspace, env=env, capture_output=True, check=True, timeout=900)
        build = time.perf_counter() - start
        install = workspace / 'install' / 'ik_node'
        site = Path(sysconfig.get_path('purelib', vars={'base': str(install)}))
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(install), env['AMENT_PREFIX_PATH']])
        env['PYTHONPATH'] = os.pathsep.join([str(site), os.environ.get('PYTHONPATH', '')])
        executable = install / 'lib' / 'ik_node' / 'ik_node'
        params = install / 'share' / 'ik_node' / 'msg_examples' / 'panda.yaml'
        rclpy.init()
        try:
            log('first ros2 run')
            first = _first_goal_seconds(executable, env, params)
            log('second ros2 run')
            second = _first_goal_seconds(executable, env, params)
        finally:
            rclpy.shutdown()
        return build, first, second
    finally:
        shutil.rmtree(workspace, ignore_errors=True)


def run(log=print):
    """Run the start-up benchmark; return its Markdown section."""
    table, before, after, helped = _kernel_table(log)
    build, first, second = _new_user(log)
    return '\n'.join([
        '### Compile time per kernel', '',
        f'From an empty numba cache, in a fresh process running `warm_up` (every kernel a '
        f'node, a batch, a path and a collision check use) without its helper process '
        f'(`IK_NODE_WARM_HELPER=0`); "before" is commit {BASELINE}, measured in the same '
        'run. Own time of each kernel, without the kernels it calls; rows under 0.3 s folded '
        'into the last but one. The last row: the same warm-up as a user gets it on two '
        'cores, the batches, servo, clouds and sphere fit compiled by a helper process.', '',
        table, '',
        f'In all {before:.1f} s before, {after:.1f} s now in one process ({after / before:.2f}x),'
        ' with the kernels added since: `prefer`, `solve_all`, the TOPP-RA timing, the sphere '
        'fit, the sampled pairs and the exact checks, point clouds, the lanes, the servo; '
        f'{helped:.1f} s with the helper ({after / helped:.2f}x faster).', '',
        '### A new user', '',
        '`colcon build` of the package in a fresh workspace, then `ros2 run ik_node ik_node '
        '--ros-args --params-file install/ik_node/share/ik_node/msg_examples/panda.yaml`, '
        'with empty caches (compiled kernels, sphere fits, sampled pairs): seconds from the '
        "start of the node's process to the answer of its first pose goal.", '',
        '| step | seconds | target |', '| --- | ---: | ---: |',
        f'| `colcon build` (kernels compiled by the build) | {build:.1f} | <= 90 |',
        f'| first `ros2 run`, first goal answered | {first:.1f} | <= 10 |',
        f'| second `ros2 run`, first goal answered | {second:.1f} | <= 2 |'])
