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

import hashlib
import pickle
import threading

from ik_node.files import answer_rows, CommandError

__all__ = ['Cluster', 'connect', 'solve_goal_block', 'solve_map_chunk']

#: Seconds to reach the scheduler before giving up.
CONNECT_TIMEOUT = 5.0
_KEPT_SOLVERS = 4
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


def solve_map_chunk(parts_key, parts, plan, index):
    """
    Solve one chunk of a map on a worker: a task, a plain function of data.

    :param parts_key: digest of ``parts``, the worker's cache key of its ``Solver``
    :param parts: (chain, settings, collision model, world) of the solver
    :param plan: ``reach.MapPlan``
    :param index: chunk number
    :return: (P,) bool reached, as ``reach.solve_chunk`` gives it
    """
    from ik_node.core.reach import solve_chunk
    return solve_chunk(_task_solver(parts_key, parts), plan, index)


def solve_goal_block(parts_key, parts, positions, orientations, seeds):
    """
    Solve one block of a goal file on a worker: a task, a plain function of data.

    :return: (goals, their rows of the solve command), as ``files.answer_rows`` gives them
    """
    solver = _task_solver(parts_key, parts)
    return answer_rows(solver.solve_batch(positions, orientations, seeds))


def _task_solver(parts_key, parts):
    import numba
    # One thread per task: a worker runs as many tasks at once as it has Dask threads.
    numba.set_num_threads(1)
    with _SOLVERS_LOCK:
        solver = _SOLVERS.get(parts_key)
        if solver is None:
            from ik_node.core.solver import Solver
            if len(_SOLVERS) >= _KEPT_SOLVERS:
                # A long-lived worker serves many maps: forget the oldest solver.
                _SOLVERS.pop(next(iter(_SOLVERS)))
            solver = _SOLVERS[parts_key] = Solver(*parts)
    return solver


class Cluster:
    """
    A solver's work as tasks on a Dask cluster: its parts sent once, one task per call.

    The same face as the offline commands' local threads: ``solve_rows`` and
    ``solve_chunk`` return futures, ``window`` says how many may be in flight (four
    per worker thread, so that no worker waits and the client's memory stays bounded).
    """

    def __init__(self, client, solver):
        """
        Check the workers and send them the solver's parts.

        :param client: ``distributed.Client``
        :param solver: ``Solver``
        :raises CommandError: no worker, or a worker that cannot import ik_node
        """
        threads = sum(client.nthreads().values())
        if not threads:
            raise CommandError(f'the Dask cluster at {client.scheduler.address} has no '
                               f'worker')
        _check_workers(client)
        self.client = client
        self.window = 4 * threads
        parts = (solver.chain, solver.settings, solver.collision, solver.world)
        self.parts_key = hashlib.sha256(pickle.dumps(parts)).hexdigest()[:16]
        self.parts = client.scatter([parts], broadcast=True, hash=False)[0]
        self._plan = (None, None)

    def solve_rows(self, positions, orientations, seeds):
        """Return a future of ``files.answer_rows`` of these goals, solved on a worker."""
        return self._submit(solve_goal_block, positions, orientations, seeds)

    def solve_chunk(self, plan, index):
        """Return a future of ``reach.solve_chunk`` of one chunk, solved on a worker."""
        if self._plan[0] is not plan:
            self._plan = (plan, self.client.scatter([plan], broadcast=True, hash=False)[0])
        return self._submit(solve_map_chunk, self._plan[1], index)

    def close(self):
        """Close the connection to the scheduler (the cluster goes on)."""
        self.client.close()

    def _submit(self, function, *arguments):
        return _Task(self.client.submit(function, self.parts_key, self.parts, *arguments,
                                        pure=False))


class _Task:
    """A Dask future whose result tells a worker without ik_node in words."""

    def __init__(self, future):
        self.future = future

    def result(self):
        """Return the task's result; a worker that cannot import ik_node is a CommandError."""
        try:
            return self.future.result()
        except ImportError as error:
            raise CommandError(f'a Dask worker cannot import ik_node ({error}); install '
                               f'ik_node on every worker') from None

    def cancel(self):
        """Cancel the task if it has not run."""
        self.future.cancel()


def _check_workers(client):
    """
    Refuse a cluster whose workers cannot import ik_node (or import another release).

    The probe is ``eval`` of a string, so that nothing of ik_node has to be unpickled
    on the worker to ask whether it has ik_node; a worker without it would otherwise
    fail deep inside Dask's scatter with the import error in its text.
    """
    from ik_node import __version__
    found = client.run(eval, "__import__('ik_node').__version__", {}, on_error='return')
    for address, answer in sorted(found.items()):
        if isinstance(answer, BaseException):
            raise CommandError(f'the Dask worker at {address} cannot import ik_node '
                               f'({type(answer).__name__}: {answer}); install ik_node on '
                               f'every worker')
        if answer != __version__:
            raise CommandError(f'the Dask worker at {address} has ik_node {answer}, this '
                               f'machine {__version__}; install the same release on every '
                               f'worker')
