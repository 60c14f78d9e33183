"""
Base placement: where to stand the robot so that it reaches every target, verified.

The reachability map answers "what does the arm reach from here"; placement asks the
inverse. A place is (x, y, yaw) and a height z: the base frame is the world moved by
(x, y, z) and turned by yaw about z. Candidates on a grid over the region are ranked by
the map inverted (Reuleaux's way): a target votes for a place when, seen from that
place's base frame, its position falls in a voxel where the map reached an orientation
near the target's. The best candidates are then verified by the real solver, every
target solved from each with collision checking on (the world's obstacles moved into
that base frame; a place whose base stands in an obstacle is skipped), going down the
ranking until no lower-ranked place can beat the best verified one by the map's count.
The map is built once per robot and map settings, and cached with the fits.
"""

from dataclasses import dataclass, replace
import hashlib
import os
from pathlib import Path
import time

from ik_node.core.collision import World
from ik_node.core.errors import MapError
from ik_node.core.reach import chain_reach, map_solver, plan_map, solve_chunk
from ik_node.core.rotations import matrix_to_quaternion, quaternion_to_matrix
import numpy as np

__all__ = ['place_base', 'Placement', 'PlaceResult', 'reach_table']

#: The map placement ranks with: coarse, since every candidate it ranks high is verified.
MAP_RESOLUTION = 0.1
MAP_ORIENTATIONS = 50
MAP_RESTARTS = 2
#: A target votes for a place when any of this many map orientations nearest its own was
#: reached in its voxel: the map's orientations are some 30 degrees apart.
_NEAREST = 3
#: Most candidate places (x, y, yaw, height); a larger region or a finer grid is refused.
MAX_CANDIDATES = 2_000_000
#: Verified places at least, and at most.
MIN_VERIFIED, MAX_VERIFIED = 3, 120
#: The best verified places refined between the grid's (``_refine``).
_REFINED = 8
#: Restarts of a target while places are screened; restarts, not the clock, bound the
#: work (as a map's), so that a busy machine ranks the places the same.
_SCREEN_RESTARTS = 5
#: Places whose map vote falls this share of the targets below the best verified share
#: are not verified (the map's count is a guide, not a bound).
_VOTE_SLACK = 0.15


@dataclass(frozen=True)
class Placement:
    """One verified place: where, how many targets it reached, how comfortably."""

    x: float
    y: float
    yaw: float
    z: float
    reached: int
    share: float
    score: float
    votes: int


@dataclass(frozen=True)
class PlaceResult:
    """
    The verified places, best first, and the best one's answers.

    :param places: ``Placement`` values, best first (share, then score)
    :param converged: (T,) bool: the best place's answer met each target
    :param answers: (T, dof) the best place's joint positions per target
    :param heat: (X, Y) the best map vote share per (x, y) over yaws and heights
    :param grid: (xs, ys) the candidates' coordinates [m]
    :param seconds: (map, ranking, verification) wall time [s]
    :param map_cached: whether the map came from the cache
    """

    places: tuple
    converged: np.ndarray
    answers: np.ndarray
    heat: np.ndarray
    grid: tuple
    seconds: tuple
    map_cached: bool


def reach_table(solver, cache_dir=None, resolution=MAP_RESOLUTION,
                orientations=MAP_ORIENTATIONS, chunks=None):
    """
    Return the robot's map as (plan, (X, Y, Z, N) bool reached), built once and cached.

    The map is solved without obstacles (they move with every place): the arm's own
    reach and self-collisions only.

    :param chunks: a function (map solver, plan) -> an iterable of (chunk index, reached)
        that solves the map's chunks elsewhere (this machine's threads, a Dask cluster:
        the same answers, ``reach.solve_chunk``'s); None: here, one after another
    :return: (plan, reached, True when read from cache)
    """
    unworldly = type(solver)(solver.chain, solver.settings, solver.collision, None)
    plan = plan_map(solver.chain, resolution, orientations)
    digest = hashlib.sha256(repr((resolution, orientations, MAP_RESTARTS)).encode())
    arrays = [*solver.chain.kernel_arrays, solver.chain.lower, solver.chain.upper,
              *(solver.collision.kernel_arrays if solver.collision is not None else ())]
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
    key = digest.hexdigest()[:20]
    folder = Path(cache_dir or os.environ.get('IK_NODE_CACHE') or
                  Path.home() / '.cache' / 'ik_node') / 'place_maps'
    path = folder / f'{key}.npy'
    if path.exists():
        try:
            return plan, np.load(path), True
        except (OSError, ValueError):
            pass
    mapper = map_solver(unworldly, MAP_RESTARTS)
    dense = np.zeros((*plan.shape, len(plan.orientations)), dtype=bool)
    solved = chunks(mapper, plan) if chunks is not None else \
        ((index, solve_chunk(mapper, plan, index)) for index in range(plan.chunk_count))
    for index, reached in solved:
        reached = np.asarray(reached).reshape(-1, len(plan.orientations))
        ix, iy, iz = plan.voxel_indices(*plan.chunk_range(index)).T
        dense[ix, iy, iz] = reached
    try:
        folder.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(f'.{os.getpid()}.tmp.npy')
        np.save(temporary, dense)
        os.replace(temporary, path)
    except OSError:
        pass  # a read-only home: the map is built again next time
    return plan, dense, False


