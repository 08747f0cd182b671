"""rosbag2 bags (MCAP storage, metadata version 9) written with the `mcap` library, and their repair.

`rosbags` reads these bags; we write with `mcap` because it offers what rosbags' writer does not: lz4 as
well as zstd chunk compression, and a public ``flush()`` that closes the current chunk, so a recorder can
put everything on disk at least once a second. ``reindex`` is rosbag2's answer to a recording cut short
(SIGKILL, power loss, full disk): it keeps every complete chunk and writes the summary and metadata.yaml.
"""
from __future__ import annotations

import argparse
import errno
import io
import os
import struct
import sys
import time
from pathlib import Path
from typing import BinaryIO

import yaml
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    McapRecord,
    Message,
    MessageIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_typestore

COMPRESSIONS = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}
FLUSH_SECONDS = 1.0  # a crash loses at most about this much of every topic
CHUNK_BYTES = 1 << 20


class BagWriter:
    """Writes one MCAP file and, on ``close``, metadata.yaml; ``folder`` must not exist yet."""

    def __init__(self, folder: Path, compression: str = 'zstd', flush_seconds: float = FLUSH_SECONDS):
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression: {compression!r} is not one of {", ".join(COMPRESSIONS)}')
        self.folder = Path(folder)
        self.folder.mkdir(parents=True)
        self.compression = compression
        self.path = self.folder / f'{self.folder.name}_0.mcap'
        self.stream = self.path.open('xb')
        self.writer = Writer(self.stream, chunk_size=CHUNK_BYTES, compression=COMPRESSIONS[compression])
        self.writer.start(profile='ros2', library='particle_sim')
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.schemas: dict[str, int] = {}
        self.flush_seconds = flush_seconds
        self.last_flush = time.monotonic()

    def add_topic(self, topic: str, msgtype: str, offered_qos: list[Qos]) -> int:
        """Register a topic ('pkg/msg/Type'); returns the channel id for ``write``."""
        if msgtype not in self.schemas:
            definition, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self.schemas[msgtype] = self.writer.register_schema(msgtype, 'ros2msg', definition.encode())
        qos_text = yaml.safe_dump(dump_qos_v9(offered_qos), default_flow_style=False).strip() if offered_qos else ''
        return self.writer.register_channel(topic, 'cdr', self.schemas[msgtype],
                                            metadata={'offered_qos_profiles': qos_text})

    def write(self, channel: int, stamp_ns: int, data: bytes):
        self.writer.add_message(channel, log_time=stamp_ns, data=data, publish_time=stamp_ns)
        if time.monotonic() - self.last_flush >= self.flush_seconds:
            self.flush()

    def flush(self):
        """Close the current chunk and hand everything to the operating system."""
        self.writer.flush()
        self.last_flush = time.monotonic()

    def close(self):
        """Finish the MCAP (summary, footer) and write metadata.yaml."""
        self.writer.finish()
        self.stream.close()
        write_metadata(self.folder)


