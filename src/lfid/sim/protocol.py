"""The framed wire protocol between the main process and the simulator workers.

This one file is imported by both sides: by the pool (Python 3.11, numpy 2) as
``lfid.sim.protocol`` and by the worker (Python 3.9, numpy 1.23) as a sibling
module next to ``worker.py``. It must therefore stay Python 3.9 syntax and use
only the standard library and numpy.

A message is::

    u64 header_length | header (UTF-8 JSON) | for each inline array: u64 length | .npy bytes

The header is a JSON object. Its ``"arrays"`` key lists the names of the inline
arrays that follow, in order; its ``"bulk"`` key maps names to (offset, length)
of ``.npy`` bytes in a BulkArea. Arrays are always ``.npy`` data (never
pickles), which both numpy versions read and write.

Why a BulkArea: a rollout is ~1 MB of frames per action. Through a pipe that
costs two copies and a read per 64 KiB (~1 GB/s); into a fresh tmpfs file ~3
GB/s. A shared-memory file that both processes keep mapped, whose pages are
already allocated, takes a copy in at ~12 GB/s and out at ~11 GB/s. The sender
alternates between the area's two halves, one per reply; the receiver copies a
reply out before it sends the request whose reply could reuse that half, so
with at most two requests outstanding per worker no half is overwritten early.
"""

import io
import json
import mmap
import os
import struct

import numpy as np

_LENGTH = struct.Struct("<Q")
# Refuse absurd frames instead of trying to allocate them (a corrupted stream).
# The status of a truncated rollout that had not solved by its last frame
# (PHYRE's own are -1 unsolved, 0 invalid, 1 solved).
UNKNOWN_STATUS = 2
MAX_FRAME_BYTES = 1 << 36
BULK_BYTES = 1 << 20
_ALIGN = 64


class ProtocolError(RuntimeError):
    """The byte stream does not hold a well-formed message."""


class StreamClosed(ProtocolError):
    """The peer closed the stream (EOF) before a complete message arrived."""


def _read_exact(stream, n):
    """n bytes into one writable buffer (read straight into it: no joins)."""
    buffer = bytearray(n)
    view = memoryview(buffer)
    filled = 0
    while filled < n:
        got = stream.readinto(view[filled:])
        if not got:
            raise StreamClosed("stream closed with %d of %d bytes unread" % (n - filled, n))
        filled += got
    return buffer


def _read_frame(stream):
    (length,) = _LENGTH.unpack(bytes(_read_exact(stream, _LENGTH.size)))
    if length > MAX_FRAME_BYTES:
        raise ProtocolError("frame of %d bytes is larger than the limit" % length)
    return _read_exact(stream, length)


def _as_pieces(value):
    """An array, or a list of arrays to be joined along axis 0 on the wire
    (so that the sender never concatenates): (pieces, dtype, shape)."""
    pieces = [np.ascontiguousarray(p) for p in (value if isinstance(value, list) else [value])]
    if not pieces:
        raise ProtocolError("an array given as pieces needs at least one piece")
    first = pieces[0]
    if first.dtype.hasobject:
        raise ProtocolError("object arrays cannot travel (no pickles)")
    if len(pieces) == 1:
        return pieces, first.dtype, first.shape
    for piece in pieces:
        if piece.dtype != first.dtype or piece.shape[1:] != first.shape[1:]:
            raise ProtocolError("pieces of one array must share dtype and trailing shape")
    return pieces, first.dtype, (sum(len(p) for p in pieces),) + first.shape[1:]


def _npy_header(dtype, shape):
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                 "shape": tuple(shape)})
    return buffer.getvalue()


def _data(piece):
    return memoryview(piece.reshape(-1).view(np.uint8))


def array_to_bytes(value):
    pieces, dtype, shape = _as_pieces(value)
    return _npy_header(dtype, shape) + b"".join(_data(p).tobytes() for p in pieces)


