"""The collision model: sphere fits, pairs, the world, and answers free of collision."""

import dataclasses
import math
import os

from conftest import EXAMPLES, PANDA_URDF, ROBOTS, UR5_URDF
from ik_node.core import (chain_from_urdf_file, forward_kinematics, joint_frames, kernel,
                          matrix_to_quaternion, planar_chain, Solver)
from ik_node.core.collision import (CollisionError, model_from_spheres, model_from_urdf,
                                    obstacle, read_sphere_file, srdf_disabled_pairs, World)
from ik_node.core.path import solve_path
from ik_node.core.spheres import fit_cached, fit_spheres, MOST_SPHERES
from ik_node.obstacles import apply_markers, read_obstacle_file
from ik_node.params import build_config, ParameterError, read_parameter_file, resolve_path
import numpy as np
import pytest
import trimesh

MESHES = sorted((ROBOTS / 'meshes').glob('*/*.stl'))


def _panda_config(**values):
    return build_config({**read_parameter_file(EXAMPLES / 'panda.yaml'), **values},
                        base_dir=EXAMPLES)


# --- the fit ------------------------------------------------------------------------------

def _assert_covered_closely(mesh, spheres):
    """Every vertex and 2 mm samples of the surface inside a sphere; none 3 cm beyond."""
    samples, _ = trimesh.sample.sample_surface(mesh, int(mesh.area / 0.002 ** 2), seed=7)
    points = np.vstack([mesh.vertices, samples])
    outside = np.min(np.linalg.norm(points[:, None] - spheres[None, :, :3], axis=-1)
                     - spheres[None, :, 3], axis=1)
    assert outside.max() <= 0.0, f'{np.sum(outside > 0)} points outside every sphere'
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    assert np.all(spheres[:, :3] - spheres[:, 3:] >= low - 0.03)
    assert np.all(spheres[:, :3] + spheres[:, 3:] <= high + 0.03)


@pytest.mark.parametrize('mesh_path', MESHES, ids=lambda path: f'{path.parent.name}/{path.stem}')
def test_spheres_cover_every_vertex_and_the_surface_sampled_at_2_mm(mesh_path):
    # Read as the node reads it, so the fit checked is the one the node uses (shipped).
    mesh = trimesh.load(mesh_path, process=False)
    spheres = fit_cached(mesh.vertices, mesh.faces)
    assert 1 <= len(spheres) <= 96
    _assert_covered_closely(mesh, spheres)


def _radial_reach(spheres, radius):
    """Return how far each sphere reaches beyond a z-axis cylinder of ``radius``."""
    return np.hypot(spheres[:, 0], spheres[:, 1]) + spheres[:, 3] - radius


def test_a_link_exported_as_overlapping_shells_is_fitted_as_closely_as_one_shell():
    # CAD exports often cut a link into closed bodies that overlap (a UR3's upper arm: 89
    # of them); the faces where two overlap lie inside the link. Here a tube of 4.5 cm
    # radius, as one shell and as nine overlapping ones (2,304 triangles). Before, the
    # inside test of a simplified copy and the depth below the inner faces left the
    # shells' spheres 6 mm farther out (17.8 against 11.4 mm at the median).
    one = trimesh.creation.cylinder(radius=0.045, height=0.30, sections=64)
    shells = trimesh.util.concatenate([
        trimesh.creation.cylinder(radius=0.045, height=0.06, sections=64,
                                  transform=trimesh.transformations.translation_matrix([0, 0, z]))
        for z in np.linspace(-0.12, 0.12, 9)])
    single = fit_spheres(one.vertices, one.faces)
    overlapping = fit_spheres(shells.vertices, shells.faces)
    _assert_covered_closely(shells, overlapping)
    assert np.median(_radial_reach(overlapping, 0.045)) <= \
        np.median(_radial_reach(single, 0.045)) + 0.002


