"""rosbag2 bags (MCAP storage, metadata version 9) written with the `mcap` library, and their repair.

`rosbags` reads these bags; we write with `mcap` because it offers what rosbags' writer does not: lz4 as
well as zstd chunk compression, and a public ``flush()`` that closes the current chunk, so a recorder can
put everything on disk at least once a second. ``reindex`` is rosbag2's answer to a recording cut short
(SIGKILL, power loss, full disk): it keeps every complete chunk and writes the summary and metadata.yaml.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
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
    topics, files, total, start, end = {}, [], 0, None, None
    for path in sorted(Path(folder).glob('*.mcap')):
        with path.open('rb') as stream:
            summary = make_reader(stream).get_summary()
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
            'duration': {'nanoseconds': (end - start) if total else 0},
            'starting_time': {'nanoseconds_since_epoch': start or 0}, 'message_count': total,
            'topics_with_message_count': list(topics.values()), 'compression_format': '', 'compression_mode': '',
            'files': files, 'custom_data': {'chunk_compression': ','.join(sorted(compression)) or 'none'},
            'ros_distro': 'jazzy'}
    temporary = Path(folder) / 'metadata.yaml.tmp'
    temporary.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
    temporary.replace(Path(folder) / 'metadata.yaml')
    return {t['topic_metadata']['name']: t['message_count'] for t in topics.values()}


def reindex(folder: Path, compression: str = 'zstd') -> dict:
    """Rewrite each MCAP of ``folder`` from its readable records (every complete chunk) with a summary, then
    write metadata.yaml. Returns messages kept per topic. A bag that was closed properly comes out the same."""
    folder = Path(folder)
    paths = sorted(folder.glob('*.mcap'))
    if not paths:
        raise FileNotFoundError(f'{folder}: no .mcap file to reindex')
    for path in paths:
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
        temporary = path.with_suffix('.mcap.reindex')
        with temporary.open('wb') as stream:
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
        temporary.replace(path)
    return write_metadata(folder)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='reindex', description='Repair a bag whose recording was cut short (SIGKILL, power loss, full disk): '
        'keep every complete chunk, write the MCAP summary and metadata.yaml, so rosbags and mcap readers '
        'open it. Also: ros2 run particle_sim recorder --reindex DIR.')
    parser.add_argument('bag', type=Path, help='bag folder (holds *.mcap)')
    parser.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd')
    args = parser.parse_args(argv)
    try:
        counts = reindex(args.bag, args.compression)
    except (OSError, McapError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    kept = ', '.join(f'{topic}: {count}' for topic, count in counts.items()) or 'no messages'
    print(f'{args.bag}: reindexed ({kept})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
