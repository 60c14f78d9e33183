"""
Read the serial chain between two links of a URDF (standard library XML only).

Only top-level ``<joint>`` elements count, so ``<transmission>`` blocks that name joints
do not confuse the reader, and only the path from the base link to the tip link is kept,
so branches such as gripper fingers are ignored.
"""

from dataclasses import dataclass
import math
import xml.etree.ElementTree as ElementTree

from ik_node.core.chain import Chain, Joint
from ik_node.core.errors import URDFError
from ik_node.core.limits import (MAX_FILE_BYTES, MAX_GOAL_MAGNITUDE, parse_decimal,
                                 read_text_file, shorten, shorten_text)
from ik_node.core.rotations import rpy_to_matrix
import numpy as np

__all__ = ['chain_from_urdf', 'chain_from_urdf_file', 'element_origin', 'floats', 'parse_urdf',
           'TreeJoint', 'urdf_joints',
           'urdf_links']

_MOVABLE = {'revolute', 'continuous', 'prismatic'}


def chain_from_urdf_file(path, base_link, tip_link):
    """
    Read a URDF file and return the chain from ``base_link`` to ``tip_link``.

    :param path: path of the URDF file
    :param base_link: name of the link goals are expressed in
    :param tip_link: name of the tool link
    :return: ``Chain``
    :raises URDFError: not a regular file, unreadable, over ``MAX_FILE_BYTES``, malformed
        XML, or no such chain
    """
    return chain_from_urdf(read_text_file(path, 'URDF file', URDFError), base_link, tip_link)


def _parse(text, what='URDF', error_type=URDFError):
    if len(text) > MAX_FILE_BYTES:
        raise error_type(f'{what} text of {len(text)} characters is larger than the limit of '
                         f'{MAX_FILE_BYTES}')
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise error_type(f'malformed {what} XML: {error}') from None
    if root.tag != 'robot':
        raise error_type(f'{what} root element must be <robot>, got <{root.tag}>')
    return root


def parse_urdf(text, what='URDF', error_type=URDFError):
    """
    Parse URDF XML (or an SRDF, whose root is ``<robot>`` too); return its ``<robot>``.

    :param text: the XML
    :param what: what it is, for the error message
    :param error_type: the ``IKError`` subclass to raise
    :return: ``xml.etree.ElementTree.Element``
    :raises error_type: larger than ``MAX_FILE_BYTES``, malformed XML or another root
    """
    return _parse(text, what, error_type)


@dataclass(frozen=True, eq=False)
class TreeJoint:
    """
    One joint of a URDF's tree, movable or not.

    :param name: joint name
    :param joint_type: URDF type (``fixed``, ``revolute``, ...)
    :param parent: parent link name
    :param child: child link name
    :param origin: (4, 4) transform from the parent link to the child at q = 0
    :param axis: (3,) unit axis; (1, 0, 0) for joints that have none
    :param lower: lower limit in [rad] or [m] (``-inf`` when unlimited, 0 when fixed)
    :param upper: upper limit in [rad] or [m] (``inf`` when unlimited, 0 when fixed)
    """

    name: str
    joint_type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float


def urdf_joints(root):
    """
    Return every top-level joint of a parsed URDF as a ``TreeJoint``, in document order.

    Joints of types a serial chain cannot hold (floating, planar) are kept with their
    origin only: they stand still.

    :param root: the ``<robot>`` element of ``parse_urdf``
    :return: list of ``TreeJoint``
    :raises URDFError: a joint without a name, parent or child, or with a bad origin,
        axis or limit
    """
    joints = []
    for index, element in enumerate(root.findall('joint')):
        name, parent, child = _joint_ends(element, index)
        joint_type = element.get('type')
        if joint_type in _MOVABLE:
            axis = _axis(element, name)
            lower, upper = _limits(element, name, joint_type)
        else:
            axis, lower, upper = np.array([1.0, 0.0, 0.0]), 0.0, 0.0
        joints.append(TreeJoint(name, joint_type, parent, child, _origin(element, name), axis,
                                lower, upper))
    return joints


def _joint_ends(element, index):
    """Return (name, parent link, child link) of a ``<joint>``, or raise naming it."""
    name = element.get('name')
    if not name:
        raise URDFError(f'joint number {index + 1} of the URDF has no name')
    ends = [element.find(end) for end in ('parent', 'child')]
    if any(end is None or not end.get('link') for end in ends):
        raise URDFError(f'joint {shorten(name)} needs <parent link="..."/> and '
                        f'<child link="..."/>')
    return name, ends[0].get('link'), ends[1].get('link')


def urdf_links(text):
    """
    Return the names of every link a URDF declares, in document order.

    :param text: URDF XML
    :return: list of link names
    :raises URDFError: malformed XML
    """
    return [link.get('name') for link in _parse(text).findall('link')]


