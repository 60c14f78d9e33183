"""
Point clouds in: ``sensor_msgs/PointCloud2`` messages and files, as (N, 3) arrays.

Glue beside ``conversions.py`` and ``obstacles.py``, with no ROS import: a message is
read through its fields (``fields``, ``width``, ``height``, ``point_step``,
``row_step``, ``is_bigendian``, ``data``), so tests and the offline commands use the
same reader. x, y and z may be float32 or float64, at any offset and in any order,
organized (height > 1, rows padded to ``row_step``) or not. Every problem is a
``CloudError`` whose one line says what was wrong; nothing is read past what the header
promises.
"""

from pathlib import Path
import struct

from ik_node.core import kernel
from ik_node.core.cloud import MAX_CLOUD_POINTS
from ik_node.core.collision import CollisionError
from ik_node.core.limits import MAX_FILE_BYTES, MAX_GOAL_MAGNITUDE, shorten, shorten_text
import numpy as np

__all__ = ['CloudError', 'cloud_points', 'read_cloud_file', 'serialized_cloud']

# sensor_msgs/PointField datatypes and their sizes.
_FLOAT32, _FLOAT64 = 7, 8
_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, _FLOAT32: 4, _FLOAT64: 8}


class CloudError(CollisionError):
    """A point cloud that cannot be read: the message says what is wrong."""


def cloud_points(message):
    """
    Return the x, y, z of every point of a ``PointCloud2`` as (N, 3) float64.

    NaN points stay (the build skips them); points beyond ``MAX_GOAL_MAGNITUDE`` are
    refused, since no sensor sees that far.

    :raises CloudError: no x, y or z field, a field of another type, more than
        ``MAX_CLOUD_POINTS`` points, a ``point_step`` or ``row_step`` too short for the
        fields, or less data than the header promises
    """
    fields = {field.name: field for field in message.fields}
    missing = [name for name in 'xyz' if name not in fields]
    if missing:
        raise CloudError(f'PointCloud2 has no {", ".join(missing)} field (its fields: '
                         f'{shorten_text(", ".join(fields) or "none")})')
    width, height = int(message.width), int(message.height)
    point_step, row_step = int(message.point_step), int(message.row_step)
    count = width * height
    if count > MAX_CLOUD_POINTS:
        raise CloudError(f'PointCloud2 of {width} x {height} = {count} points; the limit '
                         f'is {MAX_CLOUD_POINTS} (downsample it at the camera)')
    formats, offsets, end = [], [], 0
    order = '>' if message.is_bigendian else '<'
    for name in 'xyz':
        field = fields[name]
        if field.datatype not in (_FLOAT32, _FLOAT64) or field.count not in (0, 1):
            raise CloudError(f'PointCloud2 field {name} has datatype {field.datatype} '
                             f'(count {field.count}); x, y and z must be one float32 (7) '
                             f'or float64 (8) each')
        formats.append(order + ('f4' if field.datatype == _FLOAT32 else 'f8'))
        offsets.append(int(field.offset))
        end = max(end, int(field.offset) + _SIZES[field.datatype])
    if point_step < end:
        raise CloudError(f'PointCloud2 point_step {point_step} is shorter than its x, y, z '
                         f'fields (they end at byte {end})')
    if height > 1 and row_step < width * point_step:
        raise CloudError(f'PointCloud2 row_step {row_step} is shorter than width x '
                         f'point_step = {width * point_step}')
    row_step = max(row_step, width * point_step)
    data = message.data
    size = len(data)
    needed = 0 if count == 0 else row_step * (height - 1) + width * point_step
    if size < needed:
        raise CloudError(f'PointCloud2 data holds {size} bytes; {width} x {height} points '
                         f'at point_step {point_step}, row_step {row_step} need {needed}')
    if count == 0:
        return np.zeros((0, 3))
    buffer = np.frombuffer(data, dtype=np.uint8, count=needed)
    # A strided view of each coordinate on the message's bytes: no copy until the kernel's.
    views = [np.ndarray((height, width), dtype=kind, buffer=buffer, offset=offset,
                        strides=(row_step, point_step)) for kind, offset in zip(formats, offsets)]
    if message.is_bigendian:  # the kernels read native byte order only
        views = [view.astype(view.dtype.newbyteorder('=')) for view in views]
    points = np.empty((count, 3))
    far = kernel.gather_points(*views, MAX_GOAL_MAGNITUDE, points)
    if far:
        raise _too_far(far, 'PointCloud2')
    return points


