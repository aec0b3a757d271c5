"""Bags written by BagWriter open in mcap, rosbags and our reader; damage is reported and
salvaged.  No DDS: messages are serialized with rclpy.serialization."""

import os
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message

from herd_sim.bag import (BagCorruptError, BagNotFoundError, BagTruncatedError, BagWriteError,
                          BagWriter, QosRecord, format_info, iter_messages, iter_raw, open_bag,
                          read_info, salvage)
from herd_sim.bag.info_cli import main as bag_info_main
from herd_sim.bag.info_cli import recover_main
from herd_sim.bag.qos import Duration, parse_qos_profiles
from herd_sim.bag.testing import to_plain

LATCHED = QosRecord(history="unknown", depth=0, durability="transient_local",
                    deadline=Duration(9223372036, 854775807))
VOLATILE = QosRecord(history="unknown", depth=0)
HASH_POSE_ARRAY = "RIHS01_af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0"


def _messages(n):
    """``[(topic, type, msg, log_ns)]``: the herd topics with distinct field values."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Pose, PoseArray, PoseStamped, WrenchStamped
    from nav_msgs.msg import OccupancyGrid
    from rosgraph_msgs.msg import Clock

    out = []
    grid = OccupancyGrid()
    grid.header.frame_id = "world"
    grid.info.width, grid.info.height, grid.info.resolution = 4, 3, 0.5
    grid.data = [0, 100, -1, 7] * 3
    out.append(("/herd/map", "nav_msgs/msg/OccupancyGrid", grid, 1_000))
    for i in range(n):
        t = 2_000 + i * 1_000_000
        sheep = PoseArray()
        sheep.header.frame_id = "world"
        sheep.header.stamp.sec, sheep.header.stamp.nanosec = i, 17 * i
        for k in range(i % 7):
            pose = Pose()
            pose.position.x, pose.position.y = i + k * 0.25, -k - 0.5
            pose.orientation.z, pose.orientation.w = 0.6, 0.8
            sheep.poses.append(pose)
        out.append(("/herd/sheep", "geometry_msgs/msg/PoseArray", sheep, t))
        dog = PoseStamped()
        dog.header.frame_id = "world"
        dog.pose.position.x = 3.0 * i
        out.append(("/herd/shepherd", "geometry_msgs/msg/PoseStamped", dog, t + 10))
        force = WrenchStamped()
        force.wrench.force.x, force.wrench.force.y = 1.5 * i, -2.0
        out.append(("/herd/shepherd/force", "geometry_msgs/msg/WrenchStamped", force, t + 20))
        clock = Clock()
        clock.clock.sec = i
        out.append(("/clock", "rosgraph_msgs/msg/Clock", clock, t + 30))
        if i % 10 == 0:
            status = DiagnosticStatus(level=DiagnosticStatus.OK, name="episode",
                                      message=f"step {i}",
                                      values=[KeyValue(key="seed", value=str(i))])
            out.append(("/herd/episode", "diagnostic_msgs/msg/DiagnosticStatus", status, t + 40))
    return out


def _write(path, msgs, **kwargs):
    with BagWriter(path, **kwargs) as w:
        for topic, type_name, _msg, _t in msgs:
            if topic not in w.topics:
                qos = [LATCHED] if topic == "/herd/map" else [VOLATILE, VOLATILE]
                w.add_topic(topic, type_name, qos,
                            HASH_POSE_ARRAY if topic == "/herd/sheep" else "")
        for topic, _type, msg, t in msgs:
            w.write(topic, serialize_message(msg), t, t - 5)
    return path


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    msgs = _messages(60)
    path = _write(tmp_path_factory.mktemp("bag") / "sample.mcap", msgs, chunk_size=4096)
    return path, msgs


def _counts(msgs):
    counts = {}
    for topic, type_name, _m, _t in msgs:
        counts.setdefault(topic, [type_name, 0])[1] += 1
    return {k: tuple(v) for k, v in counts.items()}


def _by_topic(items):
    out = {}
    for topic, msg in items:
        out.setdefault(topic, []).append(to_plain(msg))
    return out


def test_opens_with_mcap_and_mcap_ros2(sample):
    path, msgs = sample
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) > 3
        assert {c.compression for c in summary.chunk_indexes} == {"lz4"}
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
        found = {}
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            found[ch.topic] = (schema.name, summary.statistics.channel_message_counts[ch.id])
            assert ch.message_encoding == "cdr"
            offered = parse_qos_profiles(ch.metadata["offered_qos_profiles"])
            assert offered == ([LATCHED] if ch.topic == "/herd/map" else [VOLATILE, VOLATILE])
            assert ch.metadata.get("topic_type_hash") == (
                HASH_POSE_ARRAY if ch.topic == "/herd/sheep" else None)
        assert found == _counts(msgs)
        decoded = [(c.topic, d) for _s, c, _m, d in reader.iter_decoded_messages()]
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert _by_topic(decoded) == _by_topic((t, m) for t, _ty, m, _l in msgs)
    import yaml
    info = yaml.safe_load(meta.metadata["serialized_metadata"])
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == len(msgs)
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"]} == {
        k: v[1] for k, v in _counts(msgs).items()}


def test_opens_with_rosbags_anyreader(sample):
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    path, msgs = sample
    with AnyReader([Path(path)]) as reader:
        assert {c.topic: (c.msgtype, c.msgcount) for c in reader.connections} == _counts(msgs)
        for conn in reader.connections:
            qos = conn.ext.offered_qos_profiles
            want = (QosDurability.TRANSIENT_LOCAL if conn.topic == "/herd/map"
                    else QosDurability.VOLATILE)
            assert qos and all(p.durability == want for p in qos)
        assert reader.typestore.hash_rihs01("geometry_msgs/msg/PoseArray") == HASH_POSE_ARRAY
        decoded = [(c.topic, reader.deserialize(raw, c.msgtype))
                   for c, _t, raw in reader.messages()]
    assert _by_topic(decoded) == _by_topic((t, m) for t, _ty, m, _l in msgs)


def test_our_reader_round_trips_messages_and_times(sample):
    path, msgs = sample
    got = list(iter_messages(path))
    want = sorted(msgs, key=lambda m: m[3])
    assert [(t, m, log, log - 5) for t, _ty, m, log in want] == got  # rclpy __eq__: fields
    only = list(iter_messages(path, ["/herd/shepherd", "/nope"]))
    assert [t for t, *_ in only] == ["/herd/shepherd"] * 60
    dynamic = [(t, m) for t, m, *_ in iter_messages(path, decode="dynamic")]
    assert _by_topic(dynamic) == _by_topic((t, m) for t, _ty, m, _l in msgs)
    raw = next(iter_raw(path, ["/herd/sheep"]))
    assert raw.type == "geometry_msgs/msg/PoseArray" and raw.data[:2] == b"\x00\x01"
    lo, hi = want[10][3], want[50][3]
    window = [r.log_time_ns for r in iter_raw(path, start_ns=lo, end_ns=hi)]
    assert window == [m[3] for m in want[10:50]]


def test_info_and_cli(sample, capsys):
    path, msgs = sample
    info = read_info(path)
    assert info.message_count == len(msgs)
    assert info.start_ns == min(m[3] for m in msgs) and info.end_ns == max(m[3] for m in msgs)
    assert info.duration_ns == info.end_ns - info.start_ns
    assert {t.name: (t.type, t.count) for t in info.topics} == _counts(msgs)
    assert info.topic("/herd/map").latched and not info.topic("/herd/sheep").latched
    text = format_info(info)
    assert f"Messages:          {len(msgs)}" in text
    assert ("Topic: /herd/sheep | Type: geometry_msgs/msg/PoseArray | Count: 60 | "
            "Serialization Format: cdr") in text
    assert bag_info_main([str(path), "--verbose"]) == 0
    assert "transient_local" in capsys.readouterr().out


def _chunk_spans(path):
    """``[(end_offset, n_messages)]`` for every chunk of a complete bag, in file order."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        spans = []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset)
            (chunk,) = [r for r in StreamReader(f, skip_magic=True, emit_chunks=True).records
                        if isinstance(r, Chunk)][:1] or [None]
            n = sum(1 for r in breakup_chunk(chunk) if type(r).__name__ == "Message")
            spans.append((ci.chunk_start_offset + ci.chunk_length, n))
    return spans


