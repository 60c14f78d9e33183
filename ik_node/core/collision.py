"""
The robot's collision model and the world: spheres on links, pairs to check, obstacles.

A ``CollisionModel`` is flat arrays, the way VAMP and cuRobo keep theirs: sphere centres
in the frame that carries their link, radii, each link's range of spheres, the frame
that carries each link (a chain joint's frame, or -1 for the base frame, which the
chain's joints do not move), and the link pairs to check. A ``World`` is flat arrays of
boxes, spheres and cylinders in the chain's base frame. The kernel loops over both;
nothing in it knows a mesh, a URDF or a marker.

Where a model comes from is here: a URDF's ``<collision>`` geometry (primitives, and
meshes read with trimesh and fitted by ``spheres.fit_cached``), or a sphere file in
cuRobo's ``collision_spheres`` layout; pairs are dropped when they can never change
(two links on one rigid body), touch by construction (adjacent links), are disabled by
an SRDF, or are found in collision in nearly every sampled configuration (MoveIt Setup
Assistant's rule), each with its reason kept for the log.
"""

from concurrent.futures import ThreadPoolExecutor
import dataclasses
from dataclasses import dataclass, field
import math
import os
import threading

from ik_node.core import exact as exact_geometry
from ik_node.core.chain import Chain, Joint, JOINT_TYPES
from ik_node.core.errors import CollisionError
from ik_node.core.kernel.clouds import empty_cloud
from ik_node.core.kinematics import joint_frames
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, shorten, shorten_text
from ik_node.core.meshes import link_geometry, Once
from ik_node.core.pairs import sampled_rules
from ik_node.core.rotations import quaternion_to_matrix
from ik_node.core.urdf import parse_urdf, urdf_joints
import numpy as np

__all__ = ['CollisionError', 'CollisionModel', 'MAX_OBSTACLES', 'MAX_SPHERE_RADIUS',
           'model_from_spheres', 'model_from_urdf', 'NoCollisionGeometry', 'Obstacle',
           'read_sphere_file', 'srdf_disabled_pairs', 'standing_joints', 'World']

#: Most obstacles in one world.
MAX_OBSTACLES = 10_000
#: Largest sphere radius a sphere file may give, in [m].
MAX_SPHERE_RADIUS = 10.0
#: Spheres of a link under one bounding sphere of the kernel's two-level check.
GROUP_SIZE = 8
#: Obstacle kinds, as the kernel numbers them.
OBSTACLE_KINDS = ('box', 'sphere', 'cylinder')


class NoCollisionGeometry(CollisionError):
    """A URDF has no ``<collision>`` element on any link: answers cannot be checked."""


