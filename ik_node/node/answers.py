"""
The node's memory of recent answers, so a resent request is answered, not solved again.

A service-style requester that hears nothing in time sends the same message again
(``IKClient`` does). Solving every copy would move the node's state once per copy (with
``seed: previous`` each copy starts from the answer to the one before) and add load when
the node is already slow. So each topic keeps, for a bounded window, what it answered
to each stamp, with a digest of the request's content:

- the same stamp and the same content, answered: the stored answer is published again,
  its status saying ``request: repeat``; nothing is solved, no state moves;
- the same stamp and the same content, still queued or being solved: the copy is dropped,
  since the answer to the first is on its way to every subscriber;
- the same stamp, other content: a new request (its status says ``request: stamp_reused``).

Requests with an unset stamp have no key and are always new.
"""

import collections
from dataclasses import dataclass
import hashlib
import struct
import threading
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.conversions import stamp_is_zero, stamp_key
from nav_msgs.msg import Path

__all__ = ['ANSWER_MEMORY_SECONDS', 'ANSWER_MEMORY_SIZE', 'AnswerMemory', 'IN_FLIGHT', 'NEW',
           'Request', 'REPEAT', 'STAMP_REUSED']

#: Requests remembered per topic: the last this many, or those of the last
#: ``ANSWER_MEMORY_SECONDS``, whichever are fewer.
ANSWER_MEMORY_SIZE = 1000
#: How long an answer is remembered, in [s].
ANSWER_MEMORY_SECONDS = 10.0

# What ``AnswerMemory.take`` tells.
NEW, REPEAT, IN_FLIGHT, STAMP_REUSED = 'new', 'repeat', 'in_flight', 'stamp_reused'


def _pose_bytes(pose):
    p, q = pose.position, pose.orientation
    return struct.pack('7d', p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def _content(message):
    """
    Return every field of a goal, pose goal or path as bytes, floats to the last bit.

    Not the serialized message: CDR leaves its alignment padding unset, so two copies of
    one message can serialize to different bytes. Not ``repr``: exact too, but 20x the
    cost at a thousand goals a second.
    """
    frame = message.header.frame_id.encode()
    if isinstance(message, PointStamped):
        point = message.point
        return struct.pack('3d', point.x, point.y, point.z) + frame
    if isinstance(message, PoseStamped):
        return _pose_bytes(message.pose) + frame
    if isinstance(message, Path):
        parts = [frame, b'\0']
        for waypoint in message.poses:
            header = waypoint.header
            parts += [_pose_bytes(waypoint.pose),
                      struct.pack('iI', header.stamp.sec, header.stamp.nanosec),
                      header.frame_id.encode(), b'\0']
        return b''.join(parts)
    return repr(message).encode()


@dataclass(frozen=True)
class Request:
    """
    One goal or path as it arrived: the stamp its answer carries, and how it is known.

    :param stamp: the request's stamp, or the time it arrived for an unset one
    :param key: ``stamp_key`` of a set stamp, None for an unset one
    :param digest: digest of the request's content (None for an unset stamp)
    :param kind: ``'new'``, ``'stamp_reused'``, ``'in_flight'`` or ``'repeat'``
    :param memory: the ``AnswerMemory`` of its topic (None: not remembered)
    """

    stamp: Time
    key: str
    digest: bytes
    kind: str
    memory: 'AnswerMemory'

    @classmethod
    def arrived(cls, memory, message, clock):
        """
        Return the request a message makes, and the stored answer if it is a repeat.

        :param memory: the ``AnswerMemory`` of the topic it came on
        :param message: a stamped goal or path message
        :param clock: the node's ``rclpy`` clock, which stamps an unset stamp's answer
        :return: (``Request``, stored answer or None)
        """
        stamp = message.header.stamp
        if stamp_is_zero(stamp):
            return cls.unremembered(message, clock), None
        key = stamp_key(stamp)
        digest = hashlib.blake2b(_content(message), digest_size=16).digest()
        kind, answer = memory.take(key, digest)
        return cls(stamp, key, digest, kind, memory), answer

    @classmethod
    def unremembered(cls, message, clock):
        """Return a message's request as one that is never remembered (never a repeat)."""
        stamp = message.header.stamp
        return cls(clock.now().to_msg() if stamp_is_zero(stamp) else stamp, None, None, NEW,
                   None)

    def answered(self, answer):
        """Remember the (publisher, serialized message) pairs published as the answer."""
        if self.memory is not None:
            self.memory.answered(self.key, self.digest, answer)

    def forget(self):
        """Forget this request (it was dropped), so that a resend of it is solved."""
        if self.memory is not None:
            self.memory.forget(self.key, self.digest)


class AnswerMemory:
    """What one topic answered to its recent stamps: bounded in count and in age."""

    def __init__(self, size=ANSWER_MEMORY_SIZE, seconds=ANSWER_MEMORY_SECONDS,
                 clock=time.monotonic):
        """
        Remember nothing yet.

        :param size: most requests remembered (answered, and apart from those, in flight)
        :param seconds: longest an answer is remembered, in [s], from when it was sent
        :param clock: monotonic time in [s]
        """
        self._size = size
        self._seconds = seconds
        self._clock = clock
        # key -> (digest, answer, time answered), oldest first; key -> digest, oldest first.
        self._answers = collections.OrderedDict()
        self._in_flight = {}
        self._lock = threading.Lock()

    def __len__(self):
        """Return how many answers are remembered now."""
        with self._lock:
            self._expire(self._clock())
            return len(self._answers)

    def take(self, key, digest):
        """
        Tell what a request is, and remember it as in flight when it is to be solved.

        :param key: the request's stamp key, or None for an unset stamp
        :param digest: digest of the request's content
        :return: (``'new'``, None), (``'stamp_reused'``, None), (``'in_flight'``, None) or
            (``'repeat'``, the stored answer: (publisher, bytes) pairs)
        """
        if key is None:
            return NEW, None
        with self._lock:
            self._expire(self._clock())
            known = self._answers.get(key)
            if known is not None and known[0] == digest:
                return REPEAT, known[1]
            flying = self._in_flight.pop(key, None)
            if flying == digest:
                self._in_flight[key] = digest
                return IN_FLIGHT, None
            self._in_flight[key] = digest
            if len(self._in_flight) > self._size:
                del self._in_flight[next(iter(self._in_flight))]
            return (NEW if known is None and flying is None else STAMP_REUSED), None

    def answered(self, key, digest, answer):
        """
        Remember the answer published to a request, from now on.

        :param answer: (publisher, serialized message) pairs, in the order published
        """
        if key is None:
            return
        with self._lock:
            if self._in_flight.get(key) == digest:
                del self._in_flight[key]
            self._answers.pop(key, None)
            now = self._clock()
            self._answers[key] = (digest, tuple(answer), now)
            self._expire(now)

    def forget(self, key, digest):
        """Forget a request that will not be answered (dropped), so a resend is solved."""
        if key is None:
            return
        with self._lock:
            if self._in_flight.get(key) == digest:
                del self._in_flight[key]

    def _expire(self, now):
        answers = self._answers
        while answers and (len(answers) > self._size or
                           now - next(iter(answers.values()))[2] > self._seconds):
            answers.popitem(last=False)