def _file_order(msgs):
    return [(t, m) for t, _ty, m, _l in msgs]  # the writer keeps write order


def test_truncated_bag_gives_clear_errors_and_salvage_keeps_complete_chunks(sample, tmp_path,
                                                                         capsys):
    path, msgs = sample
    spans = _chunk_spans(path)
    data = Path(path).read_bytes()
    cut = (spans[2][0] + spans[3][0]) // 2  # in the middle of the 4th chunk
    broken = tmp_path / "cut.mcap"
    broken.write_bytes(data[:cut])
    for call in (open_bag, read_info, lambda p: list(iter_messages(p))):
        with pytest.raises(BagTruncatedError, match="cut.mcap.*bag_recover"):
            call(broken)
    assert bag_info_main([str(broken)]) == 1
    assert "truncated" in capsys.readouterr().err

    report = salvage(broken, tmp_path / "fixed.mcap")
    kept = sum(n for _end, n in spans[:3])
    assert (report.messages, report.chunks_kept, report.complete) == (kept, 3, False)
    got = [(t, m) for t, m, _l, _p in iter_messages(tmp_path / "fixed.mcap")]
    assert sorted(map(repr, got)) == sorted(map(repr, _file_order(msgs)[:kept]))
    fixed = read_info(tmp_path / "fixed.mcap")
    assert fixed.topic("/herd/map").latched  # QoS metadata survives
    assert open_bag(tmp_path / "fixed.mcap").topics["/herd/sheep"].type_hash == HASH_POSE_ARRAY

    assert recover_main([str(broken)]) == 0  # default output name next to the input
    assert (tmp_path / "cut.recovered.mcap").exists()
    assert f"recovered {kept} messages" in capsys.readouterr().out
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:40])
    assert recover_main([str(tiny), str(tmp_path / "tiny_out.mcap")]) == 3  # nothing complete