def write_metadata(folder: Path) -> dict:
    """metadata.yaml (rosbag2 version 9) from the summary of the folder's MCAP files; returns its counts."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    topics: dict = {}
    files: list = []
    total = 0
    start: int | None = None
    end: int | None = None
    for path in sorted(Path(folder).glob('*.mcap')):
        with path.open('rb') as stream:
            summary = make_reader(stream).get_summary() or scanned_summary(stream)
        stats = summary.statistics
        count = stats.message_count if stats else 0
        f_start, f_end = (stats.message_start_time, stats.message_end_time) if stats and count else (0, 0)
        files.append({'path': path.name, 'starting_time': {'nanoseconds_since_epoch': f_start},
                      'duration': {'nanoseconds': f_end - f_start}, 'message_count': count})
        compression = {index.compression for index in summary.chunk_indexes} - {''}
        for channel in summary.channels.values():
            msgtype = summary.schemas[channel.schema_id].name
            entry = topics.setdefault(channel.topic, {
                'topic_metadata': {'name': channel.topic, 'type': msgtype, 'serialization_format': 'cdr',
                                   'offered_qos_profiles': dump_qos_v9(parse_qos(
                                       channel.metadata.get('offered_qos_profiles', '') or [])),
                                   'type_description_hash': typestore.hash_rihs01(msgtype)},
                'message_count': 0})
            entry['message_count'] += stats.channel_message_counts.get(channel.id, 0) if stats else 0
        total += count
        if count:
            start = f_start if start is None else min(start, f_start)
            end = f_end if end is None else max(end, f_end)
    info = {'version': 9, 'storage_identifier': 'mcap', 'relative_file_paths': [f['path'] for f in files],
            'duration': {'nanoseconds': (end - start) if start is not None and end is not None else 0},
            'starting_time': {'nanoseconds_since_epoch': start or 0}, 'message_count': total,
            'topics_with_message_count': list(topics.values()), 'compression_format': '', 'compression_mode': '',
            'files': files, 'custom_data': {'chunk_compression': ','.join(sorted(compression)) or 'none'},
            'ros_distro': 'jazzy'}
    temporary = Path(folder) / 'metadata.yaml.tmp'
    text = yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False)
    try:
        temporary.write_text(text)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise OSError(error.errno, f'{folder}: cannot write metadata.yaml ({len(text)} bytes: {error.strerror}); the '
                      'MCAP files are repaired: free that much room and run reindex again') from None
    temporary.replace(Path(folder) / 'metadata.yaml')
    return {t['topic_metadata']['name']: t['message_count'] for t in topics.values()}


def scanned_summary(stream: BinaryIO) -> Summary:
    """The summary of an MCAP that has none (a full disk left room for its footer only), from its records."""
    summary = Summary()
    counts: dict[int, int] = {}
    times: list[int] = []
    stream.seek(0)
    for record in StreamReader(stream, skip_magic=False, emit_chunks=True).records:
        for item in breakup_chunk(record) if isinstance(record, Chunk) else [record]:
            if isinstance(item, Schema):
                summary.schemas[item.id] = item
            elif isinstance(item, Channel):
                summary.channels[item.id] = item
            elif isinstance(item, Message):
                counts[item.channel_id] = counts.get(item.channel_id, 0) + 1
                times.append(item.log_time)
        if isinstance(record, Chunk):
            summary.chunk_indexes.append(ChunkIndex(
                chunk_length=0, chunk_start_offset=0, compression=record.compression, compressed_size=0,
                message_end_time=record.message_end_time, message_index_length=0, message_index_offsets={},
                message_start_time=record.message_start_time, uncompressed_size=record.uncompressed_size))
    summary.statistics = Statistics(
        attachment_count=0, channel_count=len(summary.channels), channel_message_counts=counts,
        chunk_count=len(summary.chunk_indexes), message_count=sum(counts.values()),
        message_end_time=max(times, default=0), message_start_time=min(times, default=0), metadata_count=0,
        schema_count=len(summary.schemas))
    return summary


def reindex(folder: Path, output: Path | None = None, compression: str = 'zstd') -> dict:
    """Make a bag cut short readable again; returns messages kept per topic. A bag closed properly comes out
    the same.

    In place (``output`` None) each MCAP is cut after its last complete record and given a summary: this needs
    no room for a copy (the cut frees more than the summary takes), so it works on the full disk that ended
    the recording. With ``output`` (a folder to create), each MCAP is rewritten there with ``compression``.
    Either way metadata.yaml is written beside the MCAP files.
    """
    folder = Path(folder)
    paths = sorted(folder.glob('*.mcap'))
    if not paths:
        raise FileNotFoundError(f'{folder}: no .mcap file to reindex')
    if output is None:
        for path in paths:
            repair_in_place(path)
        try:
            return write_metadata(folder)
        except OSError as error:
            if error.errno != errno.ENOSPC:
                raise
        # Not even a page is free for metadata.yaml: the newest records give one up, and the loss is said.
        before = _message_counts(paths[-1])
        repair_in_place(paths[-1], room=METADATA_ROOM)
        after = _message_counts(paths[-1])
        counts = write_metadata(folder)
        lost = sum(before.values()) - sum(after.values())
        print(f'{folder}: the disk is full: the last {lost} messages of {paths[-1].name} made room for metadata.yaml',
              file=sys.stderr)
        return counts
    output = Path(output)
    output.mkdir(parents=True)  # FileExistsError: never overwrite a bag
    for path in paths:
        rewrite(path, output / path.name, compression)
    return write_metadata(output)


def rewrite(path: Path, target: Path, compression: str) -> None:
    """Write the readable records of the MCAP ``path`` (every complete chunk) into a new MCAP ``target``."""
    schemas, channels, messages = {}, {}, []
    with path.open('rb') as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError, ValueError, OSError):
            pass  # the cut: what follows the last complete record is lost
    with target.open('xb') as stream:
        writer = Writer(stream, chunk_size=CHUNK_BYTES, compression=COMPRESSIONS[compression])
        writer.start(profile='ros2', library='particle_sim reindex')
        new_schema = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
        new_channel = {cid: writer.register_channel(c.topic, c.message_encoding, new_schema[c.schema_id],
                                                    metadata=c.metadata)
                       for cid, c in channels.items() if c.schema_id in new_schema}
        for m in sorted(messages, key=lambda m: m.log_time):
            if m.channel_id in new_channel:
                writer.add_message(new_channel[m.channel_id], log_time=m.log_time, data=m.data,
                                   publish_time=m.publish_time, sequence=m.sequence)
        writer.finish()


METADATA_ROOM = 16384  # [bytes] freed for metadata.yaml on a full disk: 2 KB for a few topics, in whole pages


def _message_counts(path: Path) -> dict:
    with path.open('rb') as stream:
        statistics = scanned_summary(stream).statistics
    return dict(statistics.channel_message_counts) if statistics else {}


# Records of a finished file's summary: a data section ends at the first of them.
_SUMMARY_OPCODES = {Opcode.DATA_END, Opcode.FOOTER, Opcode.STATISTICS, Opcode.CHUNK_INDEX, Opcode.SUMMARY_OFFSET,
                    Opcode.ATTACHMENT_INDEX, Opcode.METADATA_INDEX}


def repair_in_place(path: Path, room: int = 0) -> None:
    """Cut the MCAP ``path`` after its last complete data record and append a summary (schemas, channels,
    statistics, chunk indexes) and footer, read from the chunks themselves. One pass; memory holds one chunk.
    ``room`` > 0: cut as many records more as leave the file that many bytes shorter than it was, with a bare
    footer (room for metadata.yaml on a full disk)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    indexes: list[ChunkIndex] = []
    first: int | None = None  # the earliest and latest log time seen
    last: int | None = None
    boundaries = [len(MCAP0_MAGIC)]  # where each complete record ends, the magic's end first
    with path.open('r+b', buffering=0) as stream:  # unbuffered: a write the full disk refuses is not retried
        if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise McapError(f'{path}: not an MCAP file (no magic bytes)')
        end = stream.tell()  # the end of the last complete record of the data section
        while True:
            head = stream.read(9)
            if len(head) < 9:
                break
            opcode, length = struct.unpack('<BQ', head)
            if opcode in _SUMMARY_OPCODES:
                break
            content = stream.read(length)
            if len(content) < length:
                break
            try:
                record = _data_record(opcode, content, end, length)
            except (McapError, ValueError, EOFError, struct.error):  # a record damaged in the middle
                break
            if isinstance(record, Chunk):
                inner = breakup_chunk(record)
                indexes.append(ChunkIndex(
                    chunk_length=9 + length, chunk_start_offset=end, compression=record.compression,
                    compressed_size=len(record.data), message_end_time=record.message_end_time,
                    message_index_length=0, message_index_offsets={},
                    message_start_time=record.message_start_time, uncompressed_size=record.uncompressed_size))
                if any(isinstance(item, Message) for item in inner):
                    first = record.message_start_time if first is None else min(first, record.message_start_time)
                    last = record.message_end_time if last is None else max(last, record.message_end_time)
                records = inner
            elif isinstance(record, MessageIndex) and indexes and indexes[-1].chunk_start_offset + \
                    indexes[-1].chunk_length + indexes[-1].message_index_length == end:
                indexes[-1].message_index_offsets[record.channel_id] = end
                indexes[-1].message_index_length += 9 + length
                records = []
            else:
                records = [record] if record is not None else []
            for item in records:
                if isinstance(item, Schema):
                    schemas[item.id] = item
                elif isinstance(item, Channel):
                    channels[item.id] = item
                elif isinstance(item, Message):
                    counts[item.channel_id] = counts.get(item.channel_id, 0) + 1
                    if isinstance(record, Chunk):
                        continue  # the chunk's times count
                    first = item.log_time if first is None else min(first, item.log_time)
                    last = item.log_time if last is None else max(last, item.log_time)
            end += 9 + length
            boundaries.append(end)
        statistics = Statistics(
            attachment_count=0, channel_count=len(channels), channel_message_counts=counts, chunk_count=len(indexes),
            message_count=sum(counts.values()), message_end_time=last or 0, message_start_time=first or 0,
            metadata_count=0, schema_count=len(schemas))
        # The whole summary if the disk has room for it, else less: without chunk indexes readers scan the chunks
        # (mcap and rosbags both do), and a bare footer needs some 40 bytes, which the cut has freed.
        # When even that does not fit (the cut freed less than a footer), the last records make room for it.
        attempts = [(end, _summary(end, list(schemas.values()), list(channels.values()), statistics, indexes)),
                    (end, _summary(end, list(schemas.values()), list(channels.values()), statistics, []))]
        attempts += [(at, _summary(at, [], [], None, [])) for at in reversed(boundaries[-64:])]
        if room:
            size = os.fstat(stream.fileno()).st_size
            attempts = [(at, summary) for at, summary in attempts if at + len(summary) + room <= size]
            if not attempts:
                fits = [at for at in boundaries if at + 64 + room <= size]
                attempts = [(fits[-1], _summary(fits[-1], [], [], None, []))] if fits else []
            if not attempts:
                raise OSError(errno.ENOSPC, f'{path}: too short to free {room} bytes')
        for number, (at, summary) in enumerate(attempts):
            stream.seek(at)
            stream.truncate()
            try:
                written = 0
                while written < len(summary):
                    written += stream.write(summary[written:]) or 0
                os.fsync(stream.fileno())
                break
            except OSError:
                if number == len(attempts) - 1:
                    raise