@dataclass(frozen=True, eq=False)
class CollisionModel:
    """
    Spheres on the links of a robot, and the link pairs to check.

    :param link_names: (L,) names of the links that hold spheres
    :param link_frames: (L,) the chain joint whose frame carries each link, -1 for the
        base frame (links the chain's joints do not move)
    :param link_spheres: per link, (k, 4) spheres in the link's own frame [m]
    :param link_offsets: (L, 4, 4) transform from the carrying frame to each link's frame
    :param pairs: (P, 2) indices of the link pairs to check
    :param skipped: (link, link, reason) of every pair not checked
    :param padding: added to every radius, in [m]
    :param source: where the spheres came from, for people
    :param exact: the links' real geometry (``exact.ExactGeometry``, in ``link_names``
        order), or None: the spheres are all there is (a sphere file, no python-fcl)
    """

    link_names: tuple
    link_frames: np.ndarray
    link_spheres: tuple
    link_offsets: np.ndarray
    pairs: np.ndarray
    skipped: tuple
    padding: float
    source: str
    exact: object = None
    kernel_arrays: tuple = field(init=False, repr=False)
    #: (S,) radii, padding included, and each link's first sphere (L + 1,), in the order
    #: of the kernel's arrays
    radii: np.ndarray = field(init=False, repr=False)
    sphere_start: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        """Build the flat arrays the kernel reads."""
        centers, radii, groups, group_start, group_spheres = [], [], [], [0], [0]
        bounds = np.zeros((len(self.link_spheres), 4))
        for link, spheres in enumerate(self.link_spheres):
            offset = self.link_offsets[link]
            placed = spheres[:, :3] @ offset[:3, :3].T + offset[:3, 3]
            padded = spheres[:, 3] + self.padding
            # Along the link's longest direction, so that each group of GROUP_SIZE
            # neighbouring spheres has a tight bounding sphere of its own.
            if len(placed) > 1:
                axis = np.linalg.svd(placed - placed.mean(axis=0))[2][0]
                order = np.argsort(placed @ axis, kind='stable')
                placed, padded = placed[order], padded[order]
            centers.append(placed)
            radii.append(padded)
            bounds[link] = _bounding_sphere(placed, padded)
            for first in range(0, len(placed), GROUP_SIZE):
                groups.append(_bounding_sphere(placed[first:first + GROUP_SIZE],
                                               padded[first:first + GROUP_SIZE]))
                group_spheres.append(group_spheres[-1] + len(placed[first:first + GROUP_SIZE]))
            group_start.append(len(groups))
        counts = [len(spheres) for spheres in self.link_spheres]
        start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        pairs = np.asarray(self.pairs, dtype=np.int64).reshape(-1, 2)
        radii = np.concatenate(radii) if radii else np.zeros(0)
        object.__setattr__(self, 'radii', radii)
        object.__setattr__(self, 'sphere_start', start)
        spheres = np.column_stack([np.vstack(centers), radii]) if centers else np.zeros((0, 4))
        # The links' outlines (``exact.outline_arrays``) follow the spheres and the groups.
        points, clusters, cluster_start, cluster_points = exact_geometry.outline_arrays(
            self.exact, self.link_offsets, self.padding)
        index = np.concatenate([[len(counts), len(groups), len(pairs)], start,
                                np.asarray(self.link_frames, dtype=np.int64), pairs.ravel(),
                                group_start, group_spheres, [len(clusters)], cluster_start,
                                cluster_points + len(spheres),
                                exact_geometry.convex_flags(self.exact, len(counts))]
                               ).astype(np.int64)
        arrays = (np.ascontiguousarray(np.vstack([spheres, points])),
                  np.ascontiguousarray(np.vstack([bounds, np.array(groups).reshape(-1, 4),
                                                  clusters])),
                  np.ascontiguousarray(index))
        object.__setattr__(self, 'kernel_arrays', arrays)

    @property
    def sphere_count(self):
        """Return the number of spheres."""
        return int(self.sphere_start[-1])

    def sphere_counts(self):
        """Return {link name: number of spheres}."""
        return {name: len(spheres) for name, spheres in zip(self.link_names, self.link_spheres)}

    def describe_pairs(self):
        """Return a sentence: how many pairs are checked and why the others are not."""
        reasons = {}
        for _, _, reason in self.skipped:
            reasons[reason] = reasons.get(reason, 0) + 1
        why = ', '.join(f'{count} {reason}' for reason, count in sorted(reasons.items()))
        return (f'{len(self.pairs)} link pairs checked, {len(self.skipped)} not'
                + (f' ({why})' if why else ''))

    def with_padding(self, padding):
        """Return this model with another padding."""
        return dataclasses.replace(self, padding=padding)

    def link_pose(self, frames, link):
        """
        Return one link's pose (4, 4) in the base frame, from one configuration's frames.

        :param frames: (dof, 4, 4) joint frames of one configuration
        """
        carrier, offset = self.link_frames[link], self.link_offsets[link]
        return offset if carrier < 0 else frames[carrier] @ offset

    def relative_poses(self, frames, links):
        """
        Return, for each (a, b) of ``links`` (k, 2), b's frame in a's (k, 4, 4).

        :param frames: (k, dof, 4, 4) joint frames of each pair's own configuration
        """
        links = np.asarray(links, dtype=np.int64).reshape(-1, 2)
        carriers = _with_base(frames)
        rows = np.arange(len(links))
        first = carriers[rows, self.link_frames[links[:, 0]] + 1] @ self.link_offsets[links[:, 0]]
        second = carriers[rows, self.link_frames[links[:, 1]] + 1] @ \
            self.link_offsets[links[:, 1]]
        rotation = np.swapaxes(first[:, :3, :3], 1, 2)
        relative = np.zeros((len(links), 4, 4))
        relative[:, :3, :3] = rotation @ second[:, :3, :3]
        relative[:, :3, 3:] = rotation @ (second[:, :3, 3:] - first[:, :3, 3:])
        relative[:, 3, 3] = 1.0
        return relative


