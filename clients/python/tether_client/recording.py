"""Reads tetherd recordings: length-delimited tether.v1.LogRecord messages
(a base-128 varint size, then the serialized record; the first is a header).
"""

from ._stubs import recording_pb2


def _read_varint(data, pos):
    result = 0
    shift = 0
    while True:
        if pos >= len(data):
            raise ValueError(f"truncated size varint at byte {pos}")
        b = data[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise ValueError(f"size varint too long at byte {pos}")


def read_recording(path):
    """Yields every LogRecord of the file at `path`, in order.

    Raises ValueError naming the byte offset of a truncated record."""
    with open(path, "rb") as f:
        data = f.read()
    pos = 0
    while pos < len(data):
        start = pos
        size, pos = _read_varint(data, pos)
        if pos + size > len(data):
            raise ValueError(f"{path}: truncated record at byte {start}")
        record = recording_pb2.LogRecord()
        record.ParseFromString(data[pos:pos + size])
        pos += size
        yield record