@pytest.mark.parametrize('hole, sealed', [(0.003, True), (0.012, False)])
def test_a_hole_of_a_few_millimetres_is_sealed_and_a_wide_one_is_not(hole, sealed):
    # A ball of 5 cm without the faces whose centres lie within ``hole`` of the top: an
    # 8 mm hole (3 cells of the samples' 2.5 mm) is sealed, a 24 mm one lets the outside in.
    from ik_node.core.kernel import fitting
    from ik_node.core.spheres import FIT_EDGE
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    centres = ball.triangles_center
    kept = (np.hypot(centres[:, 0], centres[:, 1]) > hole) | (centres[:, 2] < 0)
    holed = trimesh.Trimesh(ball.vertices, ball.faces[kept], process=False)
    assert 0 < np.sum(~kept) and not holed.is_watertight
    points = fitting.voxel_samples(np.ascontiguousarray(holed.triangles), FIT_EDGE,
                                   holed.vertices.min(axis=0),
                                   (np.floor(holed.extents / FIT_EDGE) + 1).astype(np.int64))
    queries = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.03], [0.0, 0.0, 0.07], [0.06, 0.0, 0.0]])
    inside, facing = fitting.enclosed(queries, points, FIT_EDGE)
    assert inside.tolist() == [sealed, sealed, False, False]
    assert facing.all()  # one shell: every sample faces the outside


def test_a_box_is_covered_by_few_spheres_that_stay_close():
    box = trimesh.creation.box(extents=[0.2, 0.1, 0.05])
    spheres = fit_spheres(box.vertices, box.faces)
    assert 2 <= len(spheres) <= MOST_SPHERES
    # Every corner is inside; no sphere reaches 2.5 cm beyond the box.
    corners = np.array(box.vertices)
    assert np.all(np.min(np.linalg.norm(corners[:, None] - spheres[None, :, :3], axis=-1)
                         - spheres[None, :, 3], axis=1) <= 0.0)
    reach = np.abs(spheres[:, :3]) + spheres[:, 3:]
    assert np.all(reach <= np.array([0.1, 0.05, 0.025]) + 0.025)


def test_the_shipped_robots_fits_come_with_the_package(tmp_path, monkeypatch):
    # With an empty cache, nothing is fitted: every fit is found among the shipped ones.
    monkeypatch.setenv('IK_NODE_CACHE', str(tmp_path))
    for name in ('panda.yaml', 'panda_shelf.yaml', 'ur5.yaml', 'ur5_table.yaml'):
        build_config(read_parameter_file(EXAMPLES / name), base_dir=EXAMPLES)
    stale = list((tmp_path / 'spheres').glob('*.npy'))
    assert not stale, f'{len(stale)} shipped fits are stale: run bash dev.sh fits'


def test_fits_are_cached_by_content(tmp_path):
    box = trimesh.creation.box(extents=[0.02, 0.02, 0.02])  # small: the fit is not the point
    first = fit_cached(box.vertices, box.faces, tmp_path)
    assert len(list((tmp_path / 'spheres').glob('*.npy'))) == 1
    np.testing.assert_array_equal(fit_cached(box.vertices, box.faces, tmp_path), first)
    assert len(list((tmp_path / 'spheres').glob('*.npy'))) == 1
    fit_cached(box.vertices * 1.5, box.faces, tmp_path)
    assert len(list((tmp_path / 'spheres').glob('*.npy'))) == 2


# --- the model ----------------------------------------------------------------------------

def test_the_panda_model_holds_every_link_with_geometry_and_names_its_pairs():
    config = _panda_config()
    model = config.collision
    assert set(model.link_names) == {f'panda_link{i}' for i in range(8)} | {
        'panda_hand', 'panda_leftfinger', 'panda_rightfinger'}
    skipped = {frozenset(pair[:2]): pair[2] for pair in model.skipped}
    assert skipped[frozenset(('panda_link1', 'panda_link2'))] == 'adjacent'
    assert skipped[frozenset(('panda_hand', 'panda_link7'))] == 'on one rigid body'
    assert skipped[frozenset(('panda_hand', 'panda_link6'))] == 'disabled by the SRDF'
    assert skipped[frozenset(('panda_link0', 'panda_link2'))] == 'disabled by the SRDF'
    assert skipped[frozenset(('panda_hand', 'panda_leftfinger'))] == 'on one rigid body'
    checked = {frozenset((model.link_names[a], model.link_names[b])) for a, b in model.pairs}
    assert frozenset(('panda_link1', 'panda_hand')) in checked
    assert not checked & set(skipped)
    assert 'link pairs checked' in model.describe_pairs()
    assert config.collision_check == 'self'