class _Serialized:
    """The fields of a PointCloud2 read from its CDR bytes, ``data`` a view, not a copy."""

    class _Field:
        def __init__(self, name, offset, datatype, count):
            self.name, self.offset, self.datatype, self.count = name, offset, datatype, count

    def __init__(self, raw):
        view = memoryview(raw)
        if len(view) < 4 or bytes(view[:2]) != b'\x00\x01':
            raise ValueError('not little-endian CDR')
        self._view, self._at = view[4:], 0
        self.stamp = (self._number('<i', 4), self._number('<I', 4))
        self.frame_id = self._string()
        self.height, self.width = self._number('<I', 4), self._number('<I', 4)
        self.fields = []
        for _ in range(self._number('<I', 4)):
            name = self._string()
            offset = self._number('<I', 4)
            datatype = self._number('<B', 1)
            self.fields.append(self._Field(name, offset, datatype, self._number('<I', 4)))
        self.is_bigendian = bool(self._number('<B', 1))
        self.point_step, self.row_step = self._number('<I', 4), self._number('<I', 4)
        size = self._number('<I', 4)
        if self._at + size > len(self._view):
            raise ValueError('data runs past the message')
        self.data = self._view[self._at:self._at + size]

    def _number(self, layout, size):
        self._at += -self._at % size  # CDR aligns each number to its size
        if self._at + size > len(self._view):
            raise ValueError('message ends early')
        value = struct.unpack_from(layout, self._view, self._at)[0]
        self._at += size
        return value

    def _string(self):
        length = self._number('<I', 4)
        if length < 1 or self._at + length > len(self._view):
            raise ValueError('bad string')
        text = bytes(self._view[self._at:self._at + length - 1]).decode('utf-8', 'replace')
        self._at += length
        return text


def serialized_cloud(raw):
    """
    Return (frame_id, stamp (sec, nanosec), message) of a serialized PointCloud2.

    Its fields are read straight from the CDR bytes and ``message.data`` is a view of
    them, never copied into a Python message (the conversion of a 300,000-point cloud
    holds the interpreter for milliseconds); ``cloud_points`` reads the message. One the
    reader does not follow is deserialized by rclpy instead.
    """
    try:
        message = _Serialized(raw)
        frame_id, stamp = message.frame_id, message.stamp
    except (ValueError, struct.error):
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import PointCloud2
        message = deserialize_message(raw, PointCloud2)
        frame_id = message.header.frame_id
        stamp = (message.header.stamp.sec, message.header.stamp.nanosec)
    return frame_id, stamp, message


def _checked(points, what):
    """Refuse points beyond any sensor's range; NaN and inf are left to be skipped."""
    with np.errstate(invalid='ignore'):
        far = np.abs(points) > MAX_GOAL_MAGNITUDE
    far &= np.isfinite(points)
    if np.any(far):
        raise _too_far(int(np.count_nonzero(far.any(axis=1))), what)
    return points


def _too_far(rows, what):
    """Return the refusal of a cloud with ``rows`` points beyond any sensor's range."""
    return CloudError(f'{what} has {rows} points beyond {MAX_GOAL_MAGNITUDE:g} m from the '
                      f'base: not a sensor cloud')


