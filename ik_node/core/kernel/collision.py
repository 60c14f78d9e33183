"""
The collision check of the spheres: links against links and against the world.

Each level (link, group, sphere) is tested only where the one above it touches; the
world is boxes, spheres and cylinders. Where two links' spheres touch, their convex
hulls (``hulls``) decide what they can: apart, the links are; meeting, two convex links
collide.

The model and the world arrive packed (``packing``).

Calls ``packing``, ``clouds``, ``frames``, ``hulls`` and ``obstacles``.
"""

from ik_node.core import kernel_cache
from ik_node.core.kernel.clouds import cloud_touches, near_cloud_box
from ik_node.core.kernel.frames import placed_frames
from ik_node.core.kernel.hulls import APART, HULL_SCRATCH, hull_scratch, hulls_meet, MEET
from ik_node.core.kernel.obstacles import (beside_box, inside_box, link_meets_obstacle,
                                           obstacle_gap_squared)
from ik_node.core.kernel.packing import model_views, packed_sizes, world_views
from numba import njit
import numpy as np

kernel_cache.register()


# The checks allocate nothing and run without reference counts (``kernel_cache.UNCOUNTED``,
# see ``kernel/__init__.py``); rows are indexed in place (``points[row, axis]``), not
# taken as views, which would each be counted.


@njit(cache=True, nogil=True, inline='always')
def _place(frames, frame, source, row, out, out_row):
    """Write ``source[row]``, in the carrying ``frame`` (-1: the base), in the base."""
    x, y, z = source[row, 0], source[row, 1], source[row, 2]
    if frame < 0:
        out[out_row, 0], out[out_row, 1], out[out_row, 2] = x, y, z
        return
    for axis in range(3):
        out[out_row, axis] = frames[frame, axis, 0] * x + frames[frame, axis, 1] * y + \
            frames[frame, axis, 2] * z + frames[frame, axis, 3]


@njit(cache=True, nogil=True)
def collision_scratch(collision):
    """Return the working arrays of ``collision_contact`` for a model."""
    return _scratch(len(collision[1]), len(collision[3]), len(collision[7]))


@njit(cache=True, nogil=True, inline='always')
def packed_scratch_sizes(packed):
    """Return the (floats, flags) of ``carved_collision_scratch`` for a packed model."""
    spheres, links, groups = packed_sizes(packed)
    return 3 * (spheres + links + groups) + HULL_SCRATCH, links + groups