def _reference_contacts(config, positions):
    """
    Check configurations by brute force in numpy: every sphere pair, every obstacle.

    A pair whose spheres touch counts unless the kernel's GJK finds their hulls apart
    (``kernel.pair_hulls``; test_hulls.py holds it to FCL's distances).
    """
    model, world = config.collision, config.solver.world
    frames, _ = joint_frames(config.chain, positions)
    hulls = np.empty((len(positions), len(model.pairs)), dtype=np.int64)
    kernel.pair_hulls(config.chain.kernel_arrays, model.kernel_arrays, positions, hulls)
    results = []
    for q_frames, verdicts in zip(frames, hulls):
        placed = []
        for link, spheres in enumerate(model.link_spheres):
            frame = model.link_frames[link]
            carrier = np.eye(4) if frame < 0 else q_frames[frame]
            pose = carrier @ model.link_offsets[link]
            placed.append((spheres[:, :3] @ pose[:3, :3].T + pose[:3, 3],
                           spheres[:, 3] + model.padding))
        hit = False
        for (a, b), verdict in zip(model.pairs, verdicts):
            gaps = np.linalg.norm(placed[a][0][:, None] - placed[b][0][None], axis=-1)
            hit |= bool(np.any(gaps < placed[a][1][:, None] + placed[b][1][None])) and \
                verdict != kernel.APART
        for link, (centres, radii) in enumerate(placed):
            if model.link_frames[link] < 0 or world is None:
                continue
            for item in world.obstacles:
                local = (centres - item.pose[:3, 3]) @ item.pose[:3, :3]
                half = item.size / 2
                if item.kind == 'box':
                    gap = np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=1)
                    if _beside(model, link, q_frames, item):
                        continue
                elif item.kind == 'sphere':
                    gap = np.maximum(np.linalg.norm(local, axis=1) - half[0], 0.0)
                else:
                    radial = np.maximum(np.hypot(local[:, 0], local[:, 1]) - half[0], 0.0)
                    gap = np.hypot(radial, np.maximum(np.abs(local[:, 2]) - half[2], 0.0))
                hit |= bool(np.any(gap < radii))
        results.append(hit)
    return np.array(results)


def _in_box_frame(model, link, q_frames, box):
    """Return the link's vertices and corners (its outline) in a box's frame, or None."""
    parts = [] if model.exact is None else \
        [shape.outline_points() for shape in model.exact.link_shapes[link]]
    if not parts or any(part is None for part in parts):
        return None
    pose = q_frames[model.link_frames[link]] @ model.link_offsets[link]
    points = np.vstack(parts)
    return (points @ pose[:3, :3].T + pose[:3, 3] - box.pose[:3, 3]) @ box.pose[:3, :3]


def _beside(model, link, q_frames, box):
    """Tell whether every vertex of the link's real geometry is beyond one face of a box."""
    local = _in_box_frame(model, link, q_frames, box)
    reach = box.size / 2 + model.padding
    return local is not None and bool(np.any(local.min(axis=0) > reach) or
                                      np.any(local.max(axis=0) < -reach))


@pytest.mark.parametrize('params', ['panda.yaml', 'panda_shelf.yaml', 'ur5_table.yaml'])
def test_the_kernel_check_agrees_with_a_brute_force_reference(params, rng):
    config = build_config(read_parameter_file(EXAMPLES / params), base_dir=EXAMPLES)
    positions = config.chain.random_configurations(rng, 300)
    kernel_hits = np.array([hit is not None for hit in config.solver.collisions(positions)])
    np.testing.assert_array_equal(kernel_hits, _reference_contacts(config, positions))
    assert 0.0 < kernel_hits.mean() < 1.0