def bytes_to_array(data):
    """Parse .npy bytes; the array is a view of ``data`` (no copy)."""
    header = io.BytesIO(bytes(data[:4096]))
    try:
        version = np.lib.format.read_magic(header)
        if version == (1, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(header)
        else:
            shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(header)
    except ValueError as error:
        raise ProtocolError("array frame is not .npy data: %s" % error)
    if dtype.hasobject:
        raise ProtocolError("object arrays cannot travel (no pickles)")
    count = int(np.prod(shape)) if shape else 1
    array = np.frombuffer(data, dtype=dtype, count=count, offset=header.tell())
    return array.reshape(shape, order="F" if fortran_order else "C")


class BulkArea(object):
    """A file in shared memory that sender and receiver both map.

    Args:
        path: the file; its size (set by ``create``) is split into two halves.
        writable: True on the sending side.
    """

    def __init__(self, path, writable):
        self._file = open(path, "r+b" if writable else "rb")
        size = os.fstat(self._file.fileno()).st_size
        self._map = mmap.mmap(self._file.fileno(), size,
                              access=mmap.ACCESS_WRITE if writable else mmap.ACCESS_READ)
        self.half = size // 2
        self._next_half = 0

    @staticmethod
    def create(path, size):
        with open(path, "wb") as stream:
            stream.truncate(size)

    def next_half(self):
        """(start, stop) of the half the next reply uses."""
        start = self._next_half * self.half
        self._next_half ^= 1
        return start, start + self.half

    def write(self, offset, parts):
        for part in parts:
            self._map[offset:offset + len(part)] = part
            offset += len(part)

    def read_array(self, offset, length, empty=None):
        """A copy of the .npy array at [offset, offset + length), into
        ``empty(shape, dtype)`` where given (else a new array)."""
        source = bytes_to_array(memoryview(self._map)[offset:offset + length])
        if empty is None:
            return np.array(source)
        out = empty(source.shape, source.dtype)
        np.copyto(out, source)
        return out

    def close(self):
        try:
            self._map.close()
        except (BufferError, ValueError):
            pass  # a view is still alive; the mapping goes with the process
        self._file.close()


def write_message(stream, header, arrays=None, bulk=None):
    """Write one message and flush.

    Args:
        stream: a binary file object.
        header: a JSON-serialisable dict (must not use the keys "arrays", "bulk").
        arrays: optional dict name -> numpy array, or name -> list of arrays
            joined along axis 0.
        bulk: a writable BulkArea for arrays of at least BULK_BYTES (those that
            do not fit in its free half go inline).
    """
    header = dict(header)
    inline = []
    header["bulk"] = {}
    cursor, stop = bulk.next_half() if bulk is not None else (0, 0)
    for name, value in (arrays or {}).items():
        pieces, dtype, shape = _as_pieces(value)
        nbytes = sum(p.nbytes for p in pieces)
        npy_header = _npy_header(dtype, shape)
        length = len(npy_header) + nbytes
        if bulk is not None and nbytes >= BULK_BYTES and cursor + length <= stop:
            bulk.write(cursor, [npy_header] + [_data(p) for p in pieces])
            header["bulk"][name] = [cursor, length]
            cursor += -(-length // _ALIGN) * _ALIGN
        else:
            inline.append((name, pieces, dtype, shape, nbytes))
    header["arrays"] = [item[0] for item in inline]
    encoded = json.dumps(header).encode("utf-8")
    stream.write(_LENGTH.pack(len(encoded)) + encoded)
    for _, pieces, dtype, shape, nbytes in inline:
        npy_header = _npy_header(dtype, shape)
        stream.write(_LENGTH.pack(len(npy_header) + nbytes) + npy_header)
        for piece in pieces:
            stream.write(_data(piece))
    stream.flush()


def read_message(stream, bulk=None, empty=None):
    """Read one message; returns (header dict, dict name -> array).

    ``bulk`` is the BulkArea the sender writes large arrays into; they are
    copied out before this returns, into arrays from ``empty(shape, dtype)``
    where given (the pool's recycled buffers)."""
    try:
        header = json.loads(bytes(_read_frame(stream)).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as error:
        raise ProtocolError("message header is not JSON: %s" % error)
    if (not isinstance(header, dict) or not isinstance(header.get("arrays"), list)
            or not isinstance(header.get("bulk", {}), dict)):
        raise ProtocolError("message header is not a JSON object with an 'arrays' list")
    arrays = {}
    for name in header.pop("arrays"):
        arrays[name] = bytes_to_array(_read_frame(stream))
    for name, (offset, length) in header.pop("bulk", {}).items():
        if bulk is None:
            raise ProtocolError("message refers to a bulk area, but there is none")
        arrays[name] = bulk.read_array(offset, length, empty)
    return header, arrays