@njit(cache=True, nogil=True, inline='always')
def carved_collision_scratch(packed, floats, flags):
    """
    Return ``collision_scratch`` of a packed model carved from given memory, flags cleared.

    For a caller that allocates nothing (``solve_goal``): ``floats`` and ``flags`` as
    long as ``packed_scratch_sizes`` says, or longer.
    """
    spheres, links, groups = packed_sizes(packed)
    count = spheres + links + groups
    for flag in range(links + groups):
        flags[flag] = False
    points = floats[:3 * count].reshape((count, 3))
    return (points[:spheres], points[spheres:spheres + links], flags[:links],
            points[spheres + links:], flags[links:],
            floats[3 * count:3 * count + HULL_SCRATCH].reshape((HULL_SCRATCH // 3, 3)))


@njit(cache=True, nogil=True, inline='always')
def _scratch(spheres, links, groups):
    # Two allocations, not five: a solve allocates this once.
    points = np.empty((spheres + links + groups, 3))
    flags = np.zeros(links + groups, np.bool_)
    return (points[:spheres], points[spheres:spheres + links], flags[:links],
            points[spheres + links:], flags[links:], hull_scratch())


@njit(cache=True, nogil=True, inline='always')
def _place_link_bounds(collision, frames, scratch):
    """Place every link's bounding sphere for a new configuration; no group placed yet."""
    link_frames, bounds, placed_bounds, ready = collision[3], collision[4], scratch[1], scratch[2]
    for link in range(len(link_frames)):
        _place(frames, link_frames[link], bounds, link, placed_bounds, link)
        ready[link] = False


@njit(cache=True, nogil=True, inline='always')
def _ensure_placed(collision, frames, link, scratch):
    """Place a link's group bounds in the base frame, once per configuration."""
    ready, placed_groups, group_ready = scratch[2], scratch[3], scratch[4]
    if ready[link]:
        return
    link_frames, group_start, groups = collision[3], collision[6], collision[7]
    for group in range(group_start[link], group_start[link + 1]):
        _place(frames, link_frames[link], groups, group, placed_groups, group)
        group_ready[group] = False
    ready[link] = True


@njit(cache=True, nogil=True, inline='always')
def _ensure_group_placed(collision, frames, link, group, scratch):
    """Place a group's spheres in the base frame, once per configuration."""
    placed, group_ready = scratch[0], scratch[4]
    if group_ready[group]:
        return
    centers, link_frames, group_spheres = collision[0], collision[3], collision[8]
    for sphere in range(group_spheres[group], group_spheres[group + 1]):
        _place(frames, link_frames[link], centers, sphere, placed, sphere)
    group_ready[group] = True


@njit(cache=True, nogil=True, inline='always')
def _apart(p, i, q, j, reach):
    """Tell whether points ``p[i]`` and ``q[j]`` are at least ``reach`` apart."""
    dx, dy, dz = p[i, 0] - q[j, 0], p[i, 1] - q[j, 1], p[i, 2] - q[j, 2]
    return dx * dx + dy * dy + dz * dz >= reach * reach


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _links_touch(collision, frames, a, b, scratch):
    """
    Tell whether any sphere of link a overlaps any sphere of link b.

    A group of a that misses b's bounding sphere misses all of b; a pair of groups that
    miss each other have no sphere pair that meets; only the rest are compared sphere
    by sphere.
    """
    radii, bounds = collision[1], collision[4]
    group_start, groups, group_spheres = collision[6], collision[7], collision[8]
    placed, placed_bounds, placed_groups = scratch[0], scratch[1], scratch[3]
    _ensure_placed(collision, frames, a, scratch)
    placed_b = False
    for ga in range(group_start[a], group_start[a + 1]):
        if _apart(placed_groups, ga, placed_bounds, b, groups[ga, 3] + bounds[b, 3]):
            continue
        if not placed_b:
            _ensure_placed(collision, frames, b, scratch)
            placed_b = True
        for gb in range(group_start[b], group_start[b + 1]):
            if _apart(placed_groups, ga, placed_groups, gb, groups[ga, 3] + groups[gb, 3]):
                continue
            _ensure_group_placed(collision, frames, a, ga, scratch)
            _ensure_group_placed(collision, frames, b, gb, scratch)
            for i in range(group_spheres[ga], group_spheres[ga + 1]):
                if _apart(placed, i, placed_groups, gb, radii[i] + groups[gb, 3]):
                    continue
                for j in range(group_spheres[gb], group_spheres[gb + 1]):
                    if not _apart(placed, i, placed, j, radii[i] + radii[j]):
                        return True
    return False


@njit(cache=True, nogil=True, inline='always', **kernel_cache.UNCOUNTED)
def _pair_touches(collision, frames, a, b, scratch):
    """Tell whether links a and b may touch: their spheres do, and their hulls are not apart."""
    return _links_touch(collision, frames, a, b, scratch) and \
        hulls_meet(collision, frames, a, b, scratch[5]) != APART


@njit(cache=True, nogil=True, inline='always', **kernel_cache.UNCOUNTED)
def _link_touches_obstacle(collision, world, frames, scratch, link, index):
    """
    Tell whether a moving link's spheres touch obstacle ``index`` where the link may.

    The link's bounding sphere, then its groups, then its spheres; at the first sphere
    that touches, the link's outline decides (``obstacles.beside_box``): beside the box,
    the touch is the spheres' excess and the link is clear of it.
    """
    radii, link_frames, bounds = collision[1], collision[3], collision[4]
    group_start, groups, group_spheres = collision[6], collision[7], collision[8]
    placed, placed_bounds, placed_groups = scratch[0], scratch[1], scratch[3]
    if link_frames[link] < 0 or not link_meets_obstacle(world, index, placed_bounds, link,
                                                        bounds[link, 3]):
        return False
    _ensure_placed(collision, frames, link, scratch)
    for group in range(group_start[link], group_start[link + 1]):
        if obstacle_gap_squared(world, index, placed_groups, group) >= groups[group, 3] ** 2:
            continue
        _ensure_group_placed(collision, frames, link, group, scratch)
        for sphere in range(group_spheres[group], group_spheres[group + 1]):
            if obstacle_gap_squared(world, index, placed, sphere) < radii[sphere] ** 2:
                return not beside_box(collision, world, frames, link, index)
    return False


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def collision_contact(collision, world, frames, scratch, contact):
    """
    Tell whether the robot, with joint frames ``frames``, collides with itself or the world.

    Each link's bounding sphere is placed first; only pairs whose bounding spheres
    overlap go down to groups and spheres (``_links_touch``), so a configuration far
    from any contact costs one distance per pair.

    :param collision: the model's arrays (see above)
    :param world: the world's arrays
    :param frames: (n, 4, 4) joint frames from ``forward_kinematics``
    :param scratch: ``collision_scratch(collision)``
    :param contact: (2,) result on a collision: the two links, or the link and
        -1 - the obstacle's index
    :return: True on a collision
    """
    link_frames, bounds, pairs, placed_bounds = collision[3], collision[4], collision[5], \
        scratch[1]
    links = len(link_frames)
    _place_link_bounds(collision, frames, scratch)
    for pair in range(len(pairs) // 2):
        a, b = pairs[2 * pair], pairs[2 * pair + 1]
        if _apart(placed_bounds, a, placed_bounds, b, bounds[a, 3] + bounds[b, 3]):
            continue
        if _pair_touches(collision, frames, a, b, scratch):
            contact[0], contact[1] = a, b
            return True
    for link in range(links):
        for index in range(len(world[0])):
            if _link_touches_obstacle(collision, world, frames, scratch, link, index):
                contact[0], contact[1] = link, -1 - index
                return True
    if not len(world[4]):
        return False  # no cloud: not even the call, which passes some twenty arrays
    link = _cloud_contact(collision, world, frames, scratch, 0)
    if link >= 0:
        contact[0], contact[1] = link, -1 - len(world[0])
        return True
    return False


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def sure_contact(collision, world, frames, scratch, contact):
    """
    Tell whether a contact ``collision_contact`` found is a collision of the real geometry.

    A link in a box by a point of its outline (``obstacles.inside_box``), or two convex
    links whose hulls meet (``hulls``; the hulls are the links): the exact check would say
    so too, so the answer is refused at once, as the spheres alone refuse one. (Where one
    convex link holds the other whole, python-fcl, which meets triangles, would not; this
    refuses that too.) Other contacts of two links, with other primitives or with the
    cloud stay the exact check's.
    """
    if contact[1] >= 0:
        convex = collision[13]
        return convex[contact[0]] != 0 and convex[contact[1]] != 0 and \
            hulls_meet(collision, frames, contact[0], contact[1], scratch[5]) == MEET
    index = -1 - contact[1]
    return 0 <= index < len(world[0]) and inside_box(collision, world, frames, contact[0], index)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _cloud_contact(collision, world, frames, scratch, first):
    """
    Return the first moving link from ``first`` on with a cloud point within a sphere, or -1.

    One call scans every link: a call per link would pass (and count references to)
    some twenty arrays each time, which cost more than the check of a world without a
    cloud.
    """
    centres, starts, header = world[4], world[5], world[6]
    if not len(centres):
        return -1
    radii, link_frames, bounds = collision[1], collision[3], collision[4]
    group_start, groups, group_spheres = collision[6], collision[7], collision[8]
    placed, placed_bounds, placed_groups = scratch[0], scratch[1], scratch[3]
    for link in range(first, len(link_frames)):
        if link_frames[link] < 0 or \
                not near_cloud_box(header, placed_bounds, link, bounds[link, 3]):
            continue
        _ensure_placed(collision, frames, link, scratch)
        for group in range(group_start[link], group_start[link + 1]):
            if not cloud_touches(centres, starts, header, placed_groups, group,
                                 groups[group, 3]):
                continue
            _ensure_group_placed(collision, frames, link, group, scratch)
            for sphere in range(group_spheres[group], group_spheres[group + 1]):
                if cloud_touches(centres, starts, header, placed, sphere, radii[sphere]):
                    return link
    return -1


@njit(cache=True, nogil=True)
def pair_contacts(chain, packed, positions, touching):
    """Set ``touching[row, p]`` where pair p's spheres touch at row ``row`` of ``positions``."""
    collision = model_views(packed)
    origins, axes, prismatic, tool = chain
    dof = positions.shape[1]
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    scratch = collision_scratch(collision)
    pairs = collision[5]
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames, tip, local)
        _place_link_bounds(collision, frames, scratch)
        for pair in range(len(pairs) // 2):
            touching[row, pair] = _links_touch(collision, frames, pairs[2 * pair],
                                               pairs[2 * pair + 1], scratch)


@njit(cache=True, nogil=True)
def pair_hulls(chain, packed, positions, verdicts):
    """Write ``hulls.hulls_meet`` of every pair at every row of ``positions`` (count, P)."""
    collision = model_views(packed)
    origins, axes, prismatic, tool = chain
    dof = positions.shape[1]
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    simplex, pairs = hull_scratch(), collision[5]
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames, tip, local)
        for pair in range(len(pairs) // 2):
            verdicts[row, pair] = hulls_meet(collision, frames, pairs[2 * pair],
                                             pairs[2 * pair + 1], simplex)


@njit(cache=True, nogil=True)
def sphere_contacts(chain, packed, packed_world, q, frames, pairs_touching, obstacles_touching):
    """
    Write where the spheres touch at q: which checked pairs, which links and obstacles.

    What the exact check of an answer needs to look at and no more: spheres hold their
    link, so where they are apart the link is too, and so do hulls (``hulls``).

    :param frames: (dof, 4, 4) result: q's joint frames (``placed_frames``)
    :param pairs_touching: (P,) result, True where pair p's spheres touch and their
        hulls are not apart
    :param obstacles_touching: (L, O + 1) result, True where link l's spheres touch
        obstacle o; column O: the world's point cloud
    """
    collision, world = model_views(packed), world_views(packed_world)
    origins, axes, prismatic, tool = chain
    tip, local = np.empty((4, 4)), np.empty((4, 4))
    scratch = collision_scratch(collision)
    link_frames, pairs = collision[3], collision[5]
    placed_frames(origins, axes, prismatic, tool, q, frames, tip, local)
    _place_link_bounds(collision, frames, scratch)
    for pair in range(len(pairs) // 2):
        pairs_touching[pair] = _pair_touches(collision, frames, pairs[2 * pair],
                                             pairs[2 * pair + 1], scratch)
    for link in range(len(link_frames)):
        for index in range(len(world[0])):
            obstacles_touching[link, index] = _link_touches_obstacle(
                collision, world, frames, scratch, link, index)
    for link in range(len(link_frames)):
        obstacles_touching[link, len(world[0])] = False
    link = _cloud_contact(collision, world, frames, scratch, 0)
    while link >= 0:
        obstacles_touching[link, len(world[0])] = True
        link = _cloud_contact(collision, world, frames, scratch, link + 1)


@njit(cache=True, nogil=True)
def configuration_contacts(chain, packed, packed_world, positions, contacts):
    """
    Check every row of ``positions``; write (link, link or -1 - obstacle, 1) or (0, 0, 0).

    :param contacts: (count, 3) result; column 2 is 1 where the row collides
    """
    collision, world = model_views(packed), world_views(packed_world)
    origins, axes, prismatic, tool = chain
    dof = positions.shape[1]
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    scratch = collision_scratch(collision)
    contact = np.zeros(2, dtype=np.int64)
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames, tip, local)
        hit = collision_contact(collision, world, frames, scratch, contact)
        contacts[row, 0] = contact[0] if hit else 0
        contacts[row, 1] = contact[1] if hit else 0
        contacts[row, 2] = 1 if hit else 0


@njit(cache=True, nogil=True)
def placed_spheres(chain, packed, q, out):
    """Write every sphere of the model at configuration q: (S, 4) centre and radius."""
    collision = model_views(packed)
    origins, axes, prismatic, tool = chain
    dof = len(q)
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    placed_frames(origins, axes, prismatic, tool, q, frames, tip, local)
    centers, radii, start, link_frames = collision[0], collision[1], collision[2], collision[3]
    for link in range(len(link_frames)):
        for sphere in range(start[link], start[link + 1]):
            _place(frames, link_frames[link], centers, sphere, out, sphere)
            out[sphere, 3] = radii[sphere]
