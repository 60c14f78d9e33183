"""
The file readers the offline command and the request client share: waypoints and rows.

Glue beside ``conversions.py``: files in, numpy arrays out, each problem a
``CommandError`` whose one line names the file and the row.
"""

import csv
import itertools
from pathlib import Path

from ik_node import safe_yaml
from ik_node.core.limits import MAX_PATH_POINTS, parse_decimal, read_text_file, shorten, \
    shorten_text
import numpy as np

__all__ = ['answer_rows', 'batches', 'CommandError', 'number_blocks', 'numbers', 'POSE_HEADER',
           'POSITION_HEADERS', 'read_waypoints']

POSITION_HEADERS = {2: ['x', 'y'], 3: ['x', 'y', 'z']}
POSE_HEADER = ['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']


class CommandError(Exception):
    """A problem with the command's input, reported as one line on stderr."""


def read_waypoints(path):
    """
    Read path waypoints from a CSV file or a ``nav_msgs/Path`` YAML document.

    :param path: CSV with header x,y or x,y,z or x,y,z,qx,qy,qz,qw, one row per waypoint;
        or YAML (``.yaml``, ``.yml``) shaped as ``nav_msgs/Path``: ``poses: [{pose:
        {position: {x, y, z}, orientation: {x, y, z, w}}}]``, as ``ros2 topic pub`` takes it
    :return: ((count, 2 or 3) positions in [m], (count, 4) quaternions or None)
    :raises CommandError: a bad header, cell, document or count of waypoints
    """
    path = Path(path)
    if path.suffix in ('.yaml', '.yml'):
        return _waypoints_from_yaml(path)
    with open(path, newline='', encoding='utf-8-sig') as stream:
        reader = csv.reader(stream)
        header = [name.strip() for name in next(reader, [])]
        if header not in (POSITION_HEADERS[2], POSITION_HEADERS[3], POSE_HEADER):
            raise CommandError(f'{path}: header {shorten_text(",".join(header)) or "(empty)"} '
                               f'must be x,y or x,y,z or {",".join(POSE_HEADER)}')
        # One batch one longer than the limit tells an over-long file, read no further.
        rows = next(batches(reader, MAX_PATH_POINTS + 1), [])
        if len(rows) > MAX_PATH_POINTS:
            raise CommandError(f'{path}: more than {MAX_PATH_POINTS} waypoints')
    if not rows:
        raise CommandError(f'{path}: has no waypoints')
    values = numbers(rows, len(header), path, 1)
    if len(header) == len(POSE_HEADER):
        return values[:, :3].copy(), values[:, 3:].copy()
    return values, None


def _waypoints_from_yaml(path):
    import yaml
    text = read_text_file(path, 'waypoints file', CommandError)
    try:
        # Aliases refused, as in parameter files: a few nested ones expand past memory.
        document = safe_yaml.load(text)
    except yaml.YAMLError as error:
        raise CommandError(f'{path}: not valid YAML: {shorten(str(error), 300)}') from None
    poses = document.get('poses') if isinstance(document, dict) else None
    if not isinstance(poses, list) or not poses:
        raise CommandError(f'{path}: needs a non-empty list "poses" of nav_msgs/Path')
    if len(poses) > MAX_PATH_POINTS:
        raise CommandError(f'{path}: more than {MAX_PATH_POINTS} waypoints')
    positions, orientations = np.zeros((len(poses), 3)), np.zeros((len(poses), 4))
    have_orientation = False
    for index, stamped in enumerate(poses):
        pose = stamped.get('pose') if isinstance(stamped, dict) else None
        if not isinstance(pose, dict):
            raise CommandError(f'{path}: pose {index} must be a mapping with "pose"')
        for target, key, names in ((positions, 'position', 'xyz'),
                                   (orientations, 'orientation', 'xyzw')):
            part = pose.get(key, {})
            if not isinstance(part, dict):
                raise CommandError(f'{path}: pose {index} {key} must be a mapping')
            have_orientation |= key == 'orientation' and bool(part)
            for column, name in enumerate(names):
                value = part.get(name, 0.0)
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise CommandError(f'{path}: pose {index} {key}.{name} must be a number, '
                                       f'got {shorten(value)}')
                target[index, column] = value
    return positions, orientations if have_orientation else None


