"""Base placement without ROS: the library, the command, bad input, checked by FK."""

from conftest import EXAMPLES
from ik_node.cli import main
from ik_node.core import forward_kinematics, matrix_to_quaternion, quaternion_to_matrix
from ik_node.core.errors import MapError
from ik_node.core.place import place_base
from ik_node.params import build_config, read_parameter_file
import numpy as np
import pytest

_HIDDEN = (1.237, 0.418, -2.2)  # a place the search is not told, off its grid


def _turn(yaw):
    return np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0],
                     [0.0, 0.0, 1.0]])


@pytest.fixture(scope='module')
def panda():
    return build_config(read_parameter_file(EXAMPLES / 'panda.yaml'), base_dir=EXAMPLES)


@pytest.fixture(scope='module')
def map_cache(tmp_path_factory):
    """One folder for the Panda's placement map: built by the first test that needs it."""
    return tmp_path_factory.mktemp('place_maps')


def _targets(config, count, rng, place=_HIDDEN):
    """Tool poses of free configurations, seen from a base standing at ``place``."""
    solver = config.solver
    free = [q for q in config.chain.random_configurations(rng, 20 * count)
            if solver.exactly_free(q)][:count]
    tool = forward_kinematics(config.chain, np.array(free))
    pose = np.eye(4)
    pose[:3, :3], pose[:2, 3] = _turn(place[2]), place[:2]
    world = pose @ tool
    return np.column_stack([world[:, :3, 3], matrix_to_quaternion(world[:, :3, :3])])


def _check_answers(config, targets, place, converged, answers):
    """Return how many answers meet their target by FK from the place, free of self-contact."""
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = _turn(place.yaw), [place.x, place.y, place.z]
    met = 0
    for target, ok, answer in zip(targets, converged, answers):
        if not ok:
            continue
        tool = pose @ forward_kinematics(config.chain, answer)
        assert np.linalg.norm(tool[:3, 3] - target[:3]) < 1e-4
        turn = tool[:3, :3].T @ quaternion_to_matrix(target[3:] / np.linalg.norm(target[3:]))
        assert np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1)) < 1e-3
        assert np.all(answer >= config.chain.lower) and np.all(answer <= config.chain.upper)
        assert config.solver.exactly_free(answer)
        met += 1
    return met


def test_a_place_the_search_is_not_told_is_found_and_verified(panda, rng, map_cache):
    targets = _targets(panda, 40, rng)
    built = not any(map_cache.rglob('*.npy'))
    result = place_base(panda.solver, targets, cache_dir=map_cache)
    best = result.places[0]
    assert best.share >= 0.98
    assert _check_answers(panda, targets, best, result.converged, result.answers) == \
        best.reached
    assert result.map_cached != built
    again = place_base(panda.solver, targets, cache_dir=map_cache)
    assert again.map_cached and again.places[0] == best  # the same answer from the cache
    assert result.heat.shape == (len(result.grid[0]), len(result.grid[1]))


def test_the_command_writes_places_answers_markers_and_a_plot(panda, rng, tmp_path, map_cache,
                                                              monkeypatch):
    pytest.importorskip('matplotlib')
    monkeypatch.setenv('IK_NODE_CACHE', str(map_cache))
    targets = tmp_path / 'targets.csv'
    rows = _targets(panda, 20, rng)
    np.savetxt(targets, rows, delimiter=',', header='x,y,z,qx,qy,qz,qw', comments='')
    out, answers = tmp_path / 'places.csv', tmp_path / 'answers.csv'
    code = main(['place', '--params', str(EXAMPLES / 'panda.yaml'), '--targets', str(targets),
                 '--out', str(out), '--answers', str(answers), '--plot', str(tmp_path / 'p.png'),
                 '--markers', str(tmp_path / 'm.yaml')])
    places = np.genfromtxt(out, delimiter=',', names=True)
    assert code == (0 if places['share'][0] == 1.0 else 1)
    shares = list(places['share'])
    assert shares[0] >= 0.95 and shares == sorted(shares, reverse=True)
    rows = answers.read_text().splitlines()
    assert rows[0].startswith('target,converged,panda_joint1') and len(rows) == 21
    assert sum(row.split(',')[1] == 'true' for row in rows[1:]) == places['reached'][0]
    assert (tmp_path / 'p.png').stat().st_size > 1000
    assert 'ns: place' in (tmp_path / 'm.yaml').read_text()


@pytest.mark.parametrize('text, words', [
    ('', 'is empty'),
    ('a,b,c\n1,2,3\n', 'the header must be'),
    ('x,y,z,qx,qy,qz,qw\n', 'no target'),
    ('x,y,z,qx,qy,qz,qw\n1,2,three,0,0,0,1\n', 'not a number'),
    ('x,y,z,qx,qy,qz,qw\n1,2,3\n', '3 values, 7 needed'),
    ('x,y,z,qx,qy,qz,qw\nnan,0,0,0,0,0,1\n', 'not finite'),
    ('x,y,z,qx,qy,qz,qw\n0.5,0,0.5,0,0,0,0\n', 'zero quaternion'),
])
def test_a_bad_targets_file_is_one_line_saying_what(tmp_path, capsys, text, words):
    targets = tmp_path / 't.csv'
    targets.write_text(text)
    code = main(['place', '--params', str(EXAMPLES / 'panda.yaml'), '--targets', str(targets),
                 '--out', str(tmp_path / 'o.csv')])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and words in error[0], error


def test_bad_regions_are_refused_and_unreachable_targets_get_their_best(panda, map_cache):
    target = np.array([[0.4, 0.0, 0.4, 1.0, 0.0, 0.0, 0.0]])
    with pytest.raises(MapError, match='no area'):
        place_base(panda.solver, target, region=(1.0, 1.0, 0.0, 1.0), cache_dir=map_cache)
    with pytest.raises(MapError, match='candidate places.*smaller region'):
        place_base(panda.solver, target, region=(-100, 100, -100, 100), cache_dir=map_cache)
    # Two targets 5 m apart: no place reaches both; the best reaches one, and says so.
    far = np.vstack([target, target + [5.0, 0, 0, 0, 0, 0, 0]])
    result = place_base(panda.solver, far, region=(-1.0, 1.0, -1.0, 1.0), resolution=0.1,
                        yaw_steps=8, cache_dir=map_cache)
    assert result.places[0].reached == 1 and result.places[0].share == 0.5
