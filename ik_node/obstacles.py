"""
Obstacles from markers: ``visualization_msgs/Marker`` fields -> ``collision.Obstacle``.

One reader for both roads a world takes: the ``collision_objects`` topic (a MarkerArray,
through ``conversions.marker_fields``) and ``collision_objects_file`` (the same message
as YAML, as ``ros2 topic pub`` takes it), so that a file shown in RViz is the world the
node checks. No ROS import here: the offline command reads files with it.

Markers are identified by ``ns/id``; CUBE, SPHERE and CYLINDER are obstacles, with
RViz's scale (full sizes, diameters: a sphere takes its largest scale as its diameter, a
cylinder its larger x/y, so an ellipsoid is covered, not cut); actions ADD, DELETE and
DELETEALL. A change with any bad marker is refused whole, naming each: the previous
world stays, since an obstacle silently left out is an obstacle the arm may hit.
"""

import math

from ik_node import safe_yaml
from ik_node.core.collision import CollisionError, MAX_OBSTACLES, obstacle
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, read_text_file, shorten, shorten_text

__all__ = ['apply_markers', 'read_obstacle_file']

#: Marker types that are obstacles, and the kind each is.
MARKER_KINDS = {1: 'box', 2: 'sphere', 3: 'cylinder'}
_TYPE_NAMES = {0: 'ARROW', 4: 'LINE_STRIP', 5: 'LINE_LIST', 6: 'CUBE_LIST', 7: 'SPHERE_LIST',
               8: 'POINTS', 9: 'TEXT_VIEW_FACING', 10: 'MESH_RESOURCE', 11: 'TRIANGLE_LIST',
               12: 'ARROW_STRIP'}
ADD, DELETE, DELETEALL = 0, 2, 3
# Problems named in one refusal; the count says how many more.
_NAMED_PROBLEMS = 5


def apply_markers(current, markers, base_frame):
    """
    Apply markers to a world; return the new one or refuse the whole change.

    :param current: {``ns/id``: ``Obstacle``}, left unchanged
    :param markers: sequence of dicts with ``ns``, ``id``, ``type``, ``action``,
        ``frame_id``, ``position`` (3), ``orientation`` (x, y, z, w) and ``scale`` (3)
    :param base_frame: the chain's base frame; markers must be in it or have an empty
        ``frame_id``
    :return: {``ns/id``: ``Obstacle``}
    :raises CollisionError: more than ``MAX_OBSTACLES`` markers or obstacles, or any bad
        marker (each named by ``ns/id``, up to five)
    """
    if len(markers) > MAX_OBSTACLES:
        raise CollisionError(f'{len(markers)} markers in one change; the limit is '
                             f'{MAX_OBSTACLES} obstacles')
    world = dict(current)
    problems = []
    for marker in markers:
        name = f'{shorten_text(str(marker["ns"]), 60)}/{marker["id"]}'
        action = marker['action']
        if action == DELETEALL:
            world.clear()
            continue
        if action == DELETE:
            world.pop(name, None)
            continue
        if action != ADD:
            problems.append(f'marker {name} has action {shorten(action)} (ADD 0, DELETE 2, '
                            f'DELETEALL 3)')
            continue
        problem = _marker_problem(marker, name, base_frame)
        if problem:
            problems.append(problem)
            continue
        kind = MARKER_KINDS[marker['type']]
        x, y, z = marker['scale']
        size = {'box': (x, y, z), 'sphere': (max(x, y, z),) * 3,
                'cylinder': (max(x, y), max(x, y), z)}[kind]
        try:
            world[name] = obstacle(name, kind, marker['position'], marker['orientation'], size)
        except CollisionError as error:
            problems.append(str(error))
    if problems:
        more = len(problems) - _NAMED_PROBLEMS
        raise CollisionError('; '.join(problems[:_NAMED_PROBLEMS])
                             + (f'; and {more} more' if more > 0 else '')
                             + ': the whole change is refused, the previous obstacles stay')
    if len(world) > MAX_OBSTACLES:
        raise CollisionError(f'the change makes {len(world)} obstacles; the limit is '
                             f'{MAX_OBSTACLES}')
    return world