def read_cloud_file(path):
    """
    Read points (N, 3) from a PLY, PCD (ASCII or binary) or .npy (N x 3) file.

    :raises CloudError: unreadable, too large, of another format, or not N x 3 points
    """
    path = Path(path)
    name = shorten(str(path))
    try:
        if not path.is_file():
            raise CloudError(f'collision cloud file {name} is not a file')
        if path.stat().st_size > MAX_FILE_BYTES:
            raise CloudError(f'collision cloud file {name} is over {MAX_FILE_BYTES} bytes')
        suffix = path.suffix.lower()
        if suffix == '.npy':
            points = np.load(path, allow_pickle=False)
        elif suffix == '.pcd':
            points = _read_pcd(path.read_bytes(), name)
        elif suffix == '.ply':
            import trimesh
            loaded = trimesh.load(str(path), force=None)
            points = np.asarray(getattr(loaded, 'vertices', None))
        else:
            raise CloudError(f'collision cloud file {name}: .ply, .pcd or .npy, not '
                             f'{shorten(suffix or "no suffix")}')
    except CloudError:
        raise
    except Exception as error:  # noqa: B902 - any reader's failure is the file's problem
        raise CloudError(f'collision cloud file {name} cannot be read: '
                         f'{shorten_text(str(error), 200)}') from None
    if points.ndim != 2 or points.shape[1] != 3 or not np.issubdtype(points.dtype, np.number):
        raise CloudError(f'collision cloud file {name} must hold N x 3 points, got '
                         f'{points.shape} of {points.dtype}')
    if len(points) > MAX_CLOUD_POINTS:
        raise CloudError(f'collision cloud file {name} holds {len(points)} points; the limit '
                         f'is {MAX_CLOUD_POINTS}')
    return _checked(np.asarray(points, dtype=float), f'collision cloud file {name}')


def _read_pcd(data, name):
    """Read x, y, z of a PCD file (point cloud library's format), ASCII or binary."""
    header, position = {}, 0
    while True:
        end = data.find(b'\n', position)
        if end < 0:
            raise CloudError(f'PCD file {name} ends before its DATA line')
        line = data[position:end].decode('ascii', 'replace').strip()
        position = end + 1
        if not line or line.startswith('#'):
            continue
        key, _, value = line.partition(' ')
        header[key.upper()] = value.split()
        if key.upper() == 'DATA':
            break
    fields = header.get('FIELDS', [])
    if not all(axis in fields for axis in 'xyz'):
        raise CloudError(f'PCD file {name} has no x, y, z fields (fields: {fields})')
    sizes = [int(size) for size in header.get('SIZE', [])]
    types = header.get('TYPE', [])
    counts = [int(count) for count in header.get('COUNT', ['1'] * len(fields))]
    points = int(header.get('POINTS', [0])[0])
    if len(sizes) != len(fields) or len(types) != len(fields) or len(counts) != len(fields):
        raise CloudError(f'PCD file {name}: FIELDS, SIZE, TYPE and COUNT disagree')
    if points > MAX_CLOUD_POINTS:
        raise CloudError(f'PCD file {name} holds {points} points; the limit is '
                         f'{MAX_CLOUD_POINTS}')
    kind = header['DATA'][0].lower()
    columns = [sum(counts[:fields.index(axis)]) for axis in 'xyz']
    if kind == 'ascii':
        rows = np.loadtxt(data[position:].decode('ascii', 'replace').splitlines(),
                          ndmin=2, max_rows=points)
        return rows[:, columns]
    if kind != 'binary':
        raise CloudError(f'PCD file {name} is DATA {kind}; ASCII or binary are read')
    names, formats, offsets, offset = [], [], [], 0
    for field, size, type_, count in zip(fields, sizes, types, counts):
        if field in ('x', 'y', 'z'):
            names.append(field)
            formats.append('<' + {'F': 'f', 'I': 'i', 'U': 'u'}[type_.upper()] + str(size))
            offsets.append(offset)
        offset += size * count
    layout = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                       'itemsize': offset})
    if len(data) - position < points * offset:
        raise CloudError(f'PCD file {name} holds less data than its {points} points need')
    rows = np.frombuffer(data, dtype=layout, count=points, offset=position)
    return np.column_stack([rows['x'], rows['y'], rows['z']]).astype(float)
