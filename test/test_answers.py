"""The node's memory of recent answers: repeats, stamps reused, bounds in count and age."""

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from ik_node.node.answers import (_content, ANSWER_MEMORY_SECONDS, ANSWER_MEMORY_SIZE,
                                  AnswerMemory, Request)


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _goal(sec, nanosec, x=1.0):
    message = PointStamped()
    message.header.stamp.sec, message.header.stamp.nanosec = sec, nanosec
    message.point.x = x
    return message


class _NodeClock:
    """Stands for a node's rclpy clock: ``now().to_msg()``."""

    def now(self):
        return self

    def to_msg(self):
        return Time(sec=7, nanosec=7)


def _arrive(memory, message):
    return Request.arrived(memory, message, _NodeClock())


def _path(z=0.0, frame=''):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    message = Path()
    message.header.stamp.sec = 5
    for index in range(3):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.pose.position.x, pose.pose.position.z = 0.1 * index, z
        pose.pose.orientation.w = 1.0
        message.poses.append(pose)
    return message


def test_the_content_of_a_request_is_every_field_and_survives_a_round_trip():
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message, serialize_message
    pose = PoseStamped()
    pose.header.stamp.sec = 5
    pose.pose.orientation.w = 1.0
    messages = [_goal(5, 42), _goal(5, 42, x=float('nan')), pose, _path()]
    for message in messages:
        copy = deserialize_message(serialize_message(message), type(message))
        assert _content(copy) == _content(message)
    changed = [_goal(5, 42, x=1.0 + 2e-16 * 2), _goal(5, 42, x=-0.0), _path(z=1e-12),
               _path(frame='elsewhere')]
    framed = _goal(5, 42)
    framed.header.frame_id = 'world'
    turned = PoseStamped()
    turned.header.stamp.sec = 5
    turned.pose.orientation.z = 1.0
    for one, other in zip([_goal(5, 42), _goal(5, 0, x=0.0), _path(), _path(), _goal(5, 42),
                           pose], changed + [framed, turned]):
        assert _content(one) != _content(other)


def test_a_copy_is_in_flight_until_answered_then_a_repeat_of_that_answer():
    memory = AnswerMemory()
    request, answer = _arrive(memory, _goal(5, 42))
    assert (request.kind, request.key, answer) == ('new', '5.000000042', None)
    assert _arrive(memory, _goal(5, 42))[0].kind == 'in_flight'
    request.answered([('solution', b'\x01'), ('status', b'\x02')])
    for _ in range(3):
        again, stored = _arrive(memory, _goal(5, 42))
        assert again.kind == 'repeat' and stored == (('solution', b'\x01'), ('status', b'\x02'))


def test_a_known_stamp_with_other_content_is_solved_as_new_and_replaces_the_old():
    memory = AnswerMemory()
    first, _ = _arrive(memory, _goal(5, 42, x=1.0))
    first.answered([('status', b'first')])
    other, stored = _arrive(memory, _goal(5, 42, x=2.0))
    assert other.kind == 'stamp_reused' and stored is None
    other.answered([('status', b'second')])
    assert _arrive(memory, _goal(5, 42, x=2.0))[1] == (('status', b'second'),)
    # The first content is no longer remembered under that stamp.
    assert _arrive(memory, _goal(5, 42, x=1.0))[0].kind == 'stamp_reused'


def test_an_unset_stamp_is_never_a_repeat():
    memory = AnswerMemory()
    for _ in range(3):
        request, _ = _arrive(memory, _goal(0, 0))
        assert request.kind == 'new' and request.key is None
        assert request.stamp == Time(sec=7, nanosec=7)
        request.answered([('status', b'x')])
    assert len(memory) == 0


def test_a_dropped_request_is_forgotten_so_a_resend_is_solved():
    memory = AnswerMemory()
    request, _ = _arrive(memory, _goal(5, 42))
    request.forget()
    assert _arrive(memory, _goal(5, 42))[0].kind == 'new'


def test_memory_holds_the_last_thousand_of_a_million_stamps():
    memory = AnswerMemory()
    answer = (('status', b'x'),)
    for stamp in range(1_000_000):
        key = str(stamp)
        assert memory.take(key, b'd')[0] == 'new'
        memory.answered(key, b'd', answer)
    assert len(memory) == ANSWER_MEMORY_SIZE == 1000
    assert memory.take('999999', b'd')[0] == 'repeat'
    assert memory.take(str(1_000_000 - ANSWER_MEMORY_SIZE - 1), b'd')[0] == 'new'


def test_memory_holds_the_answers_of_the_last_ten_seconds():
    clock = _Clock()
    memory = AnswerMemory(clock=clock)
    for stamp in range(20):
        memory.take(str(stamp), b'd')
        memory.answered(str(stamp), b'd', ('a',))
        clock.now += 1.0
    # Answered at 100 .. 119 s, now 120 s: those of the last 10 s are kept.
    assert len(memory) == 10
    assert memory.take('9', b'd')[0] == 'new'
    assert memory.take('10', b'd')[0] == 'repeat'
    clock.now += ANSWER_MEMORY_SECONDS + 1.0
    assert memory.take('19', b'd')[0] == 'new'


def test_a_slow_solve_is_remembered_from_its_answer_on():
    clock = _Clock()
    memory = AnswerMemory(seconds=1.0, clock=clock)
    memory.take('a', b'd')
    clock.now += 3.0
    # Other requests come and go while 'a' is solved; it stays in flight.
    memory.take('b', b'd')
    memory.answered('b', b'd', ('b',))
    assert memory.take('a', b'd')[0] == 'in_flight'
    clock.now += 0.5
    memory.answered('a', b'd', ('answer',))
    clock.now += 0.9
    assert memory.take('a', b'd') == ('repeat', ('answer',))
    assert memory.take('b', b'd')[0] == 'new'


def test_requests_in_flight_are_bounded_too():
    memory = AnswerMemory(size=10)
    for stamp in range(1000):
        memory.take(str(stamp), b'd')
    assert memory.take('995', b'd')[0] == 'in_flight'
    assert memory.take('5', b'd')[0] == 'new'