def _with_base(frames):
    """
    Return joint frames (..., dof, 4, 4) with the base's (identity) put first.

    A link's carrier is then entry ``link_frames + 1``: -1, the base, is entry 0.
    """
    identity = np.broadcast_to(np.eye(4), frames.shape[:-3] + (1, 4, 4))
    return np.concatenate([identity, frames], axis=-3)


def _bounding_sphere(centers, radii):
    """Return (x, y, z, r) of a sphere holding every given sphere."""
    middle = 0.5 * (np.min(centers - radii[:, None], axis=0)
                    + np.max(centers + radii[:, None], axis=0))
    return np.array([*middle, np.max(np.linalg.norm(centers - middle, axis=1) + radii)])


def _no_world():
    return np.zeros((0, 5, 4))


@dataclass(frozen=True, eq=False)
class Obstacle:
    """
    One obstacle of the world, in the chain's base frame.

    :param name: ``ns/id``, as a marker names it
    :param kind: one of ``OBSTACLE_KINDS``
    :param pose: (4, 4) pose of its centre
    :param size: (3,) full sizes [m], as RViz reads a marker's scale: a box's x, y, z; a
        sphere's diameter (x); a cylinder's diameter (x) and height (z)
    """

    name: str
    kind: str
    pose: np.ndarray
    size: np.ndarray


class World:
    """Obstacles in the chain's base frame, as flat arrays for the kernel."""

    def __init__(self, obstacles=(), cloud=None):
        """
        Take obstacles, checked, and at most one point cloud.

        :param obstacles: ``Obstacle`` sequence
        :param cloud: a ``cloud.Cloud``, or None
        :raises CollisionError: more than ``MAX_OBSTACLES``, or an obstacle with a bad
            kind, pose or size (the message names it)
        """
        self.obstacles = tuple(obstacles)
        self.cloud = cloud
        if len(self.obstacles) > MAX_OBSTACLES:
            raise CollisionError(f'{len(self.obstacles)} obstacles; the limit is '
                                 f'{MAX_OBSTACLES}')
        kinds, frames, sizes, bounds = [], [], [], []
        for obstacle in self.obstacles:
            name = shorten_text(obstacle.name)
            if obstacle.kind not in OBSTACLE_KINDS:
                raise CollisionError(f'obstacle {name} has kind {shorten(obstacle.kind)}; '
                                     f'kinds are {", ".join(OBSTACLE_KINDS)}')
            size = np.asarray(obstacle.size, dtype=float)
            pose = np.asarray(obstacle.pose, dtype=float)
            if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0.0) or \
                    np.max(size) > MAX_GOAL_MAGNITUDE:
                raise CollisionError(f'obstacle {name} needs sizes > 0 and finite, got '
                                     f'{shorten(size.tolist())}')
            if pose.shape != (4, 4) or not np.all(np.isfinite(pose)) or \
                    np.max(np.abs(pose[:3, 3])) > MAX_GOAL_MAGNITUDE:
                raise CollisionError(f'obstacle {name} has a pose that is not finite or '
                                     f'out of range')
            kind = OBSTACLE_KINDS.index(obstacle.kind)
            half = 0.5 * size
            if kind == 1:
                half = np.array([half[0], 0.0, 0.0])
                bound = half[0]
            elif kind == 2:
                half = np.array([half[0], half[2], 0.0])
                bound = math.hypot(half[0], half[1])
            else:
                bound = float(np.linalg.norm(half))
            kinds.append(kind)
            frames.append(pose[:3, :4])
            sizes.append(half)
            bounds.append(bound)
        #: (O, 5, 4) packed for the kernel: rotation and centre, (kind, half sizes),
        #: (bounding radius, 0, 0, 0); then the cloud's three arrays
        packed = _no_world()
        if kinds:
            packed = np.zeros((len(kinds), 5, 4))
            packed[:, :3, :] = frames
            packed[:, 3, 0] = kinds
            packed[:, 3, 1:] = sizes
            packed[:, 4, 0] = bounds
        self.kernel_arrays = (packed, *(empty_cloud() if cloud is None else
                                        cloud.kernel_arrays))

    def with_cloud(self, cloud):
        """Return this world's obstacles with another cloud (None: none)."""
        return World(self.obstacles, cloud)

    def __len__(self):
        """Return the number of obstacles (the cloud aside)."""
        return len(self.obstacles)

    def __bool__(self):
        """Tell whether there is anything to avoid: an obstacle or a cloud."""
        return bool(self.obstacles) or self.cloud is not None

    def names(self):
        """Return the obstacles' names, in kernel order, then the cloud's."""
        cloud = [] if self.cloud is None else ['collision_cloud']
        return [obstacle.name for obstacle in self.obstacles] + cloud