@pytest.mark.parametrize('params', ['ur5_table.yaml', 'panda_shelf.yaml'])
def test_a_link_beside_a_box_is_free_where_its_spheres_reach_it_and_never_where_it_touches(
        params, rng):
    # The spheres reach 8-12 mm past a link's mesh; where they touch a box the link's
    # outline decides: every vertex beyond one face, the link is clear of the box; a
    # vertex inside it, the link surely collides (no exact check needed).
    config = build_config(read_parameter_file(EXAMPLES / params), base_dir=EXAMPLES)
    solver, model = config.solver, config.collision
    spheres_only = Solver(config.chain, config.settings,
                          dataclasses.replace(model, exact=None), solver.world)
    cleared = sure = 0
    for q in config.chain.random_configurations(rng, 400):
        frames, _, by_outline = solver.touching(q)
        _, _, by_spheres = spheres_only.touching(q)
        assert not np.any(by_outline & ~by_spheres)
        for link, index in np.argwhere(by_spheres[:, :-1]):
            box = solver.world.obstacles[index]
            model.exact.place(link, model.link_pose(frames, link))
            touches = model.exact.touches_obstacle(link, box)
            if not by_outline[link, index]:
                cleared += 1
                assert not touches
            # A vertex inside the box (the kernel's sure contact): python-fcl agrees.
            local = _in_box_frame(model, link, frames, box)
            if local is not None and np.any(np.all(np.abs(local) < box.size / 2, axis=1)):
                sure += 1
                assert touches
    assert cleared >= 5 and sure >= 5


def test_an_outline_holds_only_points_of_the_geometry_and_a_round_shape_has_none():
    from ik_node.core.exact import ExactGeometry, OUTLINE_CLUSTER, Shape
    box = trimesh.creation.box(extents=[0.2, 0.1, 0.05])
    stray = np.vstack([box.vertices, [[5.0, 5.0, 5.0]]])  # a vertex no triangle uses
    shifted = np.eye(4)
    shifted[:3, 3] = [0.0, 0.0, 1.0]
    geometry = ExactGeometry([[Shape('mesh', (stray, box.faces), np.eye(4)),
                               Shape('box', np.array([0.1, 0.1, 0.1]), shifted)],
                              [Shape('cylinder', np.array([0.05, 0.2]), np.eye(4))]])
    points, clusters, starts = geometry.outline(0)
    expected = np.vstack([box.vertices, [[x, y, 1.0 + z] for x in (-0.05, 0.05)
                                         for y in (-0.05, 0.05) for z in (-0.05, 0.05)]])
    assert sorted(map(tuple, np.round(points, 9))) == sorted(map(tuple, np.round(expected, 9)))
    assert starts[-1] == len(points) and np.all(np.diff(starts) <= OUTLINE_CLUSTER)
    for cluster, (first, last) in enumerate(zip(starts[:-1], starts[1:])):
        assert np.all(np.linalg.norm(points[first:last] - clusters[cluster, :3], axis=1)
                      <= clusters[cluster, 3] + 1e-12)
    assert len(geometry.outline(1)[0]) == 0


def test_relative_poses_are_one_links_pose_in_the_others(rng):
    config = _panda_config()
    model = config.collision
    links = model.pairs[rng.choice(len(model.pairs), 5, replace=False)]
    frames = joint_frames(config.chain, config.chain.random_configurations(rng, 5))[0]
    # Each pair at a configuration of its own (the sampled pairs'), against each link's
    # own pose (the exact check's).
    np.testing.assert_allclose(
        model.relative_poses(frames, links),
        [np.linalg.inv(model.link_pose(frames[k], a)) @ model.link_pose(frames[k], b)
         for k, (a, b) in enumerate(links)], atol=1e-12)


def test_obstacles_of_each_kind_against_a_reference(rng):
    chain = planar_chain([0.5, 0.5])
    model = model_from_spheres(None, chain, {'tool': np.array([[0.0, 0.0, 0.0, 0.05]])})
    rotation = [0.0, 0.0, math.sin(0.3), math.cos(0.3)]
    world = World([obstacle('box/0', 'box', [0.6, 0.3, 0.0], rotation, [0.2, 0.1, 0.3]),
                   obstacle('ball/0', 'sphere', [-0.5, 0.2, 0.0], [0, 0, 0, 1], [0.3] * 3),
                   obstacle('can/0', 'cylinder', [0.0, -0.7, 0.05], [0.3, 0, 0, 1],
                            [0.2, 0.2, 0.4])])
    config = build_config({'link_lengths': [0.5, 0.5]})
    config = dataclasses.replace(config, solver=Solver(chain, config.settings, model, world))
    positions = chain.random_configurations(rng, 2000)
    kernel_hits = np.array([hit is not None for hit in config.solver.collisions(positions)])
    np.testing.assert_array_equal(kernel_hits, _reference_contacts(config, positions))
    names = {hit[1] for hit in config.solver.collisions(positions) if hit}
    assert names == {'box/0', 'ball/0', 'can/0'}


