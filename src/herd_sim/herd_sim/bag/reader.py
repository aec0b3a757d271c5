"""Read rosbag2-style MCAP bags, with clear errors, and salvage damaged ones.

* :func:`open_bag` checks a file and returns its :class:`BagIndex` (schemas, channels,
  statistics, the ``rosbag2`` metadata), raising :class:`~herd_sim.bag.errors.BagNotFoundError`,
  :class:`~herd_sim.bag.errors.BagTruncatedError` (no footer: the recorder was killed) or
  :class:`~herd_sim.bag.errors.BagCorruptError` (not MCAP, or a damaged record), each naming
  the file.
* :func:`iter_raw` yields :class:`RawMessage` (topic, type, CDR bytes, times) in log-time order;
  :func:`iter_messages` yields ``(topic, msg, log_time_ns, publish_time_ns)`` with ``msg``
  decoded: an instance of the real message class (``geometry_msgs.msg.PoseArray``...) when that
  Python package is installed, else an ``mcap_ros2`` dynamic object with the same fields.
  CRCs are checked; a damaged chunk raises BagCorruptError.
* :func:`salvage` reads what can be read from a truncated or damaged file, record by record
  without the summary (the way the non-seeking stream reader does), keeps every complete,
  intact chunk and writes a valid bag from it.

Only decoding to message classes imports rclpy (``rclpy.serialization``), when first used.
"""

from __future__ import annotations

import importlib
import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from .errors import BagCorruptError, BagError, BagNotFoundError, BagTruncatedError
from .qos import QosParseError, QosRecord, parse_qos_profiles

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 20  # opcode, length, summary_start + summary_offset_start + crc
_RECOVER_HINT = "run `bag_recover {path}` to salvage the complete chunks"


class RawMessage(NamedTuple):
    """One message as stored: topic, ``pkg/msg/Type``, CDR bytes, times in ns."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int


@dataclass(frozen=True)
class ChannelInfo:
    """One topic of a bag: its type, schema, QoS metadata and message count."""

    id: int
    topic: str
    type: str
    message_encoding: str
    schema_encoding: str
    schema_text: str
    offered_qos: tuple[QosRecord, ...]
    type_hash: str
    message_count: int
    metadata: dict = field(default_factory=dict, compare=False)

    @property
    def latched(self) -> bool:
        """Every recorded publisher offered transient-local durability."""
        return bool(self.offered_qos) and all(q.latched for q in self.offered_qos)


@dataclass(frozen=True)
class BagIndex:
    """What the summary of a complete bag says."""

    path: Path
    size_bytes: int
    profile: str
    library: str
    channels: dict[int, ChannelInfo]
    message_count: int
    start_ns: int
    end_ns: int
    chunk_count: int
    compression: str
    rosbag2_metadata: dict | None

    @property
    def topics(self) -> dict[str, ChannelInfo]:
        return {c.topic: c for c in self.channels.values()}

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns if self.message_count else 0


def resolve_bag_path(path: str | os.PathLike) -> Path:
    """The ``.mcap`` file for ``path``: the file itself, or the single ``.mcap`` in a rosbag2
    bag directory.  BagNotFoundError if there is none."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if len(files) != 1:
            raise BagNotFoundError(
                f"bag directory {str(p)!r} holds {len(files)} .mcap files, expected exactly 1")
        return files[0]
    if not p.exists():
        raise BagNotFoundError(f"bag {str(p)!r} does not exist")
    if not p.is_file():
        raise BagNotFoundError(f"bag {str(p)!r} is not a regular file")
    return p


def _check_framing(p: Path, f) -> tuple[int, Footer]:
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise BagCorruptError(f"bag {str(p)!r} is empty (0 bytes)")
    head = f.read(len(MAGIC))
    if head != MAGIC[:len(head)] or len(head) < len(MAGIC):
        if head == MAGIC[:len(head)]:
            raise BagTruncatedError(f"bag {str(p)!r} is truncated: only {size} bytes")
        raise BagCorruptError(f"bag {str(p)!r} is not an MCAP file (bad magic {head[:8]!r})")
    if size < 2 * len(MAGIC) + _FOOTER_LEN:
        raise BagTruncatedError(f"bag {str(p)!r} is truncated ({size} bytes, no footer): "
                                + _RECOVER_HINT.format(path=p))
    f.seek(size - len(MAGIC) - _FOOTER_LEN)
    tail = f.read(len(MAGIC) + _FOOTER_LEN)
    if tail[-len(MAGIC):] != MAGIC or tail[0] != Opcode.FOOTER:
        raise BagTruncatedError(
            f"bag {str(p)!r} has no MCAP footer: it is truncated (was the recorder killed?); "
            + _RECOVER_HINT.format(path=p))
    (length,) = struct.unpack_from("<Q", tail, 1)
    if length != 20:
        raise BagCorruptError(f"bag {str(p)!r}: damaged footer (length {length})")
    footer = Footer.read(ReadDataStream(io.BytesIO(tail[9:29])))
    if footer.summary_start and not len(MAGIC) < footer.summary_start < size:
        raise BagCorruptError(f"bag {str(p)!r}: footer points outside the file "
                              f"(summary at {footer.summary_start}, size {size})")
    return size, footer