# --- sphere files -------------------------------------------------------------------------

def read_sphere_file(path):
    """
    Read a sphere file: YAML mapping each link to ``[{center: [x, y, z], radius: r}, ...]``.

    The layout of cuRobo's ``collision_spheres`` (a top-level ``collision_spheres`` key is
    read through too), so its robot files load as they are.

    :param path: file path
    :return: {link name: (k, 4) spheres in the link frame}
    :raises CollisionError: unreadable, not YAML, or a sphere with a bad centre or a
        radius that is not within (0, ``MAX_SPHERE_RADIUS``] m (the message names it);
        the whole file is refused, since a sphere left out leaves its link unprotected
    """
    import yaml
    from ik_node.core.limits import read_text_file
    name = shorten(str(path))
    text = read_text_file(path, 'sphere file', CollisionError)
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise CollisionError(f'sphere file {name} is not valid YAML: '
                             f'{shorten_text(str(error), 300)}') from None
    if isinstance(document, dict) and isinstance(document.get('collision_spheres'), dict):
        document = document['collision_spheres']
    if not isinstance(document, dict) or not document:
        raise CollisionError(f'sphere file {name} must map link names to lists of '
                             f'{{center: [x, y, z], radius: r}}')
    links = {}
    for link, entries in document.items():
        if not isinstance(link, str) or not isinstance(entries, list):
            raise CollisionError(f'sphere file {name}: link {shorten(link)} needs a list of '
                                 f'{{center: [x, y, z], radius: r}}')
        spheres = []
        for index, entry in enumerate(entries):
            where = f'sphere file {name}: sphere {index} of link {shorten(link)}'
            if not isinstance(entry, dict) or set(entry) - {'center', 'radius'}:
                raise CollisionError(f'{where} must be {{center: [x, y, z], radius: r}}, got '
                                     f'{shorten(entry)}')
            center, radius = entry.get('center'), entry.get('radius')
            if not isinstance(center, list) or len(center) != 3 or not all(
                    _is_number(value) and abs(value) <= MAX_GOAL_MAGNITUDE for value in center):
                raise CollisionError(f'{where} has centre {shorten(center)}; it needs 3 finite '
                                     f'numbers')
            if not _is_number(radius) or not 0.0 < radius <= MAX_SPHERE_RADIUS:
                raise CollisionError(f'{where} has radius {shorten(radius)}; radii must be '
                                     f'within (0, {MAX_SPHERE_RADIUS:g}] m')
            spheres.append([*map(float, center), float(radius)])
        if spheres:
            links[link] = np.array(spheres)
    return links


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


# --- SRDF -------------------------------------------------------------------------------

def srdf_disabled_pairs(text, links, warn):
    """
    Return the link pairs an SRDF's ``<disable_collisions>`` elements disable.

    :param text: SRDF XML
    :param links: the URDF's link names
    :param warn: called with a line for each pair naming an unknown link (ignored)
    :return: set of frozensets of two link names
    :raises CollisionError: not XML, larger than ``MAX_FILE_BYTES``, or another root
    """
    root = parse_urdf(text, 'SRDF', CollisionError)
    pairs = set()
    for element in root.iter('disable_collisions'):
        first, second = element.get('link1'), element.get('link2')
        unknown = [link for link in (first, second) if link not in links]
        if unknown:
            warn(f'SRDF disables {shorten(first)} / {shorten(second)}, but '
                 f'{shorten(unknown[0])} is not a link of the URDF: pair ignored')
            continue
        pairs.add(frozenset((first, second)))
    return pairs


