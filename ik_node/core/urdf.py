"""
Read the serial chain between two links of a URDF (standard library XML only).

Only top-level ``<joint>`` elements count, so ``<transmission>`` blocks that name joints
do not confuse the reader, and only the path from the base link to the tip link is kept,
so branches such as gripper fingers are ignored.
"""

import math
import xml.etree.ElementTree as ElementTree

from ik_node.core.chain import Chain, Joint
from ik_node.core.errors import URDFError
from ik_node.core.rotations import rpy_to_matrix
import numpy as np

__all__ = ['chain_from_urdf', 'chain_from_urdf_file', 'urdf_links']

_MOVABLE = {'revolute', 'continuous', 'prismatic'}


def chain_from_urdf_file(path, base_link, tip_link):
    """
    Read a URDF file and return the chain from ``base_link`` to ``tip_link``.

    :param path: path of the URDF file
    :param base_link: name of the link goals are expressed in
    :param tip_link: name of the tool link
    :return: ``Chain``
    :raises URDFError: unreadable file, malformed XML, or no such chain
    """
    try:
        with open(path, encoding='utf-8') as stream:
            text = stream.read()
    except OSError as error:
        raise URDFError(f'cannot read URDF file {str(path)!r}: {error.strerror}') from None
    return chain_from_urdf(text, base_link, tip_link)


def _parse(text):
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise URDFError(f'malformed URDF XML: {error}') from None
    if root.tag != 'robot':
        raise URDFError(f'URDF root element must be <robot>, got <{root.tag}>')
    return root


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
    for element in root.findall('joint'):
        parent, child = element.find('parent'), element.find('child')
        if parent is None or child is None:
            raise URDFError(f'joint {element.get("name")!r} lacks a <parent> or <child> link')
        links.update((parent.get('link'), child.get('link')))
        joint_to_child[child.get('link')] = element
    for which, name in (('base_link', base_link), ('tip_link', tip_link)):
        if name not in links:
            raise URDFError(f'{which} {name!r} is not a link of this URDF; links are: '
                            f'{", ".join(sorted(str(link) for link in links))}')
    path = []
    link = tip_link
    while link != base_link:
        element = joint_to_child.get(link)
        if element is None:
            raise URDFError(f'tip_link {tip_link!r} does not descend from base_link '
                            f'{base_link!r}: the path up from the tip ends at root {link!r}')
        path.append(element)
        link = element.find('parent').get('link')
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
            raise URDFError(f'joint {name!r} has type {joint_type!r}, which a serial IK chain '
                            f'cannot hold (movable types: revolute, continuous, prismatic)')
        lower, upper = _limits(element, name, joint_type)
        joints.append(Joint(name, joint_type, pending, _axis(element, name), lower, upper))
        pending = np.eye(4)
    if not joints:
        raise URDFError(f'no movable joint between base_link {base_link!r} and tip_link '
                        f'{tip_link!r}')
    return Chain(joints, pending, base_link, tip_link, planar=False)


def _floats(text, count, what):
    try:
        values = [float(item) for item in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(value) for value in values):
        raise URDFError(f'{what} must be {count} finite numbers, got {text!r}')
    return values


def _origin(element, name):
    origin = element.find('origin')
    transform = np.eye(4)
    if origin is None:
        return transform
    xyz = _floats(origin.get('xyz', '0 0 0'), 3, f'origin xyz of joint {name!r}')
    rpy = _floats(origin.get('rpy', '0 0 0'), 3, f'origin rpy of joint {name!r}')
    transform[:3, :3] = rpy_to_matrix(*rpy)
    transform[:3, 3] = xyz
    return transform


def _axis(element, name):
    axis_element = element.find('axis')
    text = '1 0 0' if axis_element is None else axis_element.get('xyz', '1 0 0')
    axis = np.array(_floats(text, 3, f'axis of joint {name!r}'))
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        raise URDFError(f'joint {name!r} has a zero axis {text!r}')
    return axis / norm


def _limits(element, name, joint_type):
    if joint_type == 'continuous':
        return -math.inf, math.inf
    limit = element.find('limit')
    if limit is None:
        raise URDFError(f'{joint_type} joint {name!r} has no <limit> element')
    lower = _floats(limit.get('lower', '0'), 1, f'lower limit of joint {name!r}')[0]
    upper = _floats(limit.get('upper', '0'), 1, f'upper limit of joint {name!r}')[0]
    if lower > upper:
        raise URDFError(f'joint {name!r} has lower limit {lower} above upper limit {upper}')
    return lower, upper