def _channel_info(channel: Channel, schema: Schema | None, count: int,
                  p: Path) -> ChannelInfo:
    meta = dict(channel.metadata)
    try:
        qos = tuple(parse_qos_profiles(meta.get("offered_qos_profiles", "")))
    except QosParseError as err:
        raise BagCorruptError(f"bag {str(p)!r}, topic {channel.topic!r}: {err}") from None
    return ChannelInfo(
        id=channel.id, topic=channel.topic,
        type=schema.name if schema is not None else "",
        message_encoding=channel.message_encoding,
        schema_encoding=schema.encoding if schema is not None else "",
        schema_text=schema.data.decode("utf-8", "replace") if schema is not None else "",
        offered_qos=qos, type_hash=meta.get("topic_type_hash", ""),
        message_count=count, metadata=meta)


def open_bag(path: str | os.PathLike) -> BagIndex:
    """Check a bag and read its summary.

    Raises BagNotFoundError, BagTruncatedError (no footer/summary: salvage it) or
    BagCorruptError (not MCAP, damaged summary, not the ``ros2`` profile).
    """
    p = resolve_bag_path(path)
    try:
        f = open(p, "rb")
    except OSError as err:
        raise BagError(f"cannot open bag {str(p)!r}: {err.strerror}") from None
    with f:
        size, footer = _check_framing(p, f)
        try:
            f.seek(0)
            reader = SeekingReader(f, record_size_limit=size)
            header = reader.get_header()
            summary = reader.get_summary()
        except (McapError, struct.error, ValueError, KeyError, UnicodeDecodeError) as err:
            raise BagCorruptError(f"bag {str(p)!r}: damaged header or summary: "
                                  f"{type(err).__name__}: {err}") from None
        if not isinstance(header, Header):
            raise BagCorruptError(f"bag {str(p)!r}: first record is not an MCAP header")
        if header.profile != "ros2":
            raise BagError(f"bag {str(p)!r} has MCAP profile {header.profile!r}, not 'ros2': "
                           "not a ROS 2 bag")
        if summary is None or summary.statistics is None:
            raise BagTruncatedError(
                f"bag {str(p)!r} has no summary (statistics): it was not closed; "
                + _RECOVER_HINT.format(path=p))
        stats: Statistics = summary.statistics
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length > size:
                raise BagCorruptError(f"bag {str(p)!r}: chunk index points past the end of "
                                      f"the file (offset {ci.chunk_start_offset})")
        channels = {}
        for cid, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            channels[cid] = _channel_info(channel, schema, stats.channel_message_counts.get(
                cid, 0), p)
        rosbag2 = None
        try:
            for md in reader.iter_metadata():
                if md.name == "rosbag2" and "serialized_metadata" in md.metadata:
                    rosbag2 = yaml.safe_load(md.metadata["serialized_metadata"])
        except (McapError, struct.error, ValueError, yaml.YAMLError) as err:
            raise BagCorruptError(f"bag {str(p)!r}: damaged 'rosbag2' metadata record: "
                                  f"{err}") from None
        compressions = sorted({ci.compression or "none" for ci in summary.chunk_indexes})
        return BagIndex(
            path=p, size_bytes=size, profile=header.profile, library=header.library,
            channels=channels, message_count=stats.message_count,
            start_ns=stats.message_start_time, end_ns=stats.message_end_time,
            chunk_count=len(summary.chunk_indexes),
            compression=",".join(compressions) if compressions else "none",
            rosbag2_metadata=rosbag2 if isinstance(rosbag2, dict) else None)


def iter_raw(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
             start_ns: int | None = None, end_ns: int | None = None) -> Iterator[RawMessage]:
    """Yield the stored messages in log-time order, optionally only ``topics`` and times in
    ``[start_ns, end_ns)``.  Topics not in the bag just yield nothing.

    Raises the errors of :func:`open_bag`, and BagCorruptError for a damaged chunk (CRC
    mismatch, undecompressable data) at the point it is reached.
    """
    index = open_bag(path)
    p = index.path
    wanted = None if topics is None else set(topics)
    with open(p, "rb") as f:
        reader = SeekingReader(f, validate_crcs=True, record_size_limit=index.size_bytes)
        it = reader.iter_messages(topics=None if wanted is None else sorted(wanted),
                                  starting_at=start_ns, ending_before=end_ns,
                                  log_time_order=True)
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except (McapError, struct.error, ValueError, KeyError, RuntimeError,
                    zlib.error, EOFError) as err:
                raise BagCorruptError(f"bag {str(p)!r}: damaged chunk: {type(err).__name__}: "
                                      f"{err}; " + _RECOVER_HINT.format(path=p)) from None
            _schema, channel, message = item
            info = index.channels.get(channel.id)
            yield RawMessage(channel.topic, info.type if info else "", message.data,
                             message.log_time, message.publish_time, message.sequence)