# --- from a URDF --------------------------------------------------------------------------

class Progress:
    """
    Say how far a long piece of work is, once a second, from a thread of its own.

    The work sets ``state`` as it goes; nothing is said when it ends within a second, or
    when there is no one to tell (``inform`` None).
    """

    def __init__(self, inform):
        """Take where lines go."""
        self.inform, self.state = inform, ''
        self._stop = threading.Event()
        self._thread = None

    def __enter__(self):
        """Start saying, if there is anyone to tell."""
        if self.inform is not None:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exception):
        """Stop saying."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def _run(self):
        while not self._stop.wait(1.0):
            if self.state:
                self.inform(f'new robot: {self.state}')


def _joint_motion(joint, value):
    """Return the transform of a tree joint at ``value``: origin @ motion, by the kernel's FK."""
    if joint.joint_type not in JOINT_TYPES:
        return joint.origin
    alone = Chain([Joint(joint.name, joint.joint_type, joint.origin, joint.axis,
                         joint.lower if joint.joint_type != 'continuous' else -math.inf,
                         joint.upper if joint.joint_type != 'continuous' else math.inf)])
    return joint_frames(alone, [value])[0][0]


def _standing_value(joint, joint_positions):
    """Return where a joint the chain does not move stands: joint_states, else 0 or mid."""
    value = (joint_positions or {}).get(joint.name)
    if value is not None and math.isfinite(value):
        return float(value)
    if joint.lower <= 0.0 <= joint.upper:
        return 0.0
    return 0.5 * (joint.lower + joint.upper)


def _placements(joints, chain, links, joint_positions):
    """Return {link: (carrying chain joint or -1, (4, 4) offset from that frame)}."""
    by_child = {joint.child: joint for joint in joints}
    chain_index = {name: index for index, name in enumerate(chain.joint_names)}

    def up(link):
        offset = np.eye(4)
        while link in by_child:
            joint = by_child[link]
            if joint.name in chain_index:
                return chain_index[joint.name], offset
            offset = _joint_motion(joint, _standing_value(joint, joint_positions)) @ offset
            link = joint.parent
        return -1, offset

    placements = {link: up(link) for link in links}
    # Links no chain joint moves stand in the root's frame: express them in the base's.
    frame, base_in_root = up(chain.base_frame)
    root_to_base = np.linalg.inv(base_in_root)
    for link, (frame, offset) in placements.items():
        if frame < 0:
            placements[link] = (-1, root_to_base @ offset)
    return placements, by_child


def model_from_urdf(text, chain, resolve, srdf=None, joint_positions=None, padding=0.0,
                    warn=None, cache=None, inform=None):
    """
    Build the collision model of every link of a URDF from its ``<collision>`` geometry.

    :param text: URDF XML (the one the chain was read from)
    :param chain: ``Chain`` read from it
    :param resolve: callable turning a mesh filename (``package://``, ``file://``,
        relative) into a path
    :param srdf: optional SRDF XML whose ``<disable_collisions>`` pairs are not checked
    :param joint_positions: {joint name: position} where joints the chain does not move
        stand (the latest joint_states); others stand at 0, or mid-range when 0 is outside
    :param padding: added to every radius, in [m]
    :param warn: called with a line for every SRDF pair ignored
    :param cache: cache directory of fits and sampled pairs; default
        ``spheres.cache_directory()``
    :param inform: called once a second, while the work lasts, with a line saying how
        far the fits and the pairs' sample are (a new robot; a cached one is quick)
    :return: ``CollisionModel``
    :raises NoCollisionGeometry: no link has collision geometry
    :raises CollisionError: a mesh that cannot be found or read, a bad primitive, a bad
        SRDF (the message names it)
    """
    root = parse_urdf(text)
    elements = [element for element in root.findall('link') if element.find('collision')
                is not None]
    # A new robot's pairs are decided on the exact geometry: the FCL objects of each shape
    # not yet fitted (seconds of work under the GIL for large meshes) are built on a
    # thread of their own while the fit's loops run without the GIL. Shapes whose fit is
    # cached build theirs at their first check.
    meshes, builder = Once(), ThreadPoolExecutor(max_workers=1)
    build = (lambda shape: builder.submit(shape.fcl_geometry)) \
        if srdf is None and exact_geometry.available() else None
    with Progress(inform) as progress:
        progress.state = f'fitting collision spheres: 0 of {len(elements)} links'
        done = []

        def fit(element):
            geometry = link_geometry(element, resolve, cache, meshes, build)
            done.append(element.get('name'))
            progress.state = (f'fitting collision spheres: {len(done)} of {len(elements)} '
                              f'links (last: {shorten(done[-1])})')
            return geometry
        # Links fit on every core: the fit's loops run without the GIL (kernel.fitting).
        workers = min(len(elements), os.cpu_count() or 1) or 1
        try:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                geometry = list(pool.map(fit, elements))
        except BaseException:
            builder.shutdown(wait=False, cancel_futures=True)
            raise
        builder.shutdown(wait=False)  # the builds go on; a check waits for its link's
        return _urdf_model(root, chain, elements, geometry, srdf, joint_positions, padding,
                           warn, cache, progress)


