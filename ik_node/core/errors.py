"""
The one root error of ik_node and its narrow subclasses.

Invalid input raises one of these, with the offending value in the message. Failure to
converge is never an exception: it is a result with ``converged=False``.
"""

__all__ = ['ChainError', 'CollisionError', 'GoalError', 'IKError', 'MapError', 'SettingsError',
           'URDFError']


class IKError(ValueError):
    """Root of every error ik_node raises for invalid input."""


class ChainError(IKError):
    """A kinematic chain cannot be built from the given description."""


class URDFError(ChainError):
    """A URDF is malformed or does not hold the requested chain."""


class CollisionError(IKError):
    """A collision model, sphere file, SRDF, mesh or obstacle cannot be used."""


class GoalError(IKError):
    """A goal or seed is malformed: wrong size, NaN or inf, zero quaternion."""


class SettingsError(IKError):
    """A solver setting is out of range or unknown."""


class MapError(IKError):
    """A reachability map's resolution, extent or orientation count is out of range."""