# ---------------------------------------------------------------------------------------------
# decoding


def message_class(type_name: str):
    """The Python message class of ``pkg/msg/Type`` (ImportError/AttributeError if absent)."""
    from .schema import split_type_name

    pkg, name = split_type_name(type_name)
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _make_decoder(info: ChannelInfo, mode: str) -> Callable[[bytes], Any]:
    if info.message_encoding != "cdr":
        raise BagError(f"topic {info.topic!r} has message encoding "
                       f"{info.message_encoding!r}; only 'cdr' can be decoded")
    if mode in ("ros", "auto"):
        try:
            cls = message_class(info.type)
        except (ImportError, AttributeError, ValueError):
            if mode == "ros":
                raise BagError(f"no Python message class for {info.type!r} (topic "
                               f"{info.topic!r}); use decode='dynamic'") from None
        else:
            from rclpy.serialization import deserialize_message

            return lambda data: deserialize_message(data, cls)
    from mcap.records import Schema as _Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = _Schema(id=0, name=info.type, encoding=info.schema_encoding,
                     data=info.schema_text.encode())
    decoder = DecoderFactory().decoder_for("cdr", schema)
    if decoder is None:
        raise BagError(f"cannot decode topic {info.topic!r}: schema encoding "
                       f"{info.schema_encoding!r} is not supported")
    return decoder


def iter_messages(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
                  decode: str = "auto", start_ns: int | None = None,
                  end_ns: int | None = None) -> Iterator[tuple[str, Any, int, int]]:
    """Yield ``(topic, msg, log_time_ns, publish_time_ns)`` in log-time order.

    ``decode``: ``"auto"`` (message classes where installed, else dynamic), ``"ros"`` (message
    classes, BagError if one is missing) or ``"dynamic"`` (``mcap_ros2`` objects).
    """
    if decode not in ("auto", "ros", "dynamic"):
        raise ValueError(f"decode {decode!r} is not one of 'auto', 'ros', 'dynamic'")
    index = open_bag(path)
    by_topic = index.topics
    decoders: dict[str, Callable[[bytes], Any]] = {}
    for raw in iter_raw(index.path, topics, start_ns=start_ns, end_ns=end_ns):
        dec = decoders.get(raw.topic)
        if dec is None:
            info = by_topic[raw.topic]
            try:
                dec = decoders[raw.topic] = _make_decoder(info, decode)
            except BagError as err:
                raise type(err)(f"bag {str(index.path)!r}: {err}") from None
            except Exception as err:  # the schema parser raises assorted types on a damaged schema
                raise BagCorruptError(f"bag {str(index.path)!r}: the schema of {raw.topic!r} "
                                      f"({info.type}) does not parse: {type(err).__name__}: {err}") from None
        try:
            msg = dec(raw.data)
        except Exception as err:  # the decoders raise assorted types on bad bytes
            raise BagCorruptError(f"bag {str(index.path)!r}: message on {raw.topic!r} at "
                                  f"{raw.log_time_ns} does not decode as {by_topic[raw.topic].type}"
                                  f": {type(err).__name__}: {err}") from None
        yield raw.topic, msg, raw.log_time_ns, raw.publish_time_ns


# ---------------------------------------------------------------------------------------------
# salvage


@dataclass
class SalvageReport:
    """What :func:`salvage` found and kept."""

    source: Path
    output: Path | None
    messages: int = 0
    chunks_kept: int = 0
    chunks_damaged: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    stopped_at: int = 0
    problems: list[str] = field(default_factory=list)

    def describe(self) -> str:
        state = "complete file" if self.complete else f"stopped at byte {self.stopped_at}"
        lines = [f"recovered {self.messages} messages on {len(self.topics)} topics from "
                 f"{self.chunks_kept} chunks of {str(self.source)!r} ({state}); "
                 f"{self.chunks_damaged} damaged chunks dropped",
                 f"wrote {str(self.output)!r}" if self.output else "(dry run: nothing written)"]
        lines += [f"  {topic}: {count}" for topic, count in sorted(self.topics.items())]
        lines += [f"  problem: {p}" for p in self.problems]
        return "\n".join(lines)