def _urdf_model(root, chain, elements, geometry, srdf, joint_positions, padding, warn, cache,
                progress):
    spheres, shapes = {}, {}
    for element, (fitted, link_shapes) in zip(elements, geometry):
        if len(fitted):
            spheres[element.get('name')] = fitted
            shapes[element.get('name')] = link_shapes
    if not spheres:
        raise NoCollisionGeometry('no collision geometry in the URDF')
    return _assemble(root, chain, spheres, srdf, joint_positions, padding, warn, cache,
                     'URDF collision geometry', shapes, progress)


def standing_joints(text, chain):
    """
    Return the movable joints of a URDF that the chain does not move (fingers, a torso).

    :param text: URDF XML
    :param chain: ``Chain`` read from it
    :return: tuple of joint names
    """
    chain_joints = set(chain.joint_names)
    return tuple(joint.name for joint in urdf_joints(parse_urdf(text))
                 if joint.joint_type in ('revolute', 'continuous', 'prismatic')
                 and joint.name not in chain_joints)


def model_from_spheres(text, chain, spheres, srdf=None, joint_positions=None, padding=0.0,
                       warn=None, cache=None, source='sphere file'):
    """
    Build a collision model from given spheres per link (``read_sphere_file``).

    :param text: URDF XML of the robot, or None for a chain without one (planar): the
        spheres' links are then the chain's joint frames (``joint1`` ...) and its tool
    :param spheres: {link name: (k, 4) spheres in the link frame}
    :raises CollisionError: a sphere file naming a link the robot does not have
    """
    if text is None:
        return _planar_model(chain, spheres, padding, warn, cache, source)
    root = parse_urdf(text)
    links = {element.get('name') for element in root.findall('link')}
    for joint in urdf_joints(root):
        links.update((joint.parent, joint.child))
    unknown = sorted(set(spheres) - links)
    if unknown:
        raise CollisionError(f'the sphere file names link {shorten(unknown[0])}, which the '
                             f'URDF does not have')
    return _assemble(root, chain, spheres, srdf, joint_positions, padding, warn, cache, source)


def _planar_model(chain, spheres, padding, warn, cache, source):
    """Build the model of a chain without a URDF: link i is joint i's frame, base and tool too."""
    names = list(chain.joint_names)
    frames = {name: index for index, name in enumerate(names)}
    frames[chain.base_frame] = -1
    frames[chain.tip_frame] = len(names) - 1
    unknown = sorted(set(spheres) - set(frames))
    if unknown:
        raise CollisionError(f'the sphere file names link {shorten(unknown[0])}; this chain '
                             f'has {", ".join(frames)}')
    link_names = tuple(sorted(spheres, key=lambda name: (frames[name], name)))
    offsets = np.array([chain.tool if name == chain.tip_frame else np.eye(4)
                        for name in link_names]).reshape(-1, 4, 4)
    link_frames = np.array([frames[name] for name in link_names], dtype=np.int64)
    parents = {}
    for index, name in enumerate(link_names):
        frame = link_frames[index]
        parents[name] = next((other for other in reversed(link_names[:index])
                              if link_frames[link_names.index(other)] < frame), None)
    adjacent = {frozenset((name, parent)) for name, parent in parents.items() if parent}
    return _pairs_and_model(chain, link_names, link_frames, [spheres[n] for n in link_names],
                            offsets, adjacent, None, padding, cache, source)


