"""What every room of the node shares: the topics' QoS and the limits of its queues."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['DIAGNOSTICS_PERIOD', 'INLINE_SECONDS', 'JOINT_STATE_MAX_AGE', 'latched_qos',
           'PATH_QUEUE_DEPTH', 'QUEUE_DEPTH', 'topic_qos']

#: Goals queued per topic while the node is busy; past it the oldest are dropped, so a
#: flood costs bounded memory and the node always works on the newest goals.
QUEUE_DEPTH = 100
#: Goals are solved on the executor's thread for at most this long plus one goal's time
#: budget, in [s], before parameter calls and new goals are served again; a goal whose
#: budget alone is longer is solved on a thread of its own.
INLINE_SECONDS = 0.2
#: Period of the /diagnostics report, in [s].
DIAGNOSTICS_PERIOD = 1.0
#: A joint state older than this is stale: the joint_states seed policy falls back, in [s].
JOINT_STATE_MAX_AGE = 1.0
#: Paths waiting for the path thread; past it the oldest is answered as dropped.
PATH_QUEUE_DEPTH = 10


def topic_qos():
    """Return the QoS of the goal and answer topics: reliable, keep last ``QUEUE_DEPTH``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE)


def latched_qos():
    """Return the QoS of a description shared once (robot_state_publisher's): latched."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
