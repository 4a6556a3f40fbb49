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
already allocated, takes a copy in at ~12 GB/s. The receiver hands each
request a region of the area (the request's ``"reply_at"``: [offset, length])
and the reply's large arrays go there; the receiver decides when the region
is free again (the pool: when the last array viewing it is collected), so it
reads them in place and nothing is overwritten under it.

The sender may also build an array in place, in ``BulkArea.reply_region()``
(the worker writes each rollout's frames there as they are simulated), and
``write_message`` then sends only its offset. Measured in the worker at 256 px
(docs/measurements.md): holding a chunk's 24 rollouts (26 MB of phyre's
arrays) and copying them in at the reply left it at 0.85x the plain phyre
loop; one copy per rollout as it comes, while its frames are in cache, at 0.90x.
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
    """A file in shared memory that sender and receiver both map (both
    writable: the receiver's arrays view it in place).

    Args:
        path: the file, made by ``create``.
    """

    def __init__(self, path):
        self._file = open(path, "r+b")
        size = os.fstat(self._file.fileno()).st_size
        self._map = mmap.mmap(self._file.fileno(), size, access=mmap.ACCESS_WRITE)
        self.bytes = np.frombuffer(self._map, np.uint8)
        self._region = None

    @staticmethod
    def create(path, size):
        with open(path, "wb") as stream:
            stream.truncate(size)

    def use(self, region):
        """The sender's next reply goes to ``region`` ([offset, length], from
        the request), or inline where it is None."""
        if region is not None:
            offset, length = int(region[0]), int(region[1])
            if offset < 0 or length < 0 or offset + length > len(self.bytes):
                raise ProtocolError("reply region %r is outside the bulk area" % (region,))
            region = (offset, length)
        self._region = region

    def reply_region(self):
        """(offset, uint8 view) of the region the next reply goes to, for the
        sender to build arrays in, or None."""
        if self._region is None:
            return None
        start, length = self._region
        return start, self.bytes[start:start + length]

    def offset_of(self, array, start=0, stop=None):
        """The offset of a contiguous, non-empty ``array`` that lies within
        [start, stop) of the area, else None."""
        stop = len(self.bytes) if stop is None else stop
        if not array.flags["C_CONTIGUOUS"] or array.size == 0:
            return None
        offset = array.__array_interface__["data"][0] - self.bytes.__array_interface__["data"][0]
        return offset if start <= offset and offset + array.nbytes <= stop else None

    def view(self, offset, dtype, shape):
        """The array at ``offset``, in place (no copy)."""
        dtype = np.dtype(dtype)
        if dtype.hasobject:
            raise ProtocolError("object arrays cannot travel (no pickles)")
        shape = tuple(int(n) for n in shape)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if offset < 0 or offset + nbytes > len(self.bytes):
            raise ProtocolError("bulk array at %d (%d bytes) is outside the area"
                                % (offset, nbytes))
        return self.bytes[offset:offset + nbytes].view(dtype).reshape(shape)

    def close(self):
        self.bytes = None
        try:
            self._map.close()
        except (BufferError, ValueError):
            pass  # a view is still alive; the mapping goes when the last one does
        self._file.close()


def write_message(stream, header, arrays=None, bulk=None):
    """Write one message and flush.

    Args:
        stream: a binary file object.
        header: a JSON-serialisable dict (must not use the keys "arrays", "bulk").
        arrays: optional dict name -> numpy array.
        bulk: a BulkArea whose ``reply_region()`` this reply may use: arrays
            already built in it go by offset, others of at least BULK_BYTES
            are copied into the rest of it, and what does not fit (or all,
            where there is no region) goes inline.
    """
    header = dict(header)
    header["bulk"] = {}
    queued = [(name, _sendable(value)) for name, value in (arrays or {}).items()]
    inline = []
    region = None if bulk is None else bulk.reply_region()
    if region is None:
        inline = queued
    else:
        start, stop = region[0], region[0] + len(region[1])
        cursor, to_copy = start, []
        for name, array in queued:
            offset = bulk.offset_of(array, start, stop)
            if offset is not None:  # built in place: nothing to copy
                header["bulk"][name] = [offset, array.dtype.str, list(array.shape)]
                cursor = max(cursor, offset + array.nbytes)
            else:
                to_copy.append((name, array))
        for name, array in to_copy:
            cursor = -(-cursor // _ALIGN) * _ALIGN
            if array.nbytes >= BULK_BYTES and cursor + array.nbytes <= stop:
                bulk.bytes[cursor:cursor + array.nbytes] = _data(array)
                header["bulk"][name] = [cursor, array.dtype.str, list(array.shape)]
                cursor += array.nbytes
            else:
                inline.append((name, array))
        bulk.use(None)  # the region is the receiver's again
    header["arrays"] = [item[0] for item in inline]
    encoded = json.dumps(header).encode("utf-8")
    stream.write(_LENGTH.pack(len(encoded)) + encoded)
    for _, array in inline:
        npy_header = _npy_header(array.dtype, array.shape)
        stream.write(_LENGTH.pack(len(npy_header) + array.nbytes) + npy_header)
        stream.write(_data(array))
    stream.flush()


def read_message(stream, bulk=None):
    """Read one message; returns (header dict, dict name -> array).

    ``bulk`` is the BulkArea the sender writes large arrays into; those come
    back as views of it, valid while their region is not handed out again
    (the caller's to decide; see ``SimulatorPool``)."""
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
            arrays[name] = bulk.view(int(offset), str(dtype), shape)
        except (TypeError, ValueError) as error:
            raise ProtocolError("bulk array %r is not [offset, dtype, shape]: %s" % (name, error))
    return header, arrays
