"""The framed wire protocol between the main process and the simulator workers.

This one file is imported by both sides: by the pool (Python 3.11, numpy 2) as
``lfid.sim.protocol`` and by the worker (Python 3.9, numpy 1.23) as a sibling
module next to ``worker.py``. It must therefore stay Python 3.9 syntax and use
only the standard library and numpy.

A message is::

    u64 header_length | header (UTF-8 JSON) | for each array: u64 length | .npy bytes

The header is a JSON object; its ``"arrays"`` key lists the names of the arrays
that follow, in order. Arrays travel as ``.npy`` bytes (never pickles), which
both numpy versions read and write.
"""

import io
import json
import struct

import numpy as np

_LENGTH = struct.Struct("<Q")
# Refuse absurd frames instead of trying to allocate them (a corrupted stream).
MAX_FRAME_BYTES = 1 << 36


class ProtocolError(RuntimeError):
    """The byte stream does not hold a well-formed message."""


class StreamClosed(ProtocolError):
    """The peer closed the stream (EOF) before a complete message arrived."""


def _read_exact(stream, n):
    chunks = []
    remaining = n
    while remaining:
        chunk = stream.read(remaining)
        if not chunk:
            raise StreamClosed("stream closed with %d of %d bytes unread" % (remaining, n))
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)


def _read_frame(stream):
    (length,) = _LENGTH.unpack(_read_exact(stream, _LENGTH.size))
    if length > MAX_FRAME_BYTES:
        raise ProtocolError("frame of %d bytes is larger than the limit" % length)
    return _read_exact(stream, length)


def array_to_bytes(array):
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def bytes_to_array(data):
    return np.load(io.BytesIO(data), allow_pickle=False)


def write_message(stream, header, arrays=None):
    """Write one message and flush.

    Args:
        stream: a binary file object.
        header: a JSON-serialisable dict (must not use the key ``"arrays"``).
        arrays: optional dict name -> numpy array.
    """
    arrays = arrays or {}
    header = dict(header)
    header["arrays"] = list(arrays)
    encoded = json.dumps(header).encode("utf-8")
    parts = [_LENGTH.pack(len(encoded)), encoded]
    for name in header["arrays"]:
        data = array_to_bytes(arrays[name])
        parts.append(_LENGTH.pack(len(data)))
        parts.append(data)
    stream.write(b"".join(parts))
    stream.flush()


def read_message(stream):
    """Read one message; returns (header dict, dict name -> array)."""
    try:
        header = json.loads(_read_frame(stream).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as error:
        raise ProtocolError("message header is not JSON: %s" % error)
    if not isinstance(header, dict) or not isinstance(header.get("arrays"), list):
        raise ProtocolError("message header is not a JSON object with an 'arrays' list")
    arrays = {}
    for name in header.pop("arrays"):
        arrays[name] = bytes_to_array(_read_frame(stream))
    return header, arrays