def chain_from_urdf(text, base_link, tip_link):
    """
    Parse URDF XML and return the chain from ``base_link`` to ``tip_link``.

    :param text: URDF XML
    :param base_link: name of the link goals are expressed in
    :param tip_link: name of the tool link
    :return: ``Chain`` whose fixed joints are folded into the next origin or the tool
    :raises URDFError: malformed XML, unknown link, links not connected, a joint with a
        bad origin, axis or limit, or no movable joint between the links
    """
    root = _parse(text)
    links = {link.get('name') for link in root.findall('link')}
    joint_to_child = {}
    for index, element in enumerate(root.findall('joint')):
        name, parent, child = _joint_ends(element, index)
        if child in joint_to_child:
            raise URDFError(f'link {shorten(child)} is the child of two joints, '
                            f'{shorten(joint_to_child[child].get("name"))} and {shorten(name)}: '
                            f'a URDF is a tree')
        links.update((parent, child))
        joint_to_child[child] = element
    for which, name in (('base_link', base_link), ('tip_link', tip_link)):
        if name not in links:
            raise URDFError(f'{which} {shorten(name)} is not a link of this URDF; links are: '
                            f'{shorten_text(", ".join(sorted(str(link) for link in links)))}')
    path = []
    link = tip_link
    seen = {link}
    while link != base_link:
        element = joint_to_child.get(link)
        if element is None:
            raise URDFError(f'tip_link {shorten(tip_link)} does not descend from base_link '
                            f'{shorten(base_link)}: the path up from the tip ends at root '
                            f'{shorten(link)}')
        path.append(element)
        link = element.find('parent').get('link')
        if link in seen:
            raise URDFError(f'the joints above tip_link {shorten(tip_link)} form a cycle '
                            f'through link {shorten(link)}: a URDF is a tree')
        seen.add(link)
    path.reverse()

    joints = []
    pending = np.eye(4)
    for element in path:
        name = element.get('name')
        joint_type = element.get('type')
        pending = pending @ _origin(element, name)
        if joint_type == 'fixed':
            continue
        if joint_type not in _MOVABLE:
            raise URDFError(f'joint {shorten(name)} has type {shorten(joint_type)}, which a '
                            f'serial IK chain cannot hold (movable types: revolute, '
                            f'continuous, prismatic)')
        lower, upper = _limits(element, name, joint_type)
        joints.append(Joint(name, joint_type, pending, _axis(element, name), lower, upper,
                            _velocity(element, name)))
        pending = np.eye(4)
    if not joints:
        raise URDFError(f'no movable joint between base_link {shorten(base_link)} and '
                        f'tip_link {shorten(tip_link)}')
    return Chain(joints, pending, base_link, tip_link, planar=False)


def floats(text, count, what, magnitude=math.inf):
    """
    Return ``count`` plain decimal numbers of a URDF attribute, each within ``magnitude``.

    :raises URDFError: fewer, more, or not plain finite numbers
    """
    return _floats(text, count, what, magnitude)


def _floats(text, count, what, magnitude=math.inf):
    items = text.split(maxsplit=count)
    values = [parse_decimal(item) for item in items] if len(items) == count else []
    if len(values) == count and all(
            value is not None and abs(value) <= magnitude for value in values):
        return values
    bound = '' if magnitude == math.inf else f' of magnitude at most {magnitude:g}'
    raise URDFError(f'{what} must be {count} finite numbers{bound}, got {shorten(text)}')


def element_origin(element, what):
    """
    Return the transform of an element's ``<origin xyz rpy>``; identity without one.

    :param element: an XML element that may hold ``<origin>``
    :param what: what the element is, for the error message
    :return: (4, 4) transform
    :raises URDFError: xyz or rpy that are not three finite numbers
    """
    return _origin(element, what, '')


def _origin(element, name, prefix='joint '):
    origin = element.find('origin')
    transform = np.eye(4)
    if origin is None:
        return transform
    what = f'{prefix}{shorten(name)}' if prefix else name
    xyz = _floats(origin.get('xyz', '0 0 0'), 3, f'origin xyz of {what}', MAX_GOAL_MAGNITUDE)
    rpy = _floats(origin.get('rpy', '0 0 0'), 3, f'origin rpy of {what}', MAX_GOAL_MAGNITUDE)
    transform[:3, :3] = rpy_to_matrix(*rpy)
    transform[:3, 3] = xyz
    return transform


def _axis(element, name):
    axis_element = element.find('axis')
    text = '1 0 0' if axis_element is None else axis_element.get('xyz', '1 0 0')
    axis = np.array(_floats(text, 3, f'axis of joint {shorten(name)}', MAX_GOAL_MAGNITUDE))
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        raise URDFError(f'joint {shorten(name)} has a zero axis {shorten(text)}')
    return axis / norm


def _velocity(element, name):
    """Return ``<limit velocity>`` in [rad/s] or [m/s]; nan when absent or not > 0."""
    limit = element.find('limit')
    if limit is None or limit.get('velocity') is None:
        return math.nan
    velocity = _floats(limit.get('velocity'), 1, f'velocity limit of joint {shorten(name)}',
                       math.inf)[0]
    return velocity if velocity > 0.0 else math.nan


def _limits(element, name, joint_type):
    if joint_type == 'continuous':
        return -math.inf, math.inf
    limit = element.find('limit')
    if limit is None:
        raise URDFError(f'{joint_type} joint {shorten(name)} has no <limit> element')
    lower = _floats(limit.get('lower', '0'), 1, f'lower limit of joint {shorten(name)}',
                    MAX_GOAL_MAGNITUDE)[0]
    upper = _floats(limit.get('upper', '0'), 1, f'upper limit of joint {shorten(name)}',
                    MAX_GOAL_MAGNITUDE)[0]
    if lower > upper:
        raise URDFError(f'joint {shorten(name)} has lower limit {lower} above upper limit '
                        f'{upper}')
    return lower, upper