def _scan_records(f, size: int, report: SalvageReport) -> Iterator[tuple[int, int, bytes]]:
    """Yield ``(offset, opcode, body)`` of each complete record after the magic."""
    pos = len(MAGIC)
    f.seek(pos)
    while True:
        head = f.read(9)
        if len(head) < 9:
            report.stopped_at = pos
            if head:
                report.problems.append(f"file ends inside a record header at byte {pos}")
            return
        opcode, length = head[0], struct.unpack_from("<Q", head, 1)[0]
        if length > size - pos - 9:
            report.stopped_at = pos
            report.problems.append(f"record (opcode 0x{opcode:02x}) at byte {pos} is cut off "
                                   f"({length} bytes declared, {size - pos - 9} left)")
            return
        body = f.read(length)
        yield pos, opcode, body
        pos += 9 + length
        if opcode == Opcode.FOOTER:
            report.stopped_at = pos
            return


def salvage(src: str | os.PathLike, dst: str | os.PathLike | None, *,
            compression: str = "lz4", overwrite: bool = False) -> SalvageReport:
    """Recover what can be read from a bag and write it as a new, complete bag at ``dst``.

    Walks the records from the start (no summary needed).  Every complete chunk whose CRC and
    decompression check out is kept with its schemas and channels (QoS and type hash metadata
    included); a cut-off last record and damaged chunks are dropped and reported.  Works on
    complete bags too (it then rewrites them).  ``dst=None`` only counts (a dry run, e.g. to
    watch a live recording).  Raises BagNotFoundError, BagCorruptError (not MCAP at all) or
    BagWriteError (bad ``dst``).
    """
    from .writer import BagWriter, check_output_path

    sp = resolve_bag_path(src)
    dp = None if dst is None else Path(dst)
    if dp is not None:
        if dp.exists() and dp.resolve() == sp.resolve():
            raise BagError(f"salvage output {str(dp)!r} must differ from its input")
        check_output_path(dp, overwrite)
    report = SalvageReport(source=sp, output=dp)
    with open(sp, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(len(MAGIC)) != MAGIC:
            raise BagCorruptError(f"bag {str(sp)!r} is not an MCAP file (bad magic): "
                                  "nothing to salvage")
        writer = (None if dp is None
                  else BagWriter(dp, compression=compression, overwrite=overwrite))
        try:
            _salvage_records(f, size, report, writer)
        finally:
            if writer is not None:
                writer.close()
    return report


def _salvage_records(f, size: int, report: SalvageReport, writer) -> None:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    out_ids: dict[int, int | None] = {}
    profile = None

    def define(channel: Channel) -> int | None:
        if channel.id in out_ids:
            return out_ids[channel.id]
        schema = schemas.get(channel.schema_id)
        if schema is None:
            report.problems.append(f"channel {channel.topic!r} has no schema; dropped")
            out_ids[channel.id] = None
            return None
        try:
            qos = parse_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
        except QosParseError as err:
            report.problems.append(f"channel {channel.topic!r}: {err}; QoS dropped")
            qos = []
        out_ids[channel.id] = channel.id if writer is None else writer.add_topic(
            channel.topic, schema.name, qos, channel.metadata.get("topic_type_hash", ""),
            schema_text=schema.data.decode("utf-8", "replace"),
            schema_encoding=schema.encoding)
        return out_ids[channel.id]

    def take(records: list) -> None:
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    report.problems.append(
                        f"message for unknown channel {record.channel_id}; dropped")
                    continue
                cid = define(channel)
                if cid is None:
                    continue
                if writer is not None:
                    writer.write(cid, record.data, record.log_time, record.publish_time,
                                 record.sequence)
                report.messages += 1
                report.topics[channel.topic] = report.topics.get(channel.topic, 0) + 1

    for offset, opcode, body in _scan_records(f, size, report):
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.HEADER:
                profile = Header.read(stream).profile
            elif opcode == Opcode.SCHEMA:
                take([Schema.read(stream)])
            elif opcode == Opcode.CHANNEL:
                take([Channel.read(stream)])
            elif opcode == Opcode.MESSAGE:
                take([Message.read(stream, len(body))])
            elif opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                try:
                    records = breakup_chunk(chunk, validate_crc=True)
                except Exception as err:  # CRC, lz4/zstd and framing errors
                    report.chunks_damaged += 1
                    report.problems.append(f"chunk at byte {offset} is damaged "
                                           f"({type(err).__name__}: {err}); dropped")
                    continue
                take(records)
                report.chunks_kept += 1
            elif opcode == Opcode.FOOTER:
                report.complete = True
            # Indexes, statistics and metadata records are rebuilt by the writer.
        except (McapError, struct.error, ValueError, UnicodeDecodeError) as err:
            report.problems.append(f"record 0x{opcode:02x} at byte {offset} is damaged "
                                   f"({type(err).__name__}: {err}); skipped")
    if profile not in (None, "ros2"):
        report.problems.append(f"source profile was {profile!r}, written as 'ros2'")
