"""MCAP records read in one pass with a bound on what they decompress to.

mcap's readers decompress each chunk to the size its header declares (zstd) or to whatever
its data unpacks to (lz4): a small file can ask for gigabytes. ``records(f, limit)`` walks a
file's records in file order (mcap's stream reader, the file's summary and index ignored) and
opens each chunk only after checking it: a known compression, a declared uncompressed size
and an actual one (zstd's frame header, lz4's bounded decompression) that fit in what is
left of ``limit``. ``messages(f, limit)`` gives (schema, channel, message) as mcap's
``iter_messages`` does, in file order.
"""

from __future__ import annotations

from drone_sim.errors import MicrlError

COMPRESSIONS = ('', 'zstd', 'lz4')
#: The largest bag file read (bytes), and the most its chunks may unpack to in all: a
#: demonstration of ten minutes at 100 Hz is about 10 MB.
MAX_BAG_BYTES = 256 * 2**20


class ChunkBoundError(MicrlError):
    """A chunk that would decompress past the bound, or in an unknown compression."""


def _unpacked_size(chunk, room: int) -> int:
    """Bytes ``chunk`` unpacks to, checked without unpacking more than ``room`` + 1."""
    if chunk.compression == '':
        return len(chunk.data)
    if chunk.compression == 'zstd':
        import zstandard

        size = zstandard.frame_content_size(chunk.data)
        return chunk.uncompressed_size if size < 0 else size   # -1: not in the header
    import lz4.frame

    data, total = chunk.data, 0
    while data and total <= room:          # every frame, as lz4.frame.decompress reads them
        d = lz4.frame.LZ4FrameDecompressor()
        while not d.eof and total <= room:     # 1 MiB at a time, each piece dropped
            piece = d.decompress(data, max_length=2**20)
            data = b''
            total += len(piece)
            if not piece and d.needs_input:
                return total                   # torn: mcap's reader will say so
        data = d.unused_data
    return total


def records(f, limit: int):
    """The records of the open MCAP file ``f``, chunks opened into theirs; ChunkBoundError
    when the chunks together would unpack to more than ``limit`` bytes."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    left = int(limit)
    for rec in StreamReader(f, emit_chunks=True).records:
        if not isinstance(rec, Chunk):
            yield rec
            continue
        if rec.compression not in COMPRESSIONS:
            raise ChunkBoundError(f'a chunk in compression {rec.compression!r} (this reader '
                                  f'knows {", ".join(repr(c) for c in COMPRESSIONS)})')
        declared = max(int(rec.uncompressed_size), _unpacked_size(rec, left))
        if declared > left:
            raise ChunkBoundError(f'a chunk unpacks to {declared} bytes or more, past the {limit} '
                                  'bytes this reader allows a bag in all')
        left -= declared
        yield from breakup_chunk(rec)


def messages(f, limit: int):
    """(schema or None, channel, message) of every message of ``f`` in file order
    (``records``); a message on a channel not yet defined is skipped."""
    from mcap.records import Channel, Message, Schema

    schemas, channels = {}, {}
    for rec in records(f, limit):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            channel = channels.get(rec.channel_id)
            if channel is not None:
                yield schemas.get(channel.schema_id), channel, rec
