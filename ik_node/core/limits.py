"""
The input limits every face of ik_node enforces, and the helpers that enforce them.

Each limit is far above what a real robot needs and far below what would let one
message, file or parameter exhaust the machine: a 100-joint chain and a 50 MB URDF with
meshes inlined are served; a 10^6-link chain, a goal at 1e300 m or /dev/zero are refused
with one line that names them. The README lists these numbers.
"""

import os
import re
import stat

__all__ = ['MAX_BATCH_SIZE', 'MAX_ECHO', 'MAX_FILE_BYTES', 'MAX_GOAL_MAGNITUDE', 'MAX_JOINTS',
           'MAX_PATH_POINTS', 'parse_decimal', 'read_bytes_file', 'read_text_file', 'shorten',
           'shorten_text']

#: Largest URDF or parameter file read, and the longest robot_description, in bytes.
MAX_FILE_BYTES = 100_000_000
#: Most movable joints in one chain (and entries in a planar chain's arrays).
MAX_JOINTS = 1000
#: Largest absolute goal coordinate, link length or URDF origin offset, in [m]. Squared
#: errors of such numbers stay far from overflow (1e12), and no arm is a thousand km long.
MAX_GOAL_MAGNITUDE = 1e6
#: Longest echo of an input value inside an error message, in characters.
MAX_ECHO = 120
#: Most goals solved in one batch by the offline command (its memory is about 1 kB a goal).
MAX_BATCH_SIZE = 100_000
#: Most points in one Cartesian path, after interpolation at ``max_step`` (500 m of tool
#: path at 5 mm; a trajectory of 10^5 points is a few MB).
MAX_PATH_POINTS = 100_000

# A decimal number as URDF and CSV files write it. Python's float() also takes '1_2e-1',
# 'nan', 'infinity' and non-ASCII digits, none of which a goal or an origin should be.
_DECIMAL = re.compile(r'[ \t]*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?[ \t]*', re.ASCII)


def parse_decimal(text):
    """
    Return the float a plain decimal number means, or None for anything else.

    :param text: str such as '1.5', '-2e-3' or ' .5 '
    :return: float, or None when ``text`` is not a plain decimal number
    """
    return float(text) if _DECIMAL.fullmatch(text) else None


def shorten(value, limit=MAX_ECHO):
    """
    Return ``repr(value)``, cut to ``limit`` characters with the full length said.

    :param value: anything; strings are quoted as ``repr`` quotes them
    :param limit: longest text returned before the length note
    :return: str
    """
    return shorten_text(repr(value), limit)


def shorten_text(text, limit=MAX_ECHO):
    """
    Return ``text`` unquoted, cut to ``limit`` characters with the full length said.

    :param text: str
    :param limit: longest text returned before the length note
    :return: str
    """
    if len(text) <= limit:
        return text
    return f'{text[:limit]}... ({len(text)} characters)'


def read_bytes_file(path, what, error_type, limit=MAX_FILE_BYTES):
    """
    Read a regular file of at most ``limit`` bytes.

    Opened without blocking, so a FIFO cannot hang the caller, and read with a bound,
    so /dev/zero cannot fill memory.

    :param path: file path
    :param what: what the file is, for the error message ("URDF file")
    :param error_type: the ``IKError`` subclass to raise
    :param limit: largest size accepted, in bytes
    :return: the file's bytes
    :raises error_type: not a regular file, unreadable, or too large
    """
    name = shorten(str(path))
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as error:
        raise error_type(f'cannot read {what} {name}: {error.strerror}') from None
    if not stat.S_ISREG(os.fstat(descriptor).st_mode):
        os.close(descriptor)
        raise error_type(f'{what} {name} is not a regular file')
    with os.fdopen(descriptor, 'rb') as stream:
        try:
            data = stream.read(limit + 1)
        except OSError as error:
            raise error_type(f'cannot read {what} {name}: {error.strerror}') from None
    if len(data) > limit:
        raise error_type(f'{what} {name} is larger than the limit of {limit} bytes')
    return data


def read_text_file(path, what, error_type, limit=MAX_FILE_BYTES):
    """
    Read a regular UTF-8 file of at most ``limit`` bytes (``read_bytes_file``).

    :param path: file path
    :param what: what the file is, for the error message ("URDF file")
    :param error_type: the ``IKError`` subclass to raise
    :param limit: largest size accepted, in bytes
    :return: the file's text (a leading UTF-8 byte order mark removed)
    :raises error_type: not a regular file, unreadable, too large, or not UTF-8
    """
    name = shorten(str(path))
    data = read_bytes_file(path, what, error_type, limit)
    try:
        return data.decode('utf-8-sig')
    except UnicodeDecodeError as error:
        raise error_type(f'{what} {name} is not UTF-8 text ({error.reason} at byte '
                         f'{error.start})') from None