def place_base(solver, targets, region=None, resolution=0.05, yaw_steps=36, height=(0.0, 0.0),
               cache_dir=None, time_limit=60.0, chunks=None):
    """
    Find where to stand the robot so that it reaches the most targets; verify it.

    :param solver: the ``Solver`` of the robot; its world's obstacles are in the world
        frame (the floor's), and move with each place
    :param targets: (T, 7) tool poses x, y, z, qx, qy, qz, qw in the world frame
    :param region: (xmin, xmax, ymin, ymax) of base places [m]; None: around the targets,
        as far as the arm reaches
    :param resolution: spacing of candidate places [m]
    :param yaw_steps: yaws tried, evenly over a turn
    :param height: (zmin, zmax) of the base [m] (a lift or a torso); one height when equal
    :param time_limit: seconds of verification at most, after the map and the ranking
    :param chunks: where the map's chunks are solved when it is built (``reach_table``)
    :return: ``PlaceResult``
    :raises MapError: no targets, a target not finite or a zero quaternion, a region of
        no area, a resolution or yaw count out of range, too many candidates
    """
    poses = np.asarray(targets, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 7 or len(poses) == 0:
        raise MapError(f'targets must be rows of x, y, z, qx, qy, qz, qw; got shape '
                       f'{poses.shape}')
    if not np.all(np.isfinite(poses)):
        row = int(np.flatnonzero(~np.all(np.isfinite(poses), axis=1))[0])
        raise MapError(f'target {row} is not finite: {poses[row].tolist()}')
    norms = np.linalg.norm(poses[:, 3:], axis=1)
    if np.any(norms == 0.0):
        raise MapError(f'target {int(np.flatnonzero(norms == 0.0)[0])} has a zero quaternion')
    if not (0.005 <= resolution <= 1.0) or not (1 <= int(yaw_steps) <= 720):
        raise MapError(f'resolution must be within 0.005 .. 1 m and yaw steps within 1 .. 720, '
                       f'got {resolution!r} and {yaw_steps!r}')
    centre, reach = chain_reach(solver.chain)
    if region is None:
        low, high = poses[:, :2].min(axis=0) - reach, poses[:, :2].max(axis=0) + reach
        region = (low[0], high[0], low[1], high[1])
    x0, x1, y0, y1 = map(float, region)
    if not (x1 > x0 and y1 > y0):
        raise MapError(f'the region {region} has no area: give XMIN < XMAX and YMIN < YMAX')
    # Places on round coordinates: multiples of the resolution within the region.
    xs = np.arange(np.ceil(x0 / resolution - 1e-9), np.floor(x1 / resolution + 1e-9) + 1) * \
        resolution
    ys = np.arange(np.ceil(y0 / resolution - 1e-9), np.floor(y1 / resolution + 1e-9) + 1) * \
        resolution
    if not len(xs) or not len(ys):
        xs, ys = np.array([0.5 * (x0 + x1)]), np.array([0.5 * (y0 + y1)])
    zmin, zmax = map(float, height)
    zs = np.arange(zmin, zmax + 1e-9, resolution) if zmax > zmin else np.array([zmin])
    count = len(xs) * len(ys) * int(yaw_steps) * len(zs)
    if count > MAX_CANDIDATES:
        raise MapError(f'{count:,} candidate places (region, resolution, yaw steps, heights); '
                       f'the limit is {MAX_CANDIDATES:,}: choose a smaller region or a '
                       f'coarser --resolution or fewer --yaw-steps')
    began = time.perf_counter()
    plan, reached, cached = reach_table(solver, cache_dir, chunks=chunks)
    mapped = time.perf_counter()
    rotations = quaternion_to_matrix(poses[:, 3:] / norms[:, None])
    yaws = np.arange(int(yaw_steps)) * 2.0 * np.pi / int(yaw_steps)
    votes = _votes(plan, reached, poses[:, :3], rotations, xs, ys, yaws, zs)
    ranked = time.perf_counter()
    heat = votes.max(axis=(2, 3)) / len(poses)
    # Candidates are screened with few restarts (a target a place cannot reach would spend
    # the solver's full budget at every place); the best is solved again with the
    # solver's own settings, and that is the answer.
    screen = map_solver(solver, _SCREEN_RESTARTS)
    deadline = ranked + time_limit
    places, _ = _verify(screen, poses, rotations, votes, xs, ys, yaws, zs, deadline)
    if places and places[0].share < 1.0:
        # Between the grid's places: the best few, refined by halving steps.
        for start in list(places[:_REFINED]):
            if time.perf_counter() > deadline:
                break
            found, _ = _refine(screen, poses, rotations, start, resolution,
                               2.0 * np.pi / int(yaw_steps), zmax > zmin)
            places.append(found)
            places.sort(key=lambda p: (-p.share, -p.score))
    best = None
    if places:
        top = places[0]
        final, best = _solve_from(solver, poses, rotations, (top.x, top.y, top.yaw, top.z),
                                  top.votes)
        places[0] = final
        places.sort(key=lambda p: (-p.share, -p.score))
        if places[0] is not final:  # a screened share the full solve did not keep
            places.remove(final)
            places.insert(0, final)
    verified = time.perf_counter()
    converged, answers = best if best is not None else (
        np.zeros(len(poses), dtype=bool), np.zeros((len(poses), solver.chain.dof)))
    return PlaceResult(tuple(places), converged, answers, heat, (xs, ys),
                       (mapped - began, ranked - mapped, verified - ranked), cached)


def _turn(yaw):
    cos, sin = np.cos(yaw), np.sin(yaw)
    return np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])


