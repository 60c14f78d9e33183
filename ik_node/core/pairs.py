"""
Which link pairs to check: the robot's structure, its SRDF, or MoveIt's sampled rules.

Never checked: two links on one rigid body, adjacent links (joined by a joint, links
without geometry between them skipped), and every pair an SRDF disables. With an SRDF
that is all: the SRDF decides, as it does for MoveIt. Without one, the rules of MoveIt's
Setup Assistant decide, on the real geometry (``exact.py``, when the model has it; the
spheres themselves otherwise):

- ``default``: in collision at the standing configuration (each joint at 0, or mid-range
  when 0 is outside its limits);
- ``always``: in collision in at least ``ALWAYS_FRACTION`` of ``ALWAYS_SAMPLES`` random
  configurations;
- ``never``: in collision in none of ``NEVER_SAMPLES`` random configurations (MoveIt's
  default sample).

The spheres cover the geometry, so a pair whose spheres are apart is apart: the exact
check runs only where the spheres touch, and a pair seen in contact is out of the
``never`` sample from then on. The decision is cached on disk, keyed by the chain, its
limits, the spheres and the exact geometry.
"""

import hashlib
import math
from pathlib import Path

from ik_node.core import kernel
from ik_node.core.kinematics import joint_frames
from ik_node.core.spheres import cache_directory, save_atomically
import numpy as np

__all__ = ['ALWAYS_FRACTION', 'ALWAYS_SAMPLES', 'NEVER_SAMPLES', 'RULES', 'sampled_rules',
           'srdf_text', 'standing_configuration']

#: Random configurations of the ``always`` rule.
ALWAYS_SAMPLES = 1000
#: A pair in contact in at least this share of them is never checked (MoveIt's default).
ALWAYS_FRACTION = 0.95
#: Random configurations of the ``never`` rule (MoveIt Setup Assistant's default).
NEVER_SAMPLES = 10_000
#: Most work one robot's sample may do, in exact checks (a robot of hundreds of links
#: would take minutes): past it, pairs not yet seen in contact stay checked, which is
#: safe. A pair's spheres checked in one configuration count as 1 / 40 of one.
MOST_EXACT_CHECKS = 500_000
SPHERE_CHECKS_PER_EXACT = 40
#: The sampled rules, by the code the cache stores (0: checked).
RULES = (None, 'in collision by default', 'always in collision', 'never in collision')
_VERSION = 1
#: How an SRDF names each reason a pair is not checked (MoveIt Setup Assistant's words;
#: ``Rigid``: two links that no joint between them moves).
SRDF_REASONS = {'adjacent': 'Adjacent', 'on one rigid body': 'Rigid',
                RULES[1]: 'Default', RULES[2]: 'Always', RULES[3]: 'Never',
                'disabled by the SRDF': 'User'}


def standing_configuration(chain):
    """Return each joint at 0, or mid-range where 0 is outside its limits."""
    inside = (chain.lower <= 0.0) & (0.0 <= chain.upper)  # unlimited joints stand at 0
    middle = 0.5 * (np.where(inside, 0.0, chain.lower) + np.where(inside, 0.0, chain.upper))
    return np.where(inside, 0.0, middle)


def _key(chain, model):
    digest = hashlib.sha256(repr((_VERSION, ALWAYS_SAMPLES, ALWAYS_FRACTION, NEVER_SAMPLES,
                                  MOST_EXACT_CHECKS, model.exact is not None)).encode())
    for array in (*chain.kernel_arrays, chain.lower, chain.upper, *model.kernel_arrays,
                  model.link_offsets):
        digest.update(np.ascontiguousarray(array).tobytes())
        digest.update(repr(np.shape(array)).encode())
    if model.exact is not None:
        digest.update(model.exact.digest_bytes())
    return digest.hexdigest()[:32]


def sampled_rules(chain, model, cache=None, progress=None):
    """
    Return the sampled rule that removes each of the model's pairs, or None to check it.

    ``spheres.cache_directory()``/pairs holds the decision, so a robot is sampled once.

    :param chain: ``Chain``
    :param model: ``CollisionModel`` whose ``pairs`` are the candidates
    :param cache: cache directory; default ``spheres.cache_directory()``
    :param progress: an object whose ``state`` is set to how far the sample is
    :return: list of one ``RULES`` entry per pair
    """
    if not len(model.pairs):
        return []
    path = Path(cache or cache_directory()) / 'pairs' / f'{_key(chain, model)}.npy'
    try:
        codes = np.load(path, allow_pickle=False)
        if codes.shape != (len(model.pairs),) or codes.min() < 0 or codes.max() >= len(RULES):
            raise ValueError('stale')
    except (OSError, ValueError):
        codes = _decide(chain, model, progress)
        save_atomically(path, codes)
    return [RULES[int(code)] for code in codes]


def srdf_text(robot_name, skipped, source):
    """
    Return an SRDF that disables the pairs of ``skipped``, as MoveIt's Setup Assistant writes it.

    :param robot_name: the URDF's robot name
    :param skipped: (link, link, reason) of every pair not checked (``CollisionModel``)
    :param source: a line saying where the decisions came from, for the comment
    """
    from xml.sax.saxutils import quoteattr
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<!-- Written by python -m ik_node srdf: {source}. Review, then give it as',
             '     srdf_file (ik_node) or ship it with the robot (MoveIt). -->',
             f'<robot name={quoteattr(robot_name)}>']
    for first, second, reason in sorted(skipped, key=lambda item: (item[2], item[0], item[1])):
        lines.append(f'  <disable_collisions link1={quoteattr(first)} link2={quoteattr(second)} '
                     f'reason="{SRDF_REASONS.get(reason, "User")}"/>')
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


