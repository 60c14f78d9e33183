"""The kernels' compiled cache: one per digest of their sources, shared by every copy."""

import ast
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

from ik_node.core import kernel_cache
import pytest

ROOT = Path(__file__).resolve().parent.parent
CORE = ROOT / 'ik_node' / 'core'

_WARM_PROBE = """
import json, time
start = time.perf_counter()
from ik_node.core import kernel
from ik_node.core.warm import warm_up
warm_up()
stats = kernel.solve_goal.stats
print(json.dumps({'seconds': time.perf_counter() - start, 'path': stats.cache_path,
                  'hits': sum(stats.cache_hits.values()),
                  'misses': sum(stats.cache_misses.values()), 'module': kernel.__file__}))
"""

# check_goal (kernel/goals.py) reads limits.MAX_GOAL_MAGNITUDE, another file: numba alone
# would not notice an edit there and would serve the old machine code.
_CHECK_PROBE = """
import json
import numpy as np
from ik_node.core import kernel
code = kernel.check_goal(np.array([2e6, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]),
                         kernel.POSITION, np.zeros(2), np.zeros((3, 3)))
stats = kernel.check_goal.stats
print(json.dumps({'code': int(code), 'path': stats.cache_path,
                  'misses': sum(stats.cache_misses.values())}))
"""


# batch.preference_values calls preferences.preference, a room of its own: numba alone
# would serve the caller's old machine code after an edit of the callee.
_PREFERENCE_PROBE = """
import json
import numpy as np
from ik_node.core import kernel, planar_chain, Solver
chain = planar_chain([1.0, 1.0])
values, scores = np.empty(1), np.empty(1)
kernel.preference_values(chain.kernel_arrays, Solver(chain)._limits, kernel.FIRST,
                         kernel.GOAL_KINDS['planar'], np.zeros(2), np.array([[0.25, -0.5]]),
                         values, scores)
stats = kernel.preference_values.stats
print(json.dumps({'value': float(values[0]), 'path': stats.cache_path,
                  'misses': sum(stats.cache_misses.values())}))
"""


def _kernel_imports(path):
    """Return the ik_node.core modules a source file imports, as paths relative to core/."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or '').startswith('ik_node.core'):
            module = node.module.split('.')[2:]
            for alias in node.names:
                parts = module + [alias.name]
                # ``from ik_node.core.kernel import fitting`` names a module, ``from
                # ik_node.core.kernel.frames import jacobian`` a name in one.
                if (CORE / '/'.join(parts)).with_suffix('.py').is_file():
                    found.add('/'.join(parts) + '.py')
                else:
                    found.add('/'.join(module) + '.py')
    return found


def test_the_digest_covers_every_module_the_kernels_import():
    sources = set(kernel_cache.KERNEL_SOURCES)
    assert {f'kernel/{path.name}' for path in (CORE / 'kernel').glob('*.py')} <= sources
    for name in sources:
        assert (CORE / name).is_file(), name
        imported = _kernel_imports(CORE / name)
        assert imported <= sources | {'kernel_cache.py'}, imported - sources


def _run(site, probe, read_only=False):
    env = {**os.environ, 'PYTHONPATH': str(site)}
    command = [sys.executable, '-c', probe]
    if read_only and os.geteuid() == 0:
        # Root writes through permission bits: mount the copy read-only instead, in a
        # mount namespace of the child's own.
        command = ['unshare', '--mount', 'sh', '-c',
                   'mount --bind "$0" "$0" && mount -o remount,ro,bind "$0" && exec "$@"',
                   str(site), *command]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env,
                          cwd=site.parent)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


_UNWARMED_PROBE = """
import json, re, sys
from pathlib import Path
from ik_node.core import kernel
from ik_node.core.warm import warm_up
warm_up()
package = Path(sys.argv[1])
names = sorted({name for path in package.rglob('*.py') if 'kernel' not in path.parts
                for name in re.findall(r'\\bkernel\\.(\\w+)\\(', path.read_text())})