def test_padding_grows_every_sphere():
    plain, padded = _panda_config(), _panda_config(collision_padding=0.05)
    assert np.allclose(padded.collision.radii - plain.collision.radii, 0.05)
    seeds = plain.chain.random_configurations(np.random.default_rng(3), 200)
    plain_hits = [hit is not None for hit in plain.solver.collisions(seeds)]
    padded_hits = [hit is not None for hit in padded.solver.collisions(seeds)]
    assert sum(padded_hits) > sum(plain_hits)
    assert all(p for p, q in zip(padded_hits, plain_hits) if q)


def _gaps(config, q):
    """Return the least mesh gap over the checked pairs, and over movable links and obstacles."""
    import fcl
    model, exact = config.collision, config.collision.exact
    frames, _ = joint_frames(config.chain, q)
    for link in range(len(model.link_names)):
        exact.place(link, model.link_pose(frames, link))

    def gap(first, second):
        return min(fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult())
                   for a, _, _ in exact._link(first) for b in
                   ([obj for obj, _, _ in exact._link(second)] if isinstance(second, int)
                    else [second]))
    pair_gap = min(gap(int(a), int(b)) for a, b in model.pairs)
    world = config.solver.world.obstacles if config.solver.world else ()
    obstacles = [fcl.CollisionObject(fcl.Box(*item.size), fcl.Transform(
        np.ascontiguousarray(item.pose[:3, :3]), np.ascontiguousarray(item.pose[:3, 3])))
        for item in world if item.kind == 'box']
    world_gap = min([gap(link, item) for item in obstacles
                     for link in np.flatnonzero(model.link_frames >= 0)], default=np.inf)
    return pair_gap, world_gap


@pytest.mark.parametrize('params', ['panda.yaml', 'ur5_table.yaml'])
def test_the_exact_check_keeps_the_padding(params, rng):
    """Each link grown by the padding, as its spheres are: twice it apart, once from the world."""
    padding = 0.02
    values = read_parameter_file(EXAMPLES / params)
    plain = build_config(values, base_dir=EXAMPLES)
    padded = build_config({**values, 'collision_padding': padding}, base_dir=EXAMPLES)
    within = 0
    for q in plain.chain.random_configurations(rng, 150):
        pair_gap, world_gap = _gaps(plain, q)
        free = pair_gap >= 2 * padding and world_gap >= padding
        assert padded.solver.exactly_free(q) == free, (pair_gap, world_gap)
        # Configurations the meshes find free but the padding does not: the case at issue.
        within += plain.solver.exactly_free(q) and not free
    assert within >= 3


def test_fingers_stand_where_joint_states_put_them():
    closed = _panda_config()
    opened = build_config(read_parameter_file(EXAMPLES / 'panda.yaml'), base_dir=EXAMPLES,
                          joint_positions={'panda_finger_joint1': 0.04})
    assert closed.standing_joints == ('panda_finger_joint1', 'panda_finger_joint2')
    q = closed.chain.middle_configuration()
    index = closed.collision.link_names.index('panda_leftfinger')
    start, end = closed.collision.sphere_start[index:index + 2]
    moved = opened.solver.placed_spheres(q)[start:end, :3] - \
        closed.solver.placed_spheres(q)[start:end, :3]
    assert np.allclose(np.linalg.norm(moved, axis=1), 0.04)


# --- answers ------------------------------------------------------------------------------

def _free_goals(config, rng, count):
    """Return tool poses of random configurations the model finds free."""
    draws = config.chain.random_configurations(rng, 4 * count)
    free = draws[[hit is None for hit in config.solver.collisions(draws)]][:count]
    tool = forward_kinematics(config.chain, free)
    return tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])


