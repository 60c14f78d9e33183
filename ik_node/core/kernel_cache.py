"""
One compiled cache for the kernels, keyed by a digest of every source they are built from.

numba caches a compiled function under its own file's path and checks only that file's
content when it loads it. Two traps follow. A compiled kernel freezes what it calls and
the module constants it reads, so an edit to another file (a callee, a limit in
``limits.py``) or an upgrade that leaves the file itself alone serves stale machine code.
And the same sources installed at another path (a colcon install space, a read-only
site-packages, a copy) compile again from nothing.

So the kernels' cache lives in one folder per digest of all ``KERNEL_SOURCES`` (every
module of the ``kernel`` package and what they import) and of
numba's and llvmlite's versions: any change to any of them is a new folder, and every
copy of the same sources shares one. The folder is under ``$NUMBA_CACHE_DIR/ik_node``
when that is set, else ``$XDG_CACHE_HOME/ik_node/kernels`` (``~/.cache/ik_node/kernels``);
where it cannot be written, numba's own locators take over.
"""

import functools
import hashlib
import os
from pathlib import Path

__all__ = ['KERNEL_SOURCES', 'UNCOUNTED', 'kernel_cache_directory', 'kernel_digest',
           'register']

_CORE = Path(__file__).resolve().parent
#: The files, relative to ``ik_node/core``, whose content the compiled kernels depend on:
#: every module of the kernel package, found on disk (a new room cannot be forgotten),
#: and every other ik_node module they import (a test checks it).
KERNEL_SOURCES = tuple(sorted(str(path.relative_to(_CORE))
                              for path in (_CORE / 'kernel').glob('*.py'))) + ('limits.py',)
#: Digest folders kept beside the one in use; older ones are removed.
KEPT_DIGESTS = 8
try:
    from numba.core.cpu import CPUTargetOptions
except ImportError:  # numba not installed yet: nothing compiles anyway
    CPUTargetOptions = None
#: ``njit``'s options for a function that allocates nothing: no reference counts
#: (``kernel/__init__.py`` says why), where numba has the option (0.68 does; it is
#: numba's own, with a leading underscore, so a numba without it compiles with counts).
UNCOUNTED = {'_nrt': False} if hasattr(CPUTargetOptions, '_nrt') else {}


#: numba's SLP vectorizer on while a kernel compiles (``IK_NODE_VECTORIZE=0``: off, as
#: numba has it by default since 0.57, for miscompiles reported then): the lanes' values,
#: held as 8-tuples (``kernel/simd.py``), become vector instructions. A Panda batch on one
#: thread went from 46,000-52,000 to 67,000-74,000 goals a second with the SLP pass alone,
#: and to 138,000 with the tuples (the speed bench's random-seed goals, 2026-12-25); the
#: answers are the same bit for bit (the tests compare batches with single solves, and
#: both with finite differences and forward kinematics). Part of the digest: the two
#: compiles never share a cache.
VECTORIZE = os.environ.get('IK_NODE_VECTORIZE', '1') != '0'


@functools.lru_cache(maxsize=None)
def kernel_digest():
    """Return the hex digest of the kernel sources, numba's and llvmlite's versions, SLP."""
    import llvmlite
    import numba
    digest = hashlib.sha256(f'numba {numba.__version__} llvmlite {llvmlite.__version__} '
                            f'slp {int(VECTORIZE)}\n'.encode())
    for name in KERNEL_SOURCES:
        digest.update(f'{name}\n'.encode())
        digest.update((_CORE / name).read_bytes())
    return digest.hexdigest()[:24]


def kernel_cache_directory():
    """Return the folder that holds the compiled kernels of these sources."""
    from numba import config
    if config.CACHE_DIR:
        root = Path(config.CACHE_DIR) / 'ik_node'
    else:
        base = os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache'
        root = Path(base) / 'ik_node' / 'kernels'
    return root / kernel_digest()


def _prune(directory):
    """Remove all but the ``KEPT_DIGESTS`` newest digest folders beside ``directory``."""
    try:
        siblings = sorted((path for path in directory.parent.iterdir()
                           if path.is_dir() and path != directory),
                          key=lambda path: path.stat().st_mtime, reverse=True)
        for old in siblings[KEPT_DIGESTS:]:
            for item in old.iterdir():
                item.unlink()
            old.rmdir()
    except OSError:
        pass  # another process pruning, or a folder not ours to clean: leave it


def register():
    """
    Put the digest locator first in numba's list, for the kernel sources only.

    Call before the first ``@njit(cache=True)`` of a kernel module runs. Should numba's
    internal names ever change, its own locators serve (and may go stale on an edit of
    another file, as numba's cache always could).
    """
    try:
        from numba.core import caching
        base, implementation = caching._CacheLocator, caching.CacheImpl
    except (ImportError, AttributeError):
        return
    if any(getattr(cls, '_ik_node', False) for cls in implementation._locator_classes):
        return
    files = {str(_CORE / name) for name in KERNEL_SOURCES}

    class DigestCacheLocator(base):
        """Cache the kernels in the folder of their sources' digest."""

        _ik_node = True

        def __init__(self, py_func, py_file):
            self._lineno = py_func.__code__.co_firstlineno
            self._path = kernel_cache_directory()

        def ensure_cache_path(self):
            fresh = not self._path.exists()
            super().ensure_cache_path()
            if fresh:
                _prune(self._path)

        def get_cache_path(self):
            return str(self._path)

        def get_source_stamp(self):
            return kernel_digest()

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            if os.path.realpath(py_file) not in files:
                return None
            locator = cls(py_func, py_file)
            try:
                locator.ensure_cache_path()
            except OSError:
                return None
            return locator

    implementation._locator_classes.insert(0, DigestCacheLocator)
    _serialize_index_saves(caching)
    if VECTORIZE:
        _vectorize_kernel_compiles(files)


def _serialize_index_saves(caching):
    """
    Let one process at a time write an entry into the kernels' cache index.

    numba reads a function's index, adds the entry and writes the index back, unlocked: of
    two processes compiling two signatures of one function at once (the warm-up's helper,
    two nodes started together on an empty cache), one entry was lost, or both named one
    data file, and a later load could then read one signature's machine code for the
    other's. An exclusive ``flock`` on a file in the kernels' folder, held for the save
    (a millisecond), makes the read and the write one step.
    """
    try:
        import fcntl
        index_file = caching.IndexDataCacheFile
        unlocked = index_file.save
    except (ImportError, AttributeError):
        return

    def save(self, key, data):
        folder = getattr(self, '_cache_path', None)
        if folder != str(kernel_cache_directory()):
            return unlocked(self, key, data)
        with open(os.path.join(folder, 'index.lock'), 'a') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            return unlocked(self, key, data)
    index_file.save = save


def _vectorize_kernel_compiles(files):
    """
    Turn numba's SLP vectorizer on for the compiles of these files' functions.

    :return: the listener registered for numba's compile events (None without numba)
    """
    try:
        from numba import config
        from numba.core import event
    except ImportError:
        return

    class Vectorizing(event.Listener):
        def __init__(self):
            self.saved = []

        def on_start(self, happening):
            function = getattr(happening.data.get('dispatcher'), 'py_func', None)
            code = getattr(function, '__code__', None)
            self.saved.append(config.SLP_VECTORIZE)
            if code is not None and os.path.realpath(code.co_filename) in files:
                config.SLP_VECTORIZE = 1

        def on_end(self, happening):
            config.SLP_VECTORIZE = self.saved.pop()
    listener = Vectorizing()
    event.register('numba:compile', listener)
    return listener
