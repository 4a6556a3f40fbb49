"""The framed wire protocol between the main process and the simulator workers.

This one file is imported by both sides: by the pool (Python 3.11, numpy 2) as
``lfid.sim.protocol`` and by the worker (Python 3.9, numpy 1.23) as a sibling
module next to ``worker.py``. It must therefore stay Python 3.9 syntax and use
only the standard library and numpy.

A message is::

    u64 header_length | header (UTF-8 JSON) | for each inline array: u64 length | .npy bytes

The header is a JSON object. Its ``"arrays"`` key lists the names of the inline
arrays that follow, in order; its ``"bulk"`` key maps names to [offset, dtype,
shape] of raw array bytes in a BulkArea. Inline arrays are ``.npy`` data (never
pickles), which both numpy versions read and write.

Why a BulkArea: a rollout is ~1 MB of frames per action. Through a pipe that
costs two copies and a read per 64 KiB (~1 GB/s); into a fresh tmpfs file ~3
GB/s. A shared-memory file that both processes keep mapped, whose pages are
already allocated, takes a copy in at ~12 GB/s and out at ~11 GB/s. The sender
alternates between the area's two halves, one per reply; the receiver copies a
reply out before it sends the request whose reply could reuse that half, so
with at most two requests outstanding per worker no half is overwritten early.

The sender may also build an array in place, in ``BulkArea.reply_region()``
(the worker writes each rollout's frames there as they are simulated), and
``write_message`` then sends only its offset. Measured in the worker at 256 px
(``benchmarks/bench_simulator.py``): holding a chunk's 24 rollouts (26 MB of
phyre's arrays) until the reply and copying them in then cost ~10 % of its
simulation rate; one copy per rollout, while its frames are still in cache
and before phyre's array is freed, costs about a third of that.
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


def _sendable(value):
    """A C-contiguous array that can travel (no object arrays: no pickles)."""
    array = np.ascontiguousarray(value)
    if array.dtype.hasobject:
        raise ProtocolError("object arrays cannot travel (no pickles)")
    return array


def _npy_header(dtype, shape):
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                 "shape": tuple(shape)})
    return buffer.getvalue()


def _data(piece):
    return memoryview(piece.reshape(-1).view(np.uint8))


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
        self._bytes = np.frombuffer(self._map, np.uint8)  # read-only where the map is
        self.half = size // 2
        self._next_half = 0

    @staticmethod
    def create(path, size):
        with open(path, "wb") as stream:
            stream.truncate(size)

    def reply_region(self):
        """(offset, uint8 view) of the half the next reply uses, for the
        sender to build arrays in; ``write_message`` then moves to the other."""
        start = self._next_half * self.half
        return start, self._bytes[start:start + self.half]

    def offset_of(self, array):
        """The offset of a contiguous ``array`` that lies in the next reply's
        half, else None."""
        start, region = self.reply_region()
        if not array.flags["C_CONTIGUOUS"] or array.size == 0:
            return None
        begin = array.__array_interface__["data"][0] - region.__array_interface__["data"][0]
        if 0 <= begin and begin + array.nbytes <= len(region):
            return start + begin
        return None

    def _finish_reply(self):
        self._next_half ^= 1

    def write(self, offset, array):
        self._bytes[offset:offset + array.nbytes] = _data(array)

    def read_array(self, offset, dtype, shape, empty=None):
        """A copy of the array at ``offset``, into ``empty(shape, dtype)``
        where given (else a new array)."""
        dtype = np.dtype(str(dtype))
        if dtype.hasobject:
            raise ProtocolError("object arrays cannot travel (no pickles)")
        shape = tuple(int(n) for n in shape)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if offset < 0 or offset + nbytes > len(self._bytes):
            raise ProtocolError("bulk array at %d (%d bytes) is outside the area" % (offset, nbytes))
        source = self._bytes[offset:offset + nbytes].view(dtype).reshape(shape)
        out = np.empty(shape, dtype) if empty is None else empty(shape, dtype)
        np.copyto(out, source)
        return out

    def close(self):
        self._bytes = None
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
        arrays: optional dict name -> numpy array.
        bulk: a writable BulkArea. Arrays already built in its
            ``reply_region()`` go by offset; others of at least BULK_BYTES are
            copied into the rest of that half; what does not fit goes inline.
    """
    header = dict(header)
    header["bulk"] = {}
    queued = [(name, _sendable(value)) for name, value in (arrays or {}).items()]
    inline = []
    if bulk is None:
        inline = queued
    else:
        start, region = bulk.reply_region()
        stop = start + len(region)
        cursor, to_copy = start, []
        for name, array in queued:
            offset = bulk.offset_of(array)
            if offset is not None:  # built in place: nothing to copy
                header["bulk"][name] = [offset, array.dtype.str, list(array.shape)]
                cursor = max(cursor, offset + array.nbytes)
            else:
                to_copy.append((name, array))
        for name, array in to_copy:
            cursor = -(-cursor // _ALIGN) * _ALIGN
            if array.nbytes >= BULK_BYTES and cursor + array.nbytes <= stop:
                bulk.write(cursor, array)
                header["bulk"][name] = [cursor, array.dtype.str, list(array.shape)]
                cursor += array.nbytes
            else:
                inline.append((name, array))
        bulk._finish_reply()
    header["arrays"] = [item[0] for item in inline]
    encoded = json.dumps(header).encode("utf-8")
    stream.write(_LENGTH.pack(len(encoded)) + encoded)
    for _, array in inline:
        npy_header = _npy_header(array.dtype, array.shape)
        stream.write(_LENGTH.pack(len(npy_header) + array.nbytes) + npy_header)
        stream.write(_data(array))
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
    for name, place in header.pop("bulk", {}).items():
        if bulk is None:
            raise ProtocolError("message refers to a bulk area, but there is none")
        try:
            offset, dtype, shape = place
            arrays[name] = bulk.read_array(int(offset), dtype, shape, empty)
        except (TypeError, ValueError) as error:
            raise ProtocolError("bulk array %r is not [offset, dtype, shape]: %s" % (name, error))
    return header, arrays