def _data_record(opcode: int, content: bytes, offset: int, length: int) -> McapRecord | None:
    """The record of a data section (None for kinds a summary does not need: header, attachments, ...)."""
    data = ReadDataStream(io.BytesIO(content))
    if opcode == Opcode.CHUNK:
        return Chunk.read(data)
    if opcode == Opcode.SCHEMA:
        return Schema.read(data)
    if opcode == Opcode.CHANNEL:
        return Channel.read(data)
    if opcode == Opcode.MESSAGE:
        return Message.read(data, length)
    if opcode == Opcode.MESSAGE_INDEX:
        return MessageIndex.read(data)
    return None


def _summary(data_end: int, schemas: list, channels: list, statistics: Statistics | None, indexes: list) -> bytes:
    """DataEnd, the summary section (with its offsets), the footer and the closing magic, as mcap's Writer
    lays them out after a data section that ends at ``data_end``; without statistics, no summary at all."""
    builder = RecordBuilder()
    DataEnd(0).write(builder)
    if statistics is None:
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
        return builder.end() + MCAP0_MAGIC
    summary_start = data_end + builder.count
    summary = RecordBuilder()
    offsets = []
    for opcode, group in ((Opcode.SCHEMA, schemas), (Opcode.CHANNEL, channels), (Opcode.STATISTICS, [statistics]),
                          (Opcode.CHUNK_INDEX, indexes)):
        if not group:
            continue
        group_start = summary.count
        for record in group:
            record.write(summary)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                     group_length=summary.count - group_start))
    summary_offset_start = summary_start + summary.count
    for offset in offsets:
        offset.write(summary)
    builder.write(summary.end())
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=0).write(builder)
    return builder.end() + MCAP0_MAGIC


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='reindex', description='Repair a bag whose recording was cut short (SIGKILL, power loss, full disk): '
        'keep every complete chunk, write the MCAP summary and metadata.yaml, so rosbags and mcap readers '
        'open it. In place by default, which needs no free space for a copy (it works on the full disk that '
        'stopped the recording); --output writes a repaired copy instead. Also: ros2 run particle_sim '
        'recorder --reindex DIR.')
    parser.add_argument('bag', type=Path, help='bag folder (holds *.mcap)')
    parser.add_argument('--output', type=Path, metavar='DIR',
                        help='write the repaired bag into this new folder, leaving BAG as it is')
    parser.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd',
                        help='chunk compression of the copy (with --output; in place the chunks stay as they are)')
    args = parser.parse_args(argv)
    try:
        counts = reindex(args.bag, args.output, args.compression)
    except (OSError, McapError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    kept = ', '.join(f'{topic}: {count}' for topic, count in counts.items()) or 'no messages'
    print(f'{args.output or args.bag}: reindexed ({kept})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
