"""
The packed collision model and world, and their views.

Packed, a model is three arrays and a world four, so that a call's dispatch unboxes a
few arrays rather than some twenty: spheres (S + V, 4) (each sphere's centre in its
carrying frame and radius, then the outlines' V points: x, y, z, padding), boxes
(L + G + C, 4) (the links' bounding spheres, the groups', then the outline clusters'),
and one int64 index [L, G, P, first sphere of each link (L + 1), carrying frame of each
link (L), the pairs (2 P), first group of each link (L + 1), first sphere of each group
(G + 1), C, first cluster of each link (L + 1), first row of each cluster (C + 1), 1 for
each link that is one convex shape (L)]. The outlines are points whose convex hull
holds a link's real geometry (``exact.outline_arrays``). A world is (O, 5, 4): rows 0-2
the obstacle's rotation and centre, row 3 (kind, half sizes), row 4 (bounding radius, 0,
0, 0), then the cloud's arrays (``clouds``). ``ik_node/core/collision.py`` packs them.

``model_views`` (or ``inlined_model_views``, compiled into its caller) unpacks a model
into (centres (S, 3) in their carrying frame, radii (S,), each link's first sphere
(L + 1,), each link's carrying frame (L,) (a joint index, or -1: the base), each link's
bounding sphere (L, 4) in that frame, link pairs (2 P,), each
link's first group (L + 1,), the groups' bounding spheres (G, 4), each group's first
sphere (G + 1,), then the outlines and the convex links as its docstring says): links,
then groups of a few neighbouring spheres, then spheres, each level tested only where
the one above it touches. ``world_views`` unpacks a world into (kinds (O,): 0 box,
1 sphere, 2 cylinder; frames (O, 3, 4): rotation and centre; half sizes (O, 3): box half
extents, sphere radius, cylinder radius and half height; bounding radii (O,), then the
cloud's).

Calls nothing in ik_node but ``kernel_cache``.
"""

from ik_node.core import kernel_cache
from numba import njit

kernel_cache.register()

#: The index's first entries: L, G, P.
_INDEX_HEADER = 3


@njit(cache=True, nogil=True)
def model_views(collision):
    """
    Return the unpacked model: (centres, radii, link starts, frames, bounds, pairs, ...).

    Then the outlines: rows of ``spheres`` (x, y, z, padding), the clusters' bounding
    spheres, each link's first cluster, each cluster's first row (``obstacles.beside_box``);
    then 1 for each convex link (``sure_contact``).
    """
    return inlined_model_views(collision)


@njit(cache=True, nogil=True, inline='always')
def packed_sizes(collision):
    """Return a packed model's (spheres, links, groups), read from its index."""
    index = collision[2]
    links = index[0]
    return index[_INDEX_HEADER + links], links, index[1]


@njit(cache=True, nogil=True, inline='always')
def inlined_model_views(collision):
    """
    ``model_views``, compiled into its caller.

    In a caller without reference counts (``solve``'s search) the views cost none: from
    ``model_views`` each came counted, and a single solve spent about 1 us of its 3 in the
    kernel on the atomic counts of these and the world's views (perf).
    """
    spheres, boxes, index = collision
    links, groups, pairs = index[0], index[1], index[2]
    offset = _INDEX_HEADER
    start = index[offset:offset + links + 1]
    offset += links + 1
    link_frames = index[offset:offset + links]
    offset += links
    pair_links = index[offset:offset + 2 * pairs]
    offset += 2 * pairs
    group_start = index[offset:offset + links + 1]
    offset += links + 1
    group_spheres = index[offset:offset + groups + 1]
    offset += groups + 1
    clusters = index[offset]
    cluster_start = index[offset + 1:offset + links + 2]
    cluster_points = index[offset + links + 2:offset + links + clusters + 3]
    count = start[links]
    return (spheres[:count, :3], spheres[:count, 3], start, link_frames, boxes[:links],
            pair_links, group_start, boxes[links:links + groups], group_spheres, spheres,
            boxes[links + groups:], cluster_start, cluster_points, index[len(index) - links:])


@njit(cache=True, nogil=True)
def world_views(world):
    """
    Return the unpacked world: its obstacles' arrays, then its cloud's.

    (kinds, frames (O, 3, 4), half sizes, bounding radii, cloud centres, cloud cell
    starts, cloud header): see ``clouds`` for the cloud's.
    """
    return inlined_world_views(world)


@njit(cache=True, nogil=True, inline='always')
def inlined_world_views(world):
    """``world_views``, compiled into its caller (``inlined_model_views`` says why)."""
    primitives, centres, starts, header = world
    return (primitives[:, 3, 0], primitives[:, :3, :], primitives[:, 3, 1:],
            primitives[:, 4, 0], centres, starts, header)
