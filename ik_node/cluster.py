"""
The chunks of a map (or of a goal file) as tasks on an existing Dask cluster.

Only ``--scheduler`` brings this module in; a local run never imports Dask. The client
sends each worker the solver's parts once (the chain's arrays, the settings, the
collision model and the world: plain data, not compiled code: a pickled numba function
carries its source and would compile again), and one task per chunk names the chunk.
A worker builds its ``Solver`` once, from its own import of ik_node and the kernels in
its own numba cache, and solves each task on the task's thread alone: a worker started
with ``--nthreads T`` runs T tasks at a time, T threads in all, whatever
``NUMBA_NUM_THREADS`` says. Answers come back to the client, which writes the file.
"""

from collections import deque
import hashlib
import pickle
import threading

from ik_node.files import CommandError
import numpy as np

__all__ = ['connect', 'run_chunks']

#: Seconds to reach the scheduler before giving up.
CONNECT_TIMEOUT = 5.0
_SOLVERS = {}
_SOLVERS_LOCK = threading.Lock()


def connect(address):
    """
    Connect to the Dask scheduler at ``address``.

    :param address: e.g. ``tcp://10.0.0.5:8786``
    :return: ``distributed.Client``
    :raises CommandError: dask.distributed is missing, or the scheduler does not answer
        within ``CONNECT_TIMEOUT`` seconds
    """
    try:
        from distributed import Client
    except ImportError:
        raise CommandError("--scheduler needs dask.distributed: pip install 'ik_node[maps]'") \
            from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise CommandError(f'cannot reach the Dask scheduler at {address} within '
                           f'{CONNECT_TIMEOUT:g} s ({type(error).__name__}: '
                           f'{str(error).splitlines()[0] if str(error) else "no answer"})') \
            from None


def _worker_solver(parts_key, parts):
    with _SOLVERS_LOCK:
        solver = _SOLVERS.get(parts_key)
        if solver is None:
            from ik_node.core.solver import Solver
            solver = _SOLVERS[parts_key] = Solver(*parts)
    return solver


def solve_map_chunk(parts_key, parts, plan, index):
    """
    Solve one chunk of a map on a worker: the task, a plain function of data.

    :param parts_key: digest of ``parts``, the worker's cache key of its ``Solver``
    :param parts: (chain, settings, collision model, world) of ``reach.map_solver``
    :param plan: ``reach.MapPlan``
    :param index: chunk number
    :return: (P,) reached poses, packed 8 to a byte
    """
    import numba
    from ik_node.core.reach import solve_chunk
    numba.set_num_threads(1)
    return np.packbits(solve_chunk(_worker_solver(parts_key, parts), plan, index))


def run_chunks(client, solver, plan, indices, window=None):
    """
    Solve chunks of a map on the cluster; yield their answers in chunk order.

    At most ``window`` chunks are in flight (default four per worker thread), so the
    client's memory stays bounded however big the map.

    :param client: ``distributed.Client``
    :param solver: ``Solver`` from ``reach.map_solver``
    :param plan: ``reach.MapPlan``
    :param indices: chunk numbers, in the order wanted
    :return: iterator of (index, (P,) bool reached)
    :raises CommandError: the cluster has no worker, or a worker cannot import ik_node
    """
    threads = sum(client.nthreads().values())
    if not threads:
        raise CommandError(f'the Dask cluster at {client.scheduler.address} has no worker')
    parts = (solver.chain, solver.settings, solver.collision, solver.world)
    parts_key = hashlib.sha256(pickle.dumps(parts)).hexdigest()[:16]
    shared = client.scatter([parts, plan], broadcast=True, hash=False)
    pending = deque()
    chunks = iter(indices)
    window = window or 4 * threads
    try:
        for index in chunks:
            pending.append((index, client.submit(solve_map_chunk, parts_key, shared[0],
                                                 shared[1], index, pure=False)))
            if len(pending) >= window:
                yield _collect(plan, *pending.popleft())
        while pending:
            yield _collect(plan, *pending.popleft())
    finally:
        client.cancel([future for _, future in pending])


def _collect(plan, index, future):
    try:
        packed = future.result()
    except (ImportError, ModuleNotFoundError) as error:
        raise CommandError(f'a Dask worker cannot import ik_node ({error}); install ik_node '
                           f'on every worker') from None
    start, stop = plan.chunk_range(index)
    count = (stop - start) * len(plan.orientations)
    return index, np.unpackbits(packed, count=count).astype(bool)