def _assemble(root, chain, spheres, srdf, joint_positions, padding, warn, cache, source,
              shapes=None, progress=None):
    joints = urdf_joints(root)
    placements, by_child = _placements(joints, chain, list(spheres), joint_positions)
    link_names = tuple(sorted(spheres, key=lambda name: (placements[name][0], name)))
    link_frames = np.array([placements[name][0] for name in link_names], dtype=np.int64)
    offsets = np.array([placements[name][1] for name in link_names])
    # Adjacent: joined by a joint, links without geometry between them skipped (MoveIt's
    # rule), since their geometries meet at the joint by construction.
    adjacent = set()
    for name in link_names:
        link = name
        while link in by_child:
            link = by_child[link].parent
            if link in spheres:
                adjacent.add(frozenset((name, link)))
                break
    all_links = {element.get('name') for element in root.findall('link')}
    disabled = None
    if srdf:
        disabled = srdf_disabled_pairs(srdf, all_links, warn or (lambda line: None))
    exact = None
    if shapes and exact_geometry.available():
        exact = exact_geometry.ExactGeometry([shapes[name] for name in link_names])
    return _pairs_and_model(chain, link_names, link_frames, [spheres[n] for n in link_names],
                            offsets, adjacent, disabled, padding, cache, source, exact, progress)


def _pairs_and_model(chain, link_names, link_frames, link_spheres, offsets, adjacent,
                     disabled, padding, cache, source, exact=None, progress=None):
    """
    Build the model with the pairs to check.

    Structure first, then the SRDF's pairs when ``disabled`` is a set, else the sampled
    rules of ``pairs.py``.
    """
    pairs, skipped = [], []
    for a in range(len(link_names)):
        for b in range(a + 1, len(link_names)):
            key = frozenset((link_names[a], link_names[b]))
            if link_frames[a] == link_frames[b]:
                reason = 'on one rigid body'
            elif key in adjacent:
                reason = 'adjacent'
            elif disabled is not None and key in disabled:
                reason = 'disabled by the SRDF'
            else:
                pairs.append((a, b))
                continue
            skipped.append((link_names[a], link_names[b], reason))
    model = CollisionModel(link_names, link_frames, tuple(link_spheres), offsets,
                           np.array(pairs, dtype=np.int64).reshape(-1, 2), tuple(skipped),
                           0.0, source, exact)
    if disabled is None:
        if progress is not None:
            progress.state = 'deciding link pairs on the meshes'
        rules = sampled_rules(chain, model, cache, progress)
        kept = [pair for pair, rule in zip(pairs, rules) if rule is None]
        skipped += [(link_names[a], link_names[b], rule)
                    for (a, b), rule in zip(pairs, rules) if rule is not None]
        model = CollisionModel(link_names, link_frames, tuple(link_spheres), offsets,
                               np.array(kept, dtype=np.int64).reshape(-1, 2), tuple(skipped),
                               0.0, source, exact)
    return model.with_padding(float(padding)) if padding else model


def obstacle(name, kind, position, quaternion, size):
    """
    Return an ``Obstacle`` from a position and a quaternion (x, y, z, w).

    :raises CollisionError: a quaternion that is zero or not finite
    """
    quaternion = np.asarray(quaternion, dtype=float)
    if quaternion.shape != (4,) or not np.all(np.isfinite(quaternion)) or \
            not np.any(quaternion):
        raise CollisionError(f'obstacle {shorten_text(name)} has orientation '
                             f'{shorten(quaternion.tolist())}; it needs a nonzero finite '
                             f'quaternion')
    pose = np.eye(4)
    pose[:3, :3] = quaternion_to_matrix(quaternion / np.linalg.norm(quaternion))
    pose[:3, 3] = position
    return Obstacle(name, kind, pose, np.asarray(size, dtype=float))