def _votes(plan, reached, positions, rotations, xs, ys, yaws, zs):
    """Return (X, Y, yaws, heights) counts of targets the map says each place reaches."""
    orientations = quaternion_to_matrix(plan.orientations)
    votes = np.zeros((len(xs), len(ys), len(yaws), len(zs)), dtype=np.int32)
    gx, gy = np.meshgrid(xs, ys, indexing='ij')
    shape = np.array(plan.shape)
    for k, yaw in enumerate(yaws):
        back = _turn(-yaw)
        # The targets' orientations in this yaw's base frame: the nearest map ones.
        local = np.einsum('ij,tjk->tik', back, rotations)
        closeness = np.abs(np.einsum('tij,nij->tn', local, orientations))
        nearest = np.argsort(-closeness, axis=1)[:, :_NEAREST]
        turned = positions @ back.T
        offsets = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1) @ back.T
        for h, z in enumerate(zs):
            local_points = turned[None, :, :] - offsets[:, None, :] - [0.0, 0.0, z]
            cells = np.floor((local_points - plan.origin) / plan.resolution).astype(np.int64)
            inside = np.all((cells >= 0) & (cells < shape), axis=2)
            cells = np.where(inside[..., None], cells, 0)
            hit = np.zeros(inside.shape, dtype=bool)
            for column in range(nearest.shape[1]):
                hit |= reached[cells[..., 0], cells[..., 1], cells[..., 2],
                               nearest[None, :, column]]
            votes[:, :, k, h] = (hit & inside).sum(axis=1).reshape(gx.shape)
    return votes