@pytest.mark.parametrize('params', ['panda.yaml', 'panda_shelf.yaml', 'ur5_table.yaml'])
def test_answers_are_free_and_goals_with_a_free_answer_are_met(params, rng):
    # A budget that cannot bind: bit for bit holds where no solve runs out of time (a
    # solve held off a busy machine's core for the examples' 50 ms would).
    config = build_config({**read_parameter_file(EXAMPLES / params), 'timeout': 5.0},
                          base_dir=EXAMPLES)
    positions, quaternions = _free_goals(config, rng, 150)
    seeds = config.chain.random_configurations(rng, len(positions))
    batch = config.solver.solve_batch(positions, quaternions, seeds)
    assert batch.converged.mean() >= 0.97
    answers = batch.positions[batch.converged]
    # Free by the spheres, or, where the spheres touch, by the real meshes (the exact
    # check against FCL on every pair is test_pairs.py's).
    touching = np.array(_reference_contacts(config, answers), dtype=bool)
    assert all(config.solver.exactly_free(answer) for answer in answers[touching])
    # One at a time gives the same answers, bit for bit.
    for index in range(0, len(positions), 25):
        single = config.solver.solve(positions[index], quaternions[index], seeds[index])
        np.testing.assert_array_equal(single.positions, batch.positions[index])


@pytest.mark.parametrize('params', ['panda.yaml', 'panda_shelf.yaml', 'ur5_table.yaml'])
def test_a_batch_in_lanes_checks_answers_as_single_solves_do(params, rng):
    # prefer first: the batch runs in kernel lanes, each answer met checked by the spheres
    # and those they touch left to the exact check, as a single solve does. Half the goals
    # are poses of any configuration: some are met only in collision.
    config = build_config({**read_parameter_file(EXAMPLES / params), 'prefer': 'first',
                           'timeout': 5.0},
                          base_dir=EXAMPLES)
    free_positions, free_quaternions = _free_goals(config, rng, 30)
    tool = forward_kinematics(config.chain, config.chain.random_configurations(rng, 30))
    positions = np.concatenate([free_positions, tool[:, :3, 3]])
    quaternions = np.concatenate([free_quaternions, matrix_to_quaternion(tool[:, :3, :3])])
    seeds = config.chain.random_configurations(rng, len(positions))
    batch = config.solver.solve_batch(positions, quaternions, seeds)
    assert batch.converged[:30].mean() >= 0.9
    for index in range(len(positions)):
        single = config.solver.solve(positions[index], quaternions[index], seeds[index])
        np.testing.assert_array_equal(single.positions, batch.positions[index])
        assert (single.reason, single.iterations, single.restarts, single.free) == (
            batch.reasons[index], batch.iterations[index], batch.restarts[index],
            batch.free[index])


def test_a_goal_met_only_in_collision_names_the_pair_and_gives_no_free_answer():
    config = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'), base_dir=EXAMPLES)
    # The tool below the table top: only answers through the table meet it.
    result = config.solver.solve([0.4, 0.1, -0.05], [1.0, 0.0, 0.0, 0.0])
    assert not result.converged and result.reason == 'collision'
    assert result.contact[1] == 'table/0' and result.contact[0] in config.collision.link_names
    assert 'table/0' in result.message
    unchecked = build_config({**read_parameter_file(EXAMPLES / 'ur5_table.yaml'),
                              'collision_check': False}, base_dir=EXAMPLES)
    assert unchecked.solver.solve([0.4, 0.1, -0.05], [1.0, 0.0, 0.0, 0.0]).converged
    assert unchecked.collision_check == 'off (disabled by parameter)'


def test_a_path_stops_before_the_first_point_in_collision():
    config = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'), base_dir=EXAMPLES)
    start = config.initial_positions
    here = forward_kinematics(config.chain, start)[:3, 3]
    # Straight down through the table top.
    result = solve_path(config.solver, [here - [0.0, 0.0, here[2] + 0.1]], None, start,
                        config.path_settings)
    assert result.reason == 'collision' and result.contact[1] == 'table/0'
    assert 0.0 < result.fraction < 1.0
    assert not any(_reference_contacts(config, result.positions[1:]))


# --- inputs -------------------------------------------------------------------------------

def test_sphere_files_in_curobos_layout_load(tmp_path):
    path = tmp_path / 'spheres.yml'
    path.write_text('collision_spheres:\n  panda_link1:\n    - center: [0.0, 0.0, -0.1]\n'
                    '      radius: 0.08\n  panda_hand:\n    - {center: [0, 0, 0.05], '
                    'radius: 0.06}\n')
    spheres = read_sphere_file(path)
    assert set(spheres) == {'panda_link1', 'panda_hand'}
    config = _panda_config(collision_spheres_file=str(path))
    assert config.collision.sphere_count == 2 and config.collision.source == 'sphere file'
    assert config.collision_check == 'self'