def test_corrupt_chunk_is_reported_and_salvage_drops_only_it(sample, tmp_path):
    path, msgs = sample
    spans = _chunk_spans(path)
    data = bytearray(Path(path).read_bytes())
    pos = (spans[1][0] + spans[2][0]) // 2  # inside the 3rd chunk's compressed data
    data[pos:pos + 8] = bytes(b ^ 0x5A for b in data[pos:pos + 8])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    open_bag(bad)  # the summary is intact
    with pytest.raises(BagCorruptError, match="bad.mcap.*damaged chunk"):
        list(iter_messages(bad))
    report = salvage(bad, tmp_path / "good.mcap")
    assert report.chunks_damaged == 1 and report.complete
    assert report.messages == sum(n for _e, n in spans) - spans[2][1]


@pytest.mark.parametrize("content, error, text", [
    (b"", BagCorruptError, "empty"),
    (b"PK\x03\x04 not an mcap at all, just some zip-looking bytes", BagCorruptError,
     "not an MCAP file"),
    (b"\x89MCAP0\r\n\x01", BagTruncatedError, "truncated"),
])
def test_garbage_files(tmp_path, content, error, text):
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(error, match=text):
        open_bag(p)


def test_missing_bag_and_damaged_summary(sample, tmp_path):
    with pytest.raises(BagNotFoundError, match="nope.mcap"):
        open_bag(tmp_path / "nope.mcap")
    data = bytearray(Path(sample[0]).read_bytes())
    data[-28:-20] = b"\xff" * 8  # the footer's summary_start field
    p = tmp_path / "footer.mcap"
    p.write_bytes(bytes(data))
    with pytest.raises(BagCorruptError, match="footer.mcap"):
        open_bag(p)


def test_writer_rejects_bad_outputs_at_once(tmp_path):
    (tmp_path / "exists.mcap").write_bytes(b"x")
    (tmp_path / "afile").write_bytes(b"x")
    for bad, text in ((tmp_path / "missing" / "a.mcap", "does not exist"),
                      (tmp_path / "afile" / "a.mcap", "does not exist"),
                      (tmp_path / "exists.mcap", "exists"),
                      (tmp_path / "a.bag", "must be a file name ending in '.mcap'"),
                      (Path("/proc/herd_bag_test.mcap"), "herd_bag_test.mcap")):
        with pytest.raises(BagWriteError, match=text):
            BagWriter(bad)
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "c.mcap", compression="bzip2")
    with pytest.raises(ValueError, match="chunk_size"):
        BagWriter(tmp_path / "c.mcap", chunk_size=10)


def test_unclosed_writer_loses_at_most_the_open_chunk(tmp_path):
    """The SIGKILL contract, deterministically: an injected clock drives the age flush."""
    from geometry_msgs.msg import PoseStamped

    now = [0.0]
    path = tmp_path / "live.mcap"
    w = BagWriter(path, flush_interval_s=1.0, monotonic=lambda: now[0])
    w.add_topic("/herd/shepherd", "geometry_msgs/msg/PoseStamped", [VOLATILE])
    data = serialize_message(PoseStamped())
    for i in range(10):
        w.write("/herd/shepherd", data, i)
    now[0] = 1.5
    assert w.maybe_flush()  # the chunk is 1.5 s old: closed and flushed
    w.write("/herd/shepherd", data, 10)  # lands in a new, unflushed chunk
    os.sync()
    copy = tmp_path / "killed.mcap"
    copy.write_bytes(path.read_bytes())  # what a SIGKILL would leave behind
    with pytest.raises(BagTruncatedError):
        open_bag(copy)
    report = salvage(copy, tmp_path / "saved.mcap")
    assert report.messages == 10 and report.chunks_kept == 1
    w.close()
    assert open_bag(path).message_count == 11