def _verify(solver, poses, rotations, votes, xs, ys, yaws, zs, deadline):
    """
    Solve every target from the best-voted places, down the ranking; return them.

    First the best-voted (x, y) of each yaw and height: a coarse map gives many places
    the same count, and a yaw it cannot tell apart (a first joint's limits behind the
    robot are a thin wedge of voxels) can decide most of the answers. Then the rest in
    the order of their counts.
    """
    flat_votes = votes.reshape(-1, votes.shape[2] * votes.shape[3])
    per_turn = np.argmax(flat_votes, axis=0)  # the best (x, y) of each yaw and height
    firsts = np.ravel_multi_index(
        (*np.unravel_index(per_turn, votes.shape[:2]),
         *np.unravel_index(np.arange(flat_votes.shape[1]), votes.shape[2:])), votes.shape)
    firsts = firsts[np.argsort(-votes.ravel()[firsts], kind='stable')]
    rest = np.argsort(-votes.ravel(), kind='stable')
    order = np.concatenate([firsts, rest[~np.isin(rest, firsts)]])
    places, best, best_key = [], None, None
    total = len(poses)
    for flat in order:
        late = len(places) >= MIN_VERIFIED and time.perf_counter() > deadline
        if len(places) >= MAX_VERIFIED or late:
            break
        vote = int(votes.ravel()[flat])
        if len(places) >= len(firsts) and len(places) >= MIN_VERIFIED and \
                vote / total < places[0].share - _VOTE_SLACK:
            break
        i, j, k, h = np.unravel_index(flat, votes.shape)
        solved = _solve_from(solver, poses, rotations,
                             (float(xs[i]), float(ys[j]), float(yaws[k]), float(zs[h])), vote)
        if solved is None:
            continue  # the base stands in an obstacle
        item, answers = solved
        places.append(item)
        places.sort(key=lambda p: (-p.share, -p.score))
        if best_key is None or (item.share, item.score) > best_key:
            best, best_key = answers, (item.share, item.score)
        if item.share == 1.0 and len(places) >= MIN_VERIFIED:
            break  # no place reaches more
    return places, best


def _refine(solver, poses, rotations, start, step, yaw_step, lift):
    """Return the best place near ``start`` by steps halved four times, and its answers."""
    best, answers = start, None
    for _ in range(4):
        step, yaw_step = 0.5 * step, 0.5 * yaw_step
        moves = [(a * step, b * step, 0, 0) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]
        moves += [(0, 0, yaw_step, 0), (0, 0, -yaw_step, 0)]
        moves += [(0, 0, 0, step), (0, 0, 0, -step)] if lift else []
        for dx, dy, dyaw, dz in moves:
            place = (best.x + dx, best.y + dy, best.yaw + dyaw, best.z + dz)
            tried = _solve_from(solver, poses, rotations, place, best.votes)
            if tried is not None and (tried[0].share, tried[0].score) > (best.share, best.score):
                best, answers = tried
    if answers is None:
        tried = _solve_from(solver, poses, rotations, (best.x, best.y, best.yaw, best.z),
                            best.votes)
        answers = tried[1]
    return best, answers


def _solve_from(solver, poses, rotations, place, votes):
    """Return (``Placement``, (converged, answers)) of every target from one place, or None."""
    placed = _placed_solver(solver, place)
    if placed is None:
        return None  # the base stands in an obstacle
    chain = solver.chain
    middle = 0.5 * (chain.lower + chain.upper)
    half = np.where(chain.limited, 0.5 * (chain.upper - chain.lower), np.inf)
    back = _turn(-place[2])
    local = (poses[:, :3] - [place[0], place[1], place[3]]) @ back.T
    quaternions = matrix_to_quaternion(np.einsum('ij,tjk->tik', back, rotations))
    result = placed.solve_batch(local, quaternions)
    converged = np.asarray(result.converged, dtype=bool)
    answers = np.asarray(result.positions)
    # How comfortably: each answer's nearest joint limit, as a share of half its range.
    comfort = 1.0 - np.abs(answers[converged] - middle) / half
    score = float(np.mean(np.min(comfort, axis=1))) if converged.any() else 0.0
    return (Placement(place[0], place[1], float(np.mod(place[2], 2.0 * np.pi)), place[3],
                      int(converged.sum()), float(converged.mean()), score, votes),
            (converged, answers))


def _placed_solver(solver, place):
    """Return the solver with the world moved into the place's base frame, or None."""
    world = solver.world
    if world is None or not world.obstacles:
        return solver
    x, y, yaw, z = place
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = _turn(yaw), [x, y, z]
    inverse = np.linalg.inv(pose)
    moved = [replace(item, pose=inverse @ item.pose) for item in world.obstacles]
    if _base_inside(solver, moved):
        return None
    return type(solver)(solver.chain, solver.settings, solver.collision, World(moved))


def _base_inside(solver, obstacles):
    """Tell whether a sphere of the links no joint moves meets a box obstacle."""
    model = solver.collision
    if model is None:
        return False
    spheres = solver.placed_spheres(solver.chain.middle_configuration())
    fixed = np.repeat(model.link_frames < 0, np.diff(model.sphere_start))
    for centre_radius in spheres[fixed]:
        for item in obstacles:
            if item.kind != 'box':
                continue
            local = (centre_radius[:3] - item.pose[:3, 3]) @ item.pose[:3, :3]
            gap = np.linalg.norm(np.maximum(np.abs(local) - 0.5 * np.asarray(item.size), 0.0))
            if gap < centre_radius[3]:
                return True
    return False