@pytest.mark.parametrize('body, fragment', [
    ('panda_link1:\n  - {center: [0, 0, 0], radius: -0.1}\n', 'radius -0.1'),
    ('panda_link1:\n  - {center: [0, 0, 0], radius: 0}\n', 'radius 0'),
    ('panda_link1:\n  - {center: [0, 0, 0], radius: .nan}\n', 'radius nan'),
    ('panda_link1:\n  - {center: [0, 0, 0], radius: 1000}\n', 'radius 1000'),
    ('panda_link1:\n  - {center: [0, .nan, 0], radius: 0.1}\n', 'centre'),
    ('panda_link1:\n  - {center: [0, 0], radius: 0.1}\n', 'centre'),
    ('no_such_link:\n  - {center: [0, 0, 0], radius: 0.1}\n', "'no_such_link'"),
    ('[1, 2]\n', 'must map link names'),
    ('panda_link1: {a: 1\n', 'not valid YAML'),
])
def test_bad_sphere_files_are_refused_naming_the_problem(tmp_path, body, fragment):
    path = tmp_path / 'spheres.yml'
    path.write_text(body)
    with pytest.raises(CollisionError, match='sphere file') as error:
        _panda_config(collision_spheres_file=str(path))
    assert fragment in str(error.value)


def test_srdf_pairs_with_unknown_links_are_warned_and_ignored():
    lines = []
    pairs = srdf_disabled_pairs('<robot name="r"><disable_collisions link1="a" link2="b"/>'
                                '<disable_collisions link1="a" link2="ghost"/></robot>',
                                {'a', 'b'}, lines.append)
    assert pairs == {frozenset(('a', 'b'))}
    assert len(lines) == 1 and "'ghost'" in lines[0]
    with pytest.raises(CollisionError, match='malformed SRDF'):
        srdf_disabled_pairs('<robot', {'a'}, lines.append)


@pytest.mark.parametrize('meshes, fragments', [
    # A folder that is not there: the first missing file, and the ways out.
    ('package://ik_node/robots/nowhere/', ['nowhere/link0.stl', 'not found']),
    # A package that is not installed: the link, the file, and the ways out.
    ('package://example_robot_data_nowhere/meshes/',
     ["link 'panda_link0'", 'example_robot_data_nowhere/meshes/link0.stl', 'is not installed']),
])
def test_a_mesh_that_cannot_be_found_names_it_and_the_ways_out(tmp_path, meshes, fragments):
    text = PANDA_URDF.read_text().replace('package://ik_node/robots/meshes/panda/', meshes)
    (tmp_path / 'panda.urdf').write_text(text)
    with pytest.raises(CollisionError) as error:
        _panda_config(urdf_file=str(tmp_path / 'panda.urdf'))
    message = str(error.value)
    for fragment in fragments + ['install the package', 'collision_spheres_file',
                                 'collision_check: false']:
        assert fragment in message, message
    assert _panda_config(urdf_file=str(tmp_path / 'panda.urdf'),
                         collision_check=False).chain.dof == 7


@pytest.mark.parametrize('content, fragment', [
    (b'', 'is empty'),
    (b'solid nothing\nendsolid nothing\n', 'holds no triangles'),
    (b'\x00\x01 not an stl at all', ''),
])
def test_bad_meshes_are_refused_naming_the_file(tmp_path, content, fragment):
    (tmp_path / 'bad.stl').write_bytes(content)
    text = PANDA_URDF.read_text().replace('package://ik_node/robots/meshes/panda/link3.stl',
                                          'bad.stl')
    (tmp_path / 'panda.urdf').write_text(text)
    with pytest.raises(CollisionError, match='bad.stl') as error:
        _panda_config(urdf_file=str(tmp_path / 'panda.urdf'))
    assert fragment in str(error.value) and 'panda_link3' in str(error.value)


def test_a_fifo_mesh_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / 'fifo.stl')
    text = PANDA_URDF.read_text().replace('package://ik_node/robots/meshes/panda/link3.stl',
                                          'fifo.stl')
    (tmp_path / 'panda.urdf').write_text(text)
    with pytest.raises(CollisionError, match='not a regular file'):
        _panda_config(urdf_file=str(tmp_path / 'panda.urdf'))