# The bytes of plain decimal CSV: a block of only these parses at C speed (below).
_DECIMAL_CSV_BYTES = b'0123456789+-.eE, \t\r\n'


def number_blocks(stream, width, size, path, first_line=1):
    """
    Read a CSV of numbers a block of lines at a time, at the speed of ``float``.

    A block of plain decimals (only digits, signs, points, exponents, commas and
    spaces, ``width`` cells a row, no blank line) is split and converted whole; any
    other block goes through ``csv`` and ``numbers`` row by row, which give its error,
    so both ways accept and refuse the same text with the same words.

    :param stream: text file positioned after the header
    :param width: cells per row
    :param size: lines per block
    :param path: the file's name, for errors
    :param first_line: the number of the first data row, for errors
    :return: iterator of (count, width) arrays; blank rows skipped
    :raises CommandError: a row that is not ``width`` plain decimals
    """
    line = first_line
    while True:
        lines = list(itertools.islice(stream, size))
        if not lines:
            return
        text = ''.join(lines)
        values = _plain_block(text, width) if text.isascii() else None
        if values is None:
            rows = next(batches(csv.reader(lines), len(lines)), [])
            values = numbers(rows, width, path, line) if rows else np.zeros((0, width))
        line += len(values)
        if len(values):
            yield values


def _plain_block(text, width):
    from ik_node.core import kernel  # not at the top: the request client reads files too
    data = text.encode('ascii').rstrip()
    if data.translate(None, _DECIMAL_CSV_BYTES) or not data:
        return None
    # Compiled (Eisel-Lemire: 0.35 us a Panda goal's row, float() 2.2 us) wherever it is
    # exact; a block it leaves (a number it cannot round for sure, a row it would not
    # take) goes to float() whole, which reads the same numbers.
    values = np.empty((data.count(b'\n') + 1, width), dtype=np.uint64)
    if kernel.read_decimal_rows(np.frombuffer(data, dtype=np.uint8), values):
        return values.view(float)
    rows = data.split(b'\n')
    if any(row.count(b',') != width - 1 for row in rows):
        return None
    try:
        return np.array(list(map(float, data.replace(b'\n', b',').split(b','))),
                        dtype=float).reshape(len(rows), width)
    except ValueError:
        return None


def answer_rows(result):
    """
    Return the solve command's rows of a ``BatchResult``, as ``csv.writer`` writes them.

    Each row: converged (true or false), iterations, the position and orientation
    errors, the joints; every number as ``repr`` writes it (the shortest text that reads
    back exactly), compiled (``kernel.write_answer_rows``), without the GIL: written on
    the threads that solve, at a tenth of ``repr``'s cost.

    :return: (rows, str of one line per row, each ended by a newline)
    """
    from ik_node.core import kernel  # not at the top: the request client reads files too
    floats = np.ascontiguousarray(np.column_stack(
        (result.position_error, result.orientation_error, result.positions)), dtype=float)
    text = np.empty(len(floats) * kernel.row_bytes(floats.shape[1]), dtype=np.uint8)
    length = kernel.write_answer_rows(np.ascontiguousarray(result.converged, dtype=bool),
                                      np.ascontiguousarray(result.iterations, dtype=np.int64),
                                      floats.view(np.uint64), text)
    return len(floats), text[:length].tobytes().decode('ascii')


def batches(reader, size):
    rows = []
    for row in reader:
        if not row or not any(cell.strip() for cell in row):
            continue
        rows.append(row)
        if len(rows) == size:
            yield rows
            rows = []
    if rows:
        yield rows


def numbers(rows, width, path, first_line):
    array = np.empty((len(rows), width))
    for offset, row in enumerate(rows):
        values = [parse_decimal(cell) for cell in row]
        if len(values) == width and None not in values:
            array[offset] = values
            continue
        if len(values) == width and any(_is_nan_or_inf(cell) for cell in row):
            raise CommandError(f'{path}: data row {first_line + offset} is not finite: '
                               f'{shorten_text(",".join(row))}')
        raise CommandError(f'{path}: data row {first_line + offset} must hold {width} '
                           f'numbers (plain decimals), got {shorten(",".join(row))}')
    return array


def _is_nan_or_inf(cell):
    return cell.strip().lower().lstrip('+-') in ('nan', 'inf', 'infinity')
