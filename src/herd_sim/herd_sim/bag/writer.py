"""An MCAP bag writer that produces what rosbag2 (Jazzy)'s MCAP storage produces.

The file is a bare ``.mcap`` (Jazzy's ``ros2 bag info``/``play`` accept one without a bag
directory):

* header profile ``ros2``;
* one schema per message type, name ``pkg/msg/Type``, encoding ``ros2msg``
  (text from :mod:`herd_sim.bag.schema`);
* one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles``
  (:mod:`herd_sim.bag.qos`) and, where known, ``topic_type_hash`` (``RIHS01_...``);
* messages: the raw CDR bytes (with the 4-byte encapsulation header), ``log_time`` = receive
  time, ``publish_time`` = send time, in nanoseconds;
* a metadata record ``rosbag2`` with key ``serialized_metadata``: the bag metadata YAML,
  version 9, written on :meth:`BagWriter.close`;
* chunked, compressed with ``lz4`` (default), ``zstd`` or ``none``, with CRCs, message
  indexes and a summary (statistics, chunk indexes) at the end.

Crash safety: the chunk in progress is closed and the file flushed when it reaches
``chunk_size`` bytes or when its oldest message is ``flush_interval_s`` old (checked on every
:meth:`BagWriter.write` and on :meth:`BagWriter.maybe_flush`, which a recorder calls from a
timer).  A process killed with SIGKILL therefore loses at most the chunk in progress; the rest
is recovered by :func:`herd_sim.bag.reader.salvage` (``bag_recover``).

A failed write (a full disk, a file-size limit: any OSError) breaks the writer: it raises
:class:`BagWriteError`, never writes again (a retry would append records after a cut one) and
:meth:`BagWriter.close` cuts the file back to the end of its last complete chunk and raises a
BagWriteError saying how many messages that file holds (``safe_message_count``; all of them
recovered by ``bag_recover``): the messages of the chunk that could not be written are lost.

The writer takes serialized bytes and never imports rclpy.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Callable, Iterable

import yaml
from mcap.writer import CompressionType, Writer

from .errors import BagWriteError
from .qos import QosRecord, dump_qos_profiles, qos_to_metadata_list
from .schema import full_type_name, ros2msg_schema

#: Compression names accepted by :class:`BagWriter` (rosbag2's MCAP presets use the same two).
COMPRESSIONS = ("lz4", "zstd", "none")
#: rosbag2 bag metadata version written in ``serialized_metadata`` (Jazzy).
METADATA_VERSION = 9
MIN_CHUNK_SIZE = 1024
MAX_CHUNK_SIZE = 256 * 1024 * 1024
# Bytes a Message record adds to its payload: opcode 1, length 8, channel 2, sequence 4,
# log time 8, publish time 8.
_MESSAGE_OVERHEAD = 31

try:
    _LIBRARY = f"herd_sim.bag (mcap-python {version('mcap')})"
except PackageNotFoundError:  # pragma: no cover
    _LIBRARY = "herd_sim.bag"


def _compression_type(name: str) -> CompressionType:
    if name not in COMPRESSIONS:
        raise ValueError(f"compression {name!r} is not one of {list(COMPRESSIONS)}")
    if name == "zstd":
        try:
            import zstandard  # noqa: F401  (the mcap library compresses zstd chunks with it)
        except ImportError:
            raise ValueError(
                "compression 'zstd' needs the Python package 'zstandard', which is not "
                "installed here; use 'lz4' (the default) or 'none'") from None
        return CompressionType.ZSTD
    return CompressionType.LZ4 if name == "lz4" else CompressionType.NONE


MIN_FREE_BYTES = 64 * 2**20  # a lockstep run writes ~0.2-1 MB per 1,000 decisions


def check_output_path(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Check that a bag can be created at ``path``; return it.  BagWriteError otherwise.

    The name must end in ``.mcap``, its directory must exist and be writable with at least
    MIN_FREE_BYTES free (a full disk is reported now, not after the run), and the file must not
    exist unless ``overwrite``.
    """
    p = Path(path)
    if p.suffix != ".mcap":
        raise BagWriteError(f"bag output {str(p)!r} must be a file name ending in '.mcap'")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise BagWriteError(f"cannot write bag {str(p)!r}: directory {str(parent)!r} "
                            "does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BagWriteError(f"cannot write bag {str(p)!r}: directory {str(parent)!r} "
                            "is not writable")
    if p.is_dir():
        raise BagWriteError(f"cannot write bag {str(p)!r}: it is a directory")
    free = shutil.disk_usage(parent).free
    if free < MIN_FREE_BYTES:
        raise BagWriteError(f"cannot write bag {str(p)!r}: only {free / 2**20:.1f} MiB free on its disk "
                            f"(need at least {MIN_FREE_BYTES / 2**20:.0f} MiB)")
    if p.exists() and not overwrite:
        raise BagWriteError(f"cannot write bag {str(p)!r}: file exists (choose another name "
                            "or allow overwriting)")
    if p.exists() and not os.access(p, os.W_OK):
        raise BagWriteError(f"cannot write bag {str(p)!r}: file is not writable")
    return p