def test_a_mesh_over_the_size_limit_is_refused(tmp_path, monkeypatch):
    import ik_node.core.meshes as meshes
    monkeypatch.setattr(meshes, 'MAX_MESH_BYTES', 1000)
    with pytest.raises(CollisionError, match='larger than the limit of 1000 bytes'):
        model_from_urdf(PANDA_URDF.read_text(),
                        chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand'),
                        resolve_path)


def _marker(**fields):
    marker = {'ns': 'n', 'id': 0, 'type': 1, 'action': 0, 'frame_id': '',
              'position': [0.5, 0.0, 0.0], 'orientation': [0.0, 0.0, 0.0, 1.0],
              'scale': [0.1, 0.1, 0.1]}
    marker.update(fields)
    return marker


@pytest.mark.parametrize('fields, fragment', [
    ({'scale': [0.1, math.nan, 0.1]}, 'scale'),
    ({'scale': [0.1, 0.0, 0.1]}, 'scale'),
    ({'scale': [-0.1, 0.1, 0.1]}, 'scale'),
    ({'type': 10}, 'MESH_RESOURCE'),
    ({'type': 99}, 'type 99'),
    ({'frame_id': 'world'}, "frame 'world'"),
    ({'position': [math.inf, 0.0, 0.0]}, 'position'),
    ({'orientation': [0.0, 0.0, 0.0, 0.0]}, 'orientation'),
    ({'action': 7}, 'action 7'),
])
def test_bad_markers_refuse_the_whole_change_naming_the_marker(fields, fragment):
    current = apply_markers({}, [_marker(id=1)], 'base_link')
    with pytest.raises(CollisionError) as error:
        apply_markers(current, [_marker(id=2), _marker(ns='bad', id=5, **fields)], 'base_link')
    assert 'bad/5' in str(error.value) and fragment in str(error.value)
    assert 'the whole change is refused' in str(error.value)
    assert list(current) == ['n/1']


def test_markers_add_replace_delete_and_delete_all():
    world = apply_markers({}, [_marker(id=1), _marker(id=2, type=2), _marker(id=3, type=3)],
                          'base_link')
    assert [world[name].kind for name in sorted(world)] == ['box', 'sphere', 'cylinder']
    world = apply_markers(world, [_marker(id=1, scale=[1.0, 2.0, 3.0]), _marker(id=2, action=2)],
                          'base_link')
    assert sorted(world) == ['n/1', 'n/3'] and list(world['n/1'].size) == [1.0, 2.0, 3.0]
    assert apply_markers(world, [_marker(action=3)], 'base_link') == {}


def test_more_than_ten_thousand_obstacles_are_refused():
    with pytest.raises(CollisionError, match='limit is 10000'):
        apply_markers({}, [_marker(id=i) for i in range(10_001)], 'base_link')


def test_the_shipped_obstacle_files_load(tmp_path):
    table = read_obstacle_file(EXAMPLES / 'objects_table_ur5.yaml', 'base_link')
    assert list(table) == ['table/0'] and table['table/0'].pose[2, 3] + 0.05 == 0.0
    shelf = read_obstacle_file(EXAMPLES / 'objects_shelf_panda.yaml', 'panda_link0')
    assert len(shelf) == 5
    with pytest.raises(ParameterError, match='not the chain'):
        build_config({**read_parameter_file(EXAMPLES / 'panda_shelf.yaml'),
                      'collision_objects_file': str(EXAMPLES / 'objects_table_ur5.yaml')},
                     base_dir=EXAMPLES)
    (tmp_path / 'bad.yaml').write_text('markers: 3\n')
    with pytest.raises(ParameterError, match='MarkerArray'):
        read_obstacle_file(tmp_path / 'bad.yaml', 'base_link', ParameterError)


def test_a_planar_chain_is_unchecked_and_says_why():
    config = build_config({'link_lengths': [1.0, 1.0]})
    assert config.collision is None
    assert config.collision_check.startswith('off (a planar chain')


def test_the_ur5_model_checks_against_the_table():
    config = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'), base_dir=EXAMPLES)
    assert config.collision_check == 'self+world'
    assert config.solver.collisions(config.initial_positions) == [None]
    assert model_from_urdf(UR5_URDF.read_text(), config.chain, resolve_path).source == \
        'URDF collision geometry'