def test_bag_directory_and_zstd(tmp_path):
    bag_dir = tmp_path / "run_0"
    bag_dir.mkdir()
    msgs = _messages(2)
    _write(bag_dir / "run_0_0.mcap", msgs)
    assert read_info(bag_dir).message_count == len(msgs)  # a rosbag2 directory with one file
    try:
        import zstandard  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="zstandard"):
            BagWriter(tmp_path / "z.mcap", compression="zstd")
    else:
        _write(tmp_path / "z.mcap", msgs, compression="zstd")
        assert len(list(iter_messages(tmp_path / "z.mcap"))) == len(msgs)


def test_uncompressed_bag(tmp_path):
    msgs = _messages(3)
    path = _write(tmp_path / "plain.mcap", msgs, compression="none")
    with open(path, "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {""}
    assert len(list(iter_messages(path))) == len(msgs)


def test_a_full_disk_is_reported_before_recording(tmp_path, monkeypatch):
    import shutil as _shutil

    from herd_sim.bag import writer as bag_writer
    from herd_sim.bag.errors import BagWriteError

    real = _shutil.disk_usage
    monkeypatch.setattr(bag_writer.shutil, "disk_usage",
                        lambda p: real(p)._replace(free=3 * 2**20))
    with pytest.raises(BagWriteError, match="MiB free"):
        bag_writer.check_output_path(tmp_path / "run.mcap")


_FULL_DISK_SCRIPT = r"""
import json, resource, sys
from herd_sim.bag import BagWriteError, BagWriter
path, cap = sys.argv[1], int(sys.argv[2])
now = [0.0]
w = BagWriter(path, compression="none", flush_interval_s=10.0, monotonic=lambda: now[0])
w.add_topic("/herd/x", "std_msgs/msg/String")
resource.setrlimit(resource.RLIMIT_FSIZE, (cap, cap))  # from here on, as if the disk were full
out = {"errors": []}
for i in range(100000):
    now[0] = float(i)  # a chunk closes at its 11th message
    try:
        w.write("/herd/x", bytes(8) + bytes([i % 256]) * 200, i + 1)
    except BagWriteError as err:
        out["errors"].append(str(err))
        out["written"] = i
        break
try:
    w.write("/herd/x", bytes(208), 10**9)
except BagWriteError as err:
    out["errors"].append(str(err))
try:
    w.close()
except BagWriteError as err:
    out["errors"].append(str(err))
out["safe"] = w.safe_message_count
print(json.dumps(out))
"""


def test_a_full_disk_breaks_the_writer_cleanly_and_the_file_keeps_every_complete_chunk(tmp_path):
    """A write that fails (here EFBIG past a file-size limit, like ENOSPC on a full disk): one
    BagWriteError per call, none a bare OSError (close() used to raise one from the file's own
    close), no write after the failure, and the file cut back to its last complete chunk, whose
    messages bag_recover restores: exactly the count the errors name (found by the fault tests,
    tests/test_faults.py)."""
    import json
    import subprocess
    import sys

    path = tmp_path / "full.mcap"
    cap = 40_000
    proc = subprocess.run([sys.executable, "-c", _FULL_DISK_SCRIPT, str(path), str(cap)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    failed, again, closing = out["errors"]
    safe = out["safe"]
    assert "File too large" in failed and f"keeps the {safe} messages of its complete chunks" in failed
    assert "cannot be written after an earlier write error" in again
    assert "incomplete (no summary)" in closing and f"holds the {safe} messages" in closing
    assert safe % 11 == 0 and 0 < safe <= out["written"]  # whole chunks of 11
    assert path.stat().st_size < cap  # cut back to the end of the last complete chunk
    with pytest.raises(BagTruncatedError):
        open_bag(path)
    report = salvage(path, tmp_path / "saved.mcap")
    assert (report.messages, report.chunks_kept, report.chunks_damaged) == (safe, safe // 11, 0)
    assert [m.log_time_ns for m in iter_raw(tmp_path / "saved.mcap")] == list(range(1, safe + 1))