def _marker_problem(marker, name, base_frame):
    """Return what is wrong with an ADD marker, or None."""
    frame = marker['frame_id']
    if frame not in ('', base_frame):
        return (f"marker {name} is in frame {shorten(frame)}, not the chain's base frame "
                f'{shorten(base_frame)} (ik_node does no TF lookup)')
    kind = marker['type']
    if kind not in MARKER_KINDS:
        words = _TYPE_NAMES.get(kind, shorten(kind))
        return (f'marker {name} has type {words}; obstacles are CUBE (1), SPHERE (2) and '
                f'CYLINDER (3)')
    scale = marker['scale']
    if not all(_finite(value) and value > 0.0 for value in scale) or \
            max(scale) > MAX_GOAL_MAGNITUDE:
        return f'marker {name} has scale {shorten(list(scale))}; sizes must be finite and > 0'
    if not all(_finite(value) and abs(value) <= MAX_GOAL_MAGNITUDE
               for value in marker['position']):
        return f'marker {name} has position {shorten(list(marker["position"]))}: not finite'
    return None


def _finite(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


def read_obstacle_file(path, base_frame, error_type=CollisionError):
    """
    Read a ``visualization_msgs/MarkerArray`` YAML file (as ``ros2 topic pub`` takes it).

    :param path: file path
    :param base_frame: the chain's base frame
    :param error_type: the ``IKError`` subclass to raise
    :return: {``ns/id``: ``Obstacle``}
    :raises error_type: unreadable, not YAML, not a MarkerArray, or a bad marker
    """
    import yaml
    name = shorten(str(path))
    text = read_text_file(path, 'collision objects file', error_type)
    try:
        document = safe_yaml.load(text)
    except yaml.YAMLError as error:
        raise error_type(f'collision objects file {name} is not valid YAML: '
                         f'{shorten_text(str(error), 300)}') from None
    entries = document.get('markers') if isinstance(document, dict) else None
    if not isinstance(entries, list):
        raise error_type(f'collision objects file {name} must be a '
                         f'visualization_msgs/MarkerArray: {{markers: [...]}}')
    try:
        markers = [_marker_from_yaml(entry, index) for index, entry in enumerate(entries)]
        return apply_markers({}, markers, base_frame)
    except CollisionError as error:
        raise error_type(f'collision objects file {name}: {error}') from None


def _marker_from_yaml(entry, index):
    """Return the fields of one marker of a YAML MarkerArray, with the message's defaults."""
    if not isinstance(entry, dict):
        raise CollisionError(f'marker {index} must be a mapping')
    header = entry.get('header') or {}
    pose = entry.get('pose') or {}
    position = pose.get('position') or {} if isinstance(pose, dict) else {}
    orientation = pose.get('orientation') or {} if isinstance(pose, dict) else {}
    scale = entry.get('scale') or {}
    for part, what in ((header, 'header'), (position, 'pose.position'),
                       (orientation, 'pose.orientation'), (scale, 'scale')):
        if not isinstance(part, dict):
            raise CollisionError(f'marker {index}: {what} must be a mapping')

    def number(part, key, default, what):
        value = part.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CollisionError(f'marker {index}: {what}.{key} must be a number, got '
                                 f'{shorten(value)}')
        return float(value)
    marker_id, marker_type = entry.get('id', 0), entry.get('type', 0)
    action = entry.get('action', ADD)
    for value, what in ((marker_id, 'id'), (marker_type, 'type'), (action, 'action')):
        if isinstance(value, bool) or not isinstance(value, int):
            raise CollisionError(f'marker {index}: {what} must be an integer, got '
                                 f'{shorten(value)}')
    return {
        'ns': str(entry.get('ns', '')), 'id': marker_id, 'type': marker_type,
        'action': action, 'frame_id': str(header.get('frame_id', '')),
        'position': [number(position, key, 0.0, 'pose.position') for key in 'xyz'],
        # geometry_msgs/Quaternion defaults to the identity.
        'orientation': [number(orientation, key, 1.0 if key == 'w' else 0.0,
                               'pose.orientation') for key in 'xyzw'],
        'scale': [number(scale, key, 0.0, 'scale') for key in 'xyz'],
    }