@dataclass
class TopicRecord:
    """What the writer knows about one topic (one MCAP channel)."""

    name: str
    type: str
    offered_qos: list[QosRecord]
    type_hash: str
    channel_id: int
    message_count: int = 0


@dataclass
class _Stats:
    message_count: int = 0
    bytes: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    chunks_flushed: int = 0
    per_channel: dict[int, int] = field(default_factory=dict)


class BagWriter:
    """Write a rosbag2-compatible MCAP file.

    Args:
        path: output file, ending in ``.mcap``; checked (directory exists and is writable, no
            existing file unless ``overwrite``) and created in the constructor, so that a bad
            path fails before any recording starts.
        compression: ``"lz4"`` (default), ``"zstd"`` or ``"none"``: per-chunk compression.
        chunk_size: close a chunk when it holds this many bytes (1 KiB .. 256 MiB).
        flush_interval_s: close a chunk when its oldest message is this old (seconds, > 0).
        overwrite: replace an existing file.
        monotonic: clock for ``flush_interval_s`` (tests inject one).

    Use as a context manager or call :meth:`close`; a writer that is never closed leaves a
    file without summary, which :func:`herd_sim.bag.reader.salvage` can recover.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = "lz4",
                 chunk_size: int = 1024 * 1024, flush_interval_s: float = 1.0,
                 overwrite: bool = False, monotonic: Callable[[], float] = time.monotonic):
        ctype = _compression_type(compression)
        if not MIN_CHUNK_SIZE <= int(chunk_size) <= MAX_CHUNK_SIZE:
            raise ValueError(f"chunk_size {chunk_size} must be in "
                             f"[{MIN_CHUNK_SIZE}, {MAX_CHUNK_SIZE}] bytes")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s {flush_interval_s} must be > 0")
        self.path = check_output_path(path, overwrite)
        try:
            self._file = open(self.path, "wb" if overwrite else "xb")
        except OSError as err:
            raise BagWriteError(f"cannot write bag {str(self.path)!r}: {err.strerror}") from None
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_interval_s = float(flush_interval_s)
        self._monotonic = monotonic
        # Chunks are closed by this class (size and age), never by the library on its own.
        self._mcap = Writer(self._file, chunk_size=2**62, compression=ctype, enable_crcs=True)
        self._lock = threading.Lock()
        self._topics: dict[str, TopicRecord] = {}
        self._by_channel: dict[int, TopicRecord] = {}
        self._schemas: dict[str, int] = {}
        self._stats = _Stats()
        self._pending_bytes = 0
        self._pending_since: float | None = None
        self._closed = False
        self._broken: OSError | None = None  # the write error that broke the file
        self._safe_messages = 0  # messages in complete chunks, on disk
        try:
            self._mcap.start(profile="ros2", library=_LIBRARY)
            self._file.flush()
            self._safe_end = self._file.tell()  # the file's end after its last complete chunk
        except OSError as err:
            self._abandon_file()
            raise BagWriteError(f"cannot write bag {str(self.path)!r}: {err}") from None

    # -- topics -------------------------------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicRecord]:
        """Topics added so far, by name."""
        return dict(self._topics)

    def add_topic(self, topic: str, type_name: str, offered_qos: Iterable[QosRecord] = (),
                  type_hash: str = "", schema_text: str | None = None,
                  schema_encoding: str = "ros2msg") -> int:
        """Add a topic; returns its channel id (pass it to :meth:`write` for speed).

        ``schema_text`` defaults to the ``ros2msg`` text built from the installed ``.msg``
        files (SchemaError if there are none).  ``type_hash`` (``RIHS01_...``) is stored as
        channel metadata ``topic_type_hash`` when given, and omitted otherwise.
        """
        if not topic.startswith("/"):
            raise ValueError(f"topic {topic!r} must be an absolute name starting with '/'")
        type_name = full_type_name(type_name)
        offered = list(offered_qos)
        with self._lock:
            self._check_open()
            if topic in self._topics:
                existing = self._topics[topic]
                if existing.type != type_name:
                    raise ValueError(f"topic {topic!r} already added with type "
                                     f"{existing.type!r}, not {type_name!r}")
                return existing.channel_id
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                text = ros2msg_schema(type_name) if schema_text is None else schema_text
                schema_id = self._mcap.register_schema(type_name, schema_encoding,
                                                       text.encode("utf-8"))
                self._schemas[type_name] = schema_id
            metadata = {"offered_qos_profiles": dump_qos_profiles(offered)}
            if type_hash:
                metadata["topic_type_hash"] = type_hash
            channel_id = self._mcap.register_channel(topic, "cdr", schema_id, metadata)
            record = TopicRecord(topic, type_name, offered, type_hash, channel_id)
            self._topics[topic] = record
            self._by_channel[channel_id] = record
            return channel_id

    # -- messages -----------------------------------------------------------------------------

    def write(self, topic: str | int, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message (CDR bytes) to a topic (name or channel id)."""
        with self._lock:
            self._check_open()
            record = (self._by_channel.get(topic) if isinstance(topic, int)
                      else self._topics.get(topic))
            if record is None:
                raise KeyError(f"topic {topic!r} was not added to bag {str(self.path)!r}")
            log_time_ns = int(log_time_ns)
            pub = log_time_ns if publish_time_ns is None else int(publish_time_ns)
            try:
                self._mcap.add_message(record.channel_id, log_time_ns, data, pub,
                                       sequence & 0xFFFFFFFF)
            except OSError as err:
                raise self._break(err) from None
            record.message_count += 1
            st = self._stats
            st.message_count += 1
            st.bytes += len(data)
            st.start_ns = log_time_ns if st.start_ns is None else min(st.start_ns, log_time_ns)
            st.end_ns = log_time_ns if st.end_ns is None else max(st.end_ns, log_time_ns)
            self._pending_bytes += len(data) + _MESSAGE_OVERHEAD
            if self._pending_since is None:
                self._pending_since = self._monotonic()
            if (self._pending_bytes >= self.chunk_size
                    or self._monotonic() - self._pending_since >= self.flush_interval_s):
                self._flush_locked()

    def maybe_flush(self) -> bool:
        """Close the chunk in progress if its oldest message is ``flush_interval_s`` old."""
        with self._lock:
            if (self._closed or self._pending_since is None
                    or self._monotonic() - self._pending_since < self.flush_interval_s):
                return False
            self._flush_locked()
            return True

    def flush(self) -> None:
        """Close the chunk in progress (if any) and flush the file to the OS."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def _flush_locked(self) -> None:
        try:
            self._mcap.flush()
            end = self._file.tell()
        except OSError as err:
            raise self._break(err) from None
        if self._pending_since is not None:
            self._stats.chunks_flushed += 1
        self._safe_end = end
        self._safe_messages = self._stats.message_count
        self._pending_bytes = 0
        self._pending_since = None

    def _break(self, err: OSError) -> BagWriteError:
        """A write failed: no further writes (the error to raise)."""
        self._broken = err
        lost = self._stats.message_count - self._safe_messages
        return BagWriteError(f"writing bag {str(self.path)!r} failed: {err}; the file keeps the "
                             f"{self._safe_messages} messages of its complete chunks ({lost} later ones "
                             "are lost)")

    def _abandon_file(self) -> None:
        """Close the file after a write error: cut it back to the end of its last complete chunk
        (a cut chunk would only be dropped by ``bag_recover``; on a full disk this frees its
        space) and close it; neither may raise (its buffer cannot be written either)."""
        try:
            os.ftruncate(self._file.fileno(), getattr(self, "_safe_end", 0))
        except (OSError, ValueError):
            pass
        try:
            self._file.close()
        except OSError:
            pass  # the buffered bytes cannot be written; the descriptor is closed regardless

    # -- summary ------------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return self._stats.message_count

    @property
    def safe_message_count(self) -> int:
        """Messages in complete chunks, on disk: what ``bag_recover`` restores after a crash."""
        return self._safe_messages

    @property
    def bytes_written(self) -> int:
        """Payload bytes (serialized messages) written so far."""
        return self._stats.bytes

    @property
    def closed(self) -> bool:
        return self._closed

    def metadata_yaml(self) -> str:
        """The rosbag2 bag metadata (version 9) for what was written so far, as YAML."""
        return rosbag2_metadata_yaml(self.path.name, list(self._topics.values()),
                                     self._stats.start_ns, self._stats.end_ns)

    def close(self) -> None:
        """Write the ``rosbag2`` metadata record and the summary, and close the file.

        Idempotent.  Safe to call from a ``finally`` after SIGINT/SIGTERM.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._broken is None:
                try:
                    self._flush_locked()
                    self._mcap.add_metadata("rosbag2", {"serialized_metadata": self.metadata_yaml()})
                    self._mcap.finish()
                    self._file.flush()
                    os.fsync(self._file.fileno())
                    self._file.close()
                    return
                except BagWriteError:
                    pass  # the last chunk could not be written: broken
                except OSError as err:
                    self._broken = err  # the summary could not be written
            self._abandon_file()
            raise BagWriteError(f"bag {str(self.path)!r} is incomplete (no summary) after a write error "
                                f"({self._broken}): it holds the {self._safe_messages} messages of its "
                                f"complete chunks; bag_recover restores them"
                                + (f" ({self._stats.message_count - self._safe_messages} later ones are lost)"
                                   if self._stats.message_count > self._safe_messages else ""))

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f"bag {str(self.path)!r} is already closed")
        if self._broken is not None:
            raise BagWriteError(f"bag {str(self.path)!r} cannot be written after an earlier write error "
                                f"({self._broken})")

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def rosbag2_metadata_yaml(file_name: str, topics: list[TopicRecord], start_ns: int | None,
                          end_ns: int | None, ros_distro: str | None = None) -> str:
    """rosbag2's ``BagMetadata`` YAML (version 9) for a single-file MCAP bag.

    Keys in rosbag2's order; offered QoS profiles as a YAML list (version 9), compression
    fields empty (chunk compression is the storage's business, as in rosbag2's MCAP plugin).
    """
    count = sum(t.message_count for t in topics)
    start = start_ns if start_ns is not None else 0
    duration = (end_ns - start_ns) if (start_ns is not None and end_ns is not None) else 0
    meta = {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": qos_to_metadata_list(t.offered_qos),
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{
            "path": file_name,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": duration},
            "message_count": count,
        }],
        "custom_data": None,
        "ros_distro": ros_distro or os.environ.get("ROS_DISTRO") or "jazzy",
    }
    return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)