def _decide(chain, model, progress=None):
    """Run the three rules; return one code per pair (an index into ``RULES``)."""
    def say(done):
        if progress is not None:
            progress.state = (f'deciding link pairs on the meshes: {done} of {NEVER_SAMPLES} '
                              f'configurations sampled')
    say(0)
    budget = [MOST_EXACT_CHECKS]
    codes = np.zeros(len(model.pairs), dtype=np.int8)
    standing = standing_configuration(chain)[None]
    everything = np.ones(len(model.pairs), dtype=bool)
    codes[_contacts(chain, model, standing, everything, budget)[0] > 0] = 1
    rng = np.random.default_rng(0)
    samples = chain.random_configurations(rng, NEVER_SAMPLES)
    counts, examined = _contacts(chain, model, samples[:ALWAYS_SAMPLES], codes == 0, budget)
    if examined:
        codes[(codes == 0) & (counts >= ALWAYS_FRACTION * examined)] = 2
    complete = examined == ALWAYS_SAMPLES
    # Past the always sample, a pair once in contact is checked: only pairs never seen
    # in contact are looked at, and each only until it is.
    for start in range(ALWAYS_SAMPLES, NEVER_SAMPLES, ALWAYS_SAMPLES):
        active = (codes == 0) & (counts == 0)
        if not active.any() or not complete:
            break
        say(start)
        more, examined = _contacts(chain, model, samples[start:start + ALWAYS_SAMPLES], active,
                                   budget, first_only=True)
        counts += more
        complete = examined == ALWAYS_SAMPLES
    if complete:
        codes[(codes == 0) & (counts == 0)] = 3
    elif progress is not None and progress.inform is not None:
        progress.inform("new robot: the pairs' sample stopped at its bound of work (about "
                        f'{MOST_EXACT_CHECKS} exact checks); '
                        f'{int(np.sum((codes == 0) & (counts == 0)))} pairs not yet seen in '
                        f'contact stay checked (safe; give an SRDF to drop them)')
    return codes


def _contacts(chain, model, positions, active, budget, first_only=False):
    """
    Count, per pair, the rows of ``positions`` in which it is in contact.

    The spheres first (one compiled pass), then the exact geometry where they touch;
    pairs not ``active`` count 0. A pair needs counting only until its rule is clear:
    with ``first_only``, up to its first contact; otherwise, once it has been seen in
    contact and out of it in more than ``1 - ALWAYS_FRACTION`` of the rows, it is
    neither always nor never in collision, and is checked. ``budget`` ([work left, in
    exact checks]) bounds the work: when it runs out, counting stops after the row at
    hand.

    :return: (counts, the number of rows counted in full)
    """
    positions = np.ascontiguousarray(positions, dtype=float)
    counts = np.zeros(len(model.pairs), dtype=np.int64)
    allowed = len(positions) - math.ceil(ALWAYS_FRACTION * len(positions))
    # Rows so far in which a pair's spheres were apart (out of contact for certain), and
    # in which the exact check found it apart.
    apart_before = np.zeros(len(model.pairs), dtype=np.int64)
    exact_misses = np.zeros(len(model.pairs), dtype=np.int64)
    # A few rows at a time, spheres then exact, so that memory stays bounded however
    # many pairs touch and the spheres' pass stops where the budget does.
    for first_row in range(0, len(positions), 50):
        some = positions[first_row:first_row + 50]
        if budget[0] <= 0:
            return counts, first_row
        budget[0] -= int(active.sum()) * len(some) // SPHERE_CHECKS_PER_EXACT
        touching = np.zeros((len(some), len(model.pairs)), dtype=np.bool_)
        kernel.pair_contacts(chain.kernel_arrays, model.kernel_arrays, some, touching)
        touching &= active[None]
        if model.exact is None:
            counts += touching.sum(axis=0)
            continue
        apart = apart_before + np.cumsum(~touching, axis=0)
        apart_before = apart[-1].copy()
        entries, pair_of = np.nonzero(touching)
        # Those whose rule is clear already need no look (checked again below, as counts
        # move within the rows).
        clear = (counts[pair_of] > 0) & (first_only | (
            apart[entries, pair_of] + exact_misses[pair_of] > allowed))
        entries, pair_of = entries[~clear], pair_of[~clear]
        if not len(entries):
            continue
        frames, _ = joint_frames(chain, some)
        for first in range(0, len(entries), 10_000):
            chunk = slice(first, first + 10_000)
            relative = model.relative_poses(frames[entries[chunk]], model.pairs[pair_of[chunk]])
            for entry, pair in enumerate(pair_of[chunk], start=first):
                row = entries[entry]
                if budget[0] <= 0 and (entry == 0 or row != entries[entry - 1]):
                    return counts, first_row + row
                if counts[pair] and (first_only or
                                     apart[row, pair] + exact_misses[pair] > allowed):
                    continue
                a, b = model.pairs[pair]
                budget[0] -= 1
                if model.exact.touch_relative(a, b, relative[entry - first]):
                    counts[pair] += 1
                else:
                    exact_misses[pair] += 1
    return counts, len(positions)
