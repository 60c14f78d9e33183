"""
What a solve returns: values, never exceptions (``solver.py`` makes them).

``IKResult`` for one goal, ``BatchResult`` for a batch (one row per goal), ``Solutions``
for every distinct answer of one goal, and ``REASONS``: why a solve ended, in words.
"""

from dataclasses import dataclass

from ik_node.core.settings import PREFERENCES
import numpy as np

__all__ = ['BatchResult', 'IKResult', 'REASONS', 'Solutions']

#: Why a solve ended, with words for people.
REASONS = {
    'converged': 'converged',
    'iteration_limit': 'no solution: iteration limit reached on the last attempt',
    'stalled': 'no solution: every attempt stalled (goal unreachable or blocked by limits)',
    'time_budget': 'no solution within the time budget',
    'not_started': 'not solved: the batch ran out of time before this goal began',
    'collision': 'no solution: every answer found collides',
}


@dataclass(frozen=True, eq=False)
class IKResult:
    """
    The outcome of one IK solve: a value, never an exception.

    :param positions: (dof,) joint positions in [rad] or [m], the best found
    :param converged: True when both tolerances are met
    :param reason: a key of ``REASONS``
    :param iterations: Newton iterations over all attempts
    :param restarts: restarts used
    :param position_error: distance from the goal position in [m]
    :param orientation_error: angle from the goal orientation in [rad]; 0 for position goals
    :param contact: the two things of the last collision met (a link and a link or an
        obstacle), empty when none was
    :param free: False when answers are collision-checked and this one could not be
        shown free (it must not be sent to a robot); True otherwise
    :param preference: the settings' ``prefer``
    :param preference_value: the answer's measure under it (``PREFERENCES``: the
        largest joint change from the seed, the limit margin, or the manipulability)
    """

    positions: np.ndarray
    converged: bool
    reason: str
    iterations: int
    restarts: int
    position_error: float
    orientation_error: float
    contact: tuple = ()
    free: bool = True
    preference: str = 'nearest'
    preference_value: float = 0.0

    @classmethod
    def of(cls, positions, converged, reason, iterations, restarts, position_error,
           orientation_error, contact, free, preference, preference_value):
        """
        Return the result of these values, every field given, as a single solve makes it.

        The frozen dataclass's ``__init__`` sets its eleven fields one by one through
        ``object.__setattr__``: 1.3 us, a sixth of a solve whose seed meets its goal.
        """
        result = object.__new__(cls)
        result.__dict__.update(
            positions=positions, converged=converged, reason=reason, iterations=iterations,
            restarts=restarts, position_error=position_error,
            orientation_error=orientation_error, contact=contact, free=free,
            preference=preference, preference_value=preference_value)
        return result

    @property
    def preference_measure(self):
        """Return the name of ``preference_value``: joint_change, limit_margin, ..."""
        return PREFERENCES[self.preference]

    @property
    def message(self):
        """Return the reason in words."""
        if self.reason == 'collision' and self.contact:
            return f'{REASONS[self.reason]} ({" / ".join(self.contact)})'
        return REASONS[self.reason]


@dataclass(frozen=True, eq=False)
class BatchResult:
    """
    The outcomes of a batch solve, one row per goal, in goal order.

    :param positions: (count, dof) joint positions
    :param converged: (count,) booleans
    :param reasons: (count,) keys of ``REASONS``
    :param iterations: (count,) Newton iterations
    :param restarts: (count,) restarts used
    :param position_error: (count,) position errors in [m]
    :param orientation_error: (count,) orientation errors in [rad]
    :param contacts: (count,) tuples, see ``IKResult.contact``
    :param free: (count,) booleans, see ``IKResult.free``
    :param preference: see ``IKResult.preference``
    :param preference_values: (count,) see ``IKResult.preference_value``
    """

    positions: np.ndarray
    converged: np.ndarray
    reasons: np.ndarray
    iterations: np.ndarray
    restarts: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    contacts: tuple = ()
    free: np.ndarray = None
    preference: str = 'nearest'
    preference_values: np.ndarray = None

    def __len__(self):
        """Return the number of goals."""
        return len(self.converged)

    def __getitem__(self, index):
        """Return goal ``index`` as an ``IKResult``."""
        return IKResult(self.positions[index].copy(), bool(self.converged[index]),
                        str(self.reasons[index]), int(self.iterations[index]),
                        int(self.restarts[index]), float(self.position_error[index]),
                        float(self.orientation_error[index]), self.contacts[index],
                        bool(self.free[index]), self.preference,
                        float(self.preference_values[index]))


@dataclass(frozen=True, eq=False)
class Solutions:
    """
    The distinct answers of one goal (``Solver.solve_all``), the preferred first.

    :param positions: (count, dof) answers, each converged and collision-free when
        answers are checked
    :param position_error: (count,) position errors in [m]
    :param orientation_error: (count,) orientation errors in [rad]
    :param preference: the ``prefer`` they are ordered by
    :param preference_values: (count,) their measures under it (``IKResult``)
    :param attempts: attempts made
    """

    positions: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    preference: str
    preference_values: np.ndarray
    attempts: int

    def __len__(self):
        """Return the number of distinct answers."""
        return len(self.positions)