print(json.dumps({'names': names, 'unwarmed': [
    name for name in names
    if hasattr(getattr(kernel, name), 'signatures') and not getattr(kernel, name).signatures]}))
"""


def test_warm_up_loads_every_kernel_called_from_python():
    # A kernel that warm_up leaves out is compiled at the first call that needs it: on a
    # new workspace the node's first answer whose spheres touch waited 7 s for the exact
    # check's sphere_contacts. Every kernel.<name>( outside the kernel package counts.
    done = subprocess.run([sys.executable, '-c', _UNWARMED_PROBE, str(ROOT / 'ik_node')],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout.splitlines()[-1])
    assert {'solve_goal', 'sphere_contacts', 'pair_contacts'} <= set(found['names'])
    assert found['unwarmed'] == [], found


@pytest.fixture
def package_copy():
    """Copy ik_node to a folder of its own, as an install space or site-packages holds it."""
    top = Path(tempfile.mkdtemp(prefix='ik_node_copy_'))
    site = top / 'site'
    shutil.copytree(ROOT / 'ik_node', site / 'ik_node',
                    ignore=shutil.ignore_patterns('__pycache__'))
    yield site
    for path in [top, *top.rglob('*')]:
        if path.is_dir():
            os.chmod(path, 0o755)
    shutil.rmtree(top, ignore_errors=True)


def test_a_copy_elsewhere_read_only_loads_the_kernels_compiled_here(package_copy):
    """One compile serves the source tree, a colcon install and a read-only copy."""
    from ik_node.core import kernel  # noqa: F401 - registers the locator in this process
    from ik_node.core.warm import warm_up
    warm_up()  # compiled here once (or loaded): the copy must not compile again
    if os.geteuid() != 0:
        for path in [package_copy, *package_copy.rglob('*')]:
            os.chmod(path, 0o555 if path.is_dir() else 0o444)
    run = _run(package_copy, _WARM_PROBE, read_only=True)
    assert run['module'].startswith(str(package_copy))
    assert run['path'] == str(kernel_cache.kernel_cache_directory())
    assert run['hits'] >= 1 and run['misses'] == 0, run
    assert not list(package_copy.rglob('__pycache__/*.nb*'))


def test_an_edit_to_a_constant_in_another_file_recompiles_the_kernel(package_copy):
    before = _run(package_copy, _CHECK_PROBE)
    assert before['code'] == 4  # INVALID_POSITION: 2e6 m is past MAX_GOAL_MAGNITUDE (1e6)
    limits = package_copy / 'ik_node' / 'core' / 'limits.py'
    text = limits.read_text()
    assert 'MAX_GOAL_MAGNITUDE = 1e6\n' in text
    limits.write_text(text.replace('MAX_GOAL_MAGNITUDE = 1e6\n', 'MAX_GOAL_MAGNITUDE = 1e7\n'))
    after = _run(package_copy, _CHECK_PROBE)
    try:
        assert after['code'] == 0, after  # the new limit, compiled anew
        assert after['path'] != before['path'] and after['misses'] >= 1
        assert Path(after['path']).parent == Path(before['path']).parent
    finally:
        shutil.rmtree(after['path'], ignore_errors=True)


def test_an_edit_to_a_callee_in_another_room_recompiles_the_caller(package_copy):
    before = _run(package_copy, _PREFERENCE_PROBE)
    assert before['value'] == 0.5  # the largest joint change from the seed
    rooms = package_copy / 'ik_node' / 'core' / 'kernel'
    callee = rooms / 'preferences.py'
    line = '        largest, total = max(largest, change), total + change\n'
    text = callee.read_text()
    assert text.count(line) == 1 and 'preference_values' not in text
    assert 'def preference_values' in (rooms / 'batch.py').read_text()
    callee.write_text(text.replace(line, line.replace('max(largest, change)',
                                                      'max(largest, 2.0 * change)')))
    after = _run(package_copy, _PREFERENCE_PROBE)
    try:
        assert after['value'] == 1.0, after  # the caller, compiled anew with the new callee
        assert after['path'] != before['path'] and after['misses'] >= 1
    finally:
        shutil.rmtree(after['path'], ignore_errors=True)


def test_the_vectorizer_is_on_for_the_kernels_compiles_only():
    # numba's SLP vectorizer, off by default, is turned on while a function of the
    # watched files compiles and back off after; a function of any other file compiles
    # as numba would. Here the watched file is this test's own.
    from numba import config, njit
    from numba.core import event
    seen = {}

    class Probe(event.Listener):
        def on_start(self, happening):
            seen[happening.data['dispatcher'].py_func.__name__] = config.SLP_VECTORIZE

        def on_end(self, happening):
            pass
    before = config.SLP_VECTORIZE
    listeners = (kernel_cache._vectorize_kernel_compiles({os.path.realpath(__file__)}),
                 Probe())
    event.register('numba:compile', listeners[1])
    try:
        @njit
        def watched(x):
            return x + 1
        namespace = {}
        exec(compile('def elsewhere(x):\n    return x - 1\n', '/elsewhere.py', 'exec'),
             namespace)
        elsewhere = njit(namespace['elsewhere'])
        assert watched(1) == 2 and elsewhere(1) == 0
    finally:
        for listener in listeners:
            event.unregister('numba:compile', listener)
    assert seen == {'watched': 1, 'elsewhere': before}
    assert config.SLP_VECTORIZE == before


def test_the_digest_says_whether_the_kernels_are_vectorized():
    probe = 'from ik_node.core import kernel_cache; print(kernel_cache.kernel_digest())'
    digests = {subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                              check=True, env=dict(os.environ, IK_NODE_VECTORIZE=flag)
                              ).stdout for flag in ('0', '1')}
    assert len(digests) == 2


def test_a_save_to_the_kernels_index_waits_for_another_process_s_save():
    # Two processes compiling two signatures of one kernel at once (the warm-up and its
    # helper, two nodes started together) each read the index, added their entry and
    # wrote it back: one entry was lost, or both named one data file. A save now holds an
    # exclusive lock on the folder's index.lock, as another process's would.
    import fcntl
    import threading
    from numba.core import caching
    from ik_node.core import kernel  # noqa: F401 - registers the locator and the lock
    folder = kernel_cache.kernel_cache_directory()
    folder.mkdir(parents=True, exist_ok=True)
    index = caching.IndexDataCacheFile(str(folder), f'lock_test_{os.getpid()}', 'stamp')
    saved = threading.Thread(target=index.save, args=(('key',), b'data'))
    try:
        with open(folder / 'index.lock', 'a') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            saved.start()
            saved.join(timeout=0.5)
            waited = saved.is_alive() and not Path(index._index_path).exists()
        saved.join(timeout=30)
        assert waited, 'the save wrote the index while another held the lock'
        assert not saved.is_alive()
        assert index.load(('key',)) == b'data'
    finally:
        for leftover in folder.glob(f'lock_test_{os.getpid()}*'):
            leftover.unlink()


def test_the_warm_up_helper_runs_its_half_and_is_not_started_for_a_filled_cache():
    # The helper's failure is silent by design (the warm-up then compiles its half
    # itself, minutes later): so its entry point is run here, loading from the cache
    # this run's set-up filled, as the warm-up runs it.
    from ik_node.core import warm
    warm.warm_up()
    assert warm.kernels_cached() and warm._start_helper() is None
    done = subprocess.run([sys.executable, '-m', 'ik_node.core.warm'], capture_output=True,
                          text=True, timeout=600, cwd=tempfile.gettempdir())
    assert done.returncode == 0, done.stderr
