"""The ROS-free bag core: typed metadata, plain QoS, the writer and the reader, on bags made here."""

import os
import struct

import pytest
import yaml

from snake_sim.bag.errors import BagError, CorruptBagError, NotABagError
from snake_sim.bag.metadata import BagMetadata, read_metadata
from snake_sim.bag.qos import QosDuration, QosProfile, dump_qos_list, load_qos_list
from snake_sim.bag.reader import BagReader
from snake_sim.bag.writer import BagWriter

FLOAT64 = "std_msgs/msg/Float64"
RELIABLE = QosProfile(depth=10, deadline=QosDuration(1, 5))


def cdr_float64(value: float) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<d", value)


@pytest.fixture
def two_topic_bag(tmp_path):
    bag = tmp_path / "two"
    with BagWriter(bag, chunk_size=1024, custom_data={"gait_period": "5.14"}) as writer:
        writer.add_topic("/a", FLOAT64, [RELIABLE])
        writer.add_topic("/b", FLOAT64, [QosProfile(reliability="best_effort")])
        for i in range(100):
            writer.write("/a", 1000 + 10 * i, cdr_float64(i))
            if i % 2 == 0:
                writer.write("/b", 1005 + 10 * i, cdr_float64(-i))
    return bag


def test_reader_lists_topics_with_their_qos_and_counts(two_topic_bag):
    with BagReader(two_topic_bag) as bag:
        assert set(bag.topics) == {"/a", "/b"}
        a = bag.topics["/a"]
        assert a.type == FLOAT64 and a.message_count == 100 and a.offered_qos_profiles == [RELIABLE]
        assert a.type_description_hash.startswith("RIHS01_")
        assert bag.topics["/b"].offered_qos_profiles[0].reliability == "best_effort"
        assert bag.metadata.custom_data == {"gait_period": "5.14"} and bag.metadata.message_count == 150


def test_messages_filter_by_topic_and_log_time(two_topic_bag):
    with BagReader(two_topic_bag) as bag:
        everything = list(bag.messages())
        assert len(everything) == 150
        assert [m.log_time for m in everything] == sorted(m.log_time for m in everything)
        only_b = list(bag.messages(topics=["/b"]))
        assert [struct.unpack("<d", m.data[4:])[0] for m in only_b] == [-float(i) for i in range(0, 100, 2)]
        window = list(bag.messages(topics={"/a"}, start=1100, stop=1200))
        assert [m.log_time for m in window] == list(range(1100, 1200, 10))  # start inclusive, stop exclusive


def test_messages_come_in_log_time_order_across_overlapping_chunks(tmp_path):
    with BagWriter(tmp_path / "late", chunk_size=1024) as writer:
        writer.add_topic("/a", FLOAT64, [RELIABLE])
        for t in [*range(5000, 6000, 10), *range(1000, 2000, 10), *range(5005, 6005, 10)]:
            writer.write("/a", t, cdr_float64(t))
    with BagReader(tmp_path / "late") as bag:
        times = [m.log_time for m in bag.messages()]
        assert times == sorted(times) and len(times) == 300
        assert [m.log_time for m in bag.messages(start=5500, stop=5530)] == [5500, 5505, 5510, 5515, 5520, 5525]


def test_a_bare_mcap_file_is_a_bag_without_metadata(two_topic_bag):
    with BagReader(two_topic_bag / "two_0.mcap") as bag:
        assert bag.metadata is None and bag.topics["/a"].message_count == 100


def test_reader_errors_are_the_bag_errors(tmp_path, two_topic_bag):
    with pytest.raises(NotABagError, match="does not exist"):
        BagReader(tmp_path / "missing").open()
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(NotABagError, match="not an MCAP file"):
        BagReader(tmp_path / "text.mcap").open()
    with pytest.raises(NotABagError, match="text.mcap is not an MCAP file"):
        BagReader(tmp_path).open()  # no metadata.yaml: the .mcap files are read, and this is none
    (tmp_path / "empty").mkdir()
    with pytest.raises(NotABagError, match="no metadata.yaml and no .mcap file"):
        BagReader(tmp_path / "empty").open()
    with pytest.raises(BagError, match="not open"):
        next(BagReader(two_topic_bag).messages())
    data = (two_topic_bag / "two_0.mcap").read_bytes()
    (two_topic_bag / "two_0.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptBagError, match="recover"):
        BagReader(two_topic_bag).open()


def test_metadata_round_trips_and_matches_what_the_writer_wrote(two_topic_bag):
    meta = read_metadata(two_topic_bag)
    raw = yaml.safe_load((two_topic_bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta.to_dict() == raw
    assert BagMetadata.from_dict(raw) == meta
    assert meta.version == 9 and meta.ros_distro == "jazzy" and meta.relative_file_paths == ["two_0.mcap"]
    assert meta.duration_ns == 1990 - 1000 and meta.starting_time_ns == 1000
    assert meta.topics["/a"].message_count == 100 and meta.files[0].message_count == 150


def test_old_metadata_versions_are_read():
    old = {"version": 4, "storage_identifier": "sqlite3", "duration": {"nanoseconds": 7},
           "starting_time": {"nanoseconds_since_epoch": 3}, "message_count": 2,
           "topics_with_message_count": [{"topic_metadata": {
               "name": "/x", "type": FLOAT64, "serialization_format": "cdr",
               "offered_qos_profiles": "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n"},
               "message_count": 2}],
           "compression_format": "", "compression_mode": "", "relative_file_paths": ["x_0.db3"]}
    meta = BagMetadata.from_dict(old)
    qos = meta.topics["/x"].topic_metadata.offered_qos_profiles[0]
    assert (qos.history, qos.depth, qos.reliability, qos.durability) == ("keep_last", 5, "best_effort",
                                                                        "transient_local")
    assert meta.files == [] and meta.custom_data == {} and meta.topics["/x"].topic_metadata.type_description_hash == ""
    with pytest.raises(ValueError, match="version"):
        BagMetadata.from_dict({"topics": []})


def test_qos_profiles_are_plain_data_in_rosbag2_form():
    text = dump_qos_list([RELIABLE])
    assert yaml.safe_load(text) == [{
        "history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile",
        "deadline": {"sec": 1, "nsec": 5}, "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0}, "avoid_ros_namespace_conventions": False}]
    assert load_qos_list(text) == [RELIABLE]
    assert load_qos_list("") == [] and load_qos_list(": not yaml [") == [] and load_qos_list("3") == []
    assert QosDuration.from_nanoseconds(2_000_000_003) == QosDuration(2, 3)


def test_ros_qos_conversion_round_trips():
    from snake_sim.bag.ros.ros_qos import profile_to_qos, qos_to_profile

    profile = QosProfile(depth=7, reliability="best_effort", durability="transient_local",
                         deadline=QosDuration(0, 500))
    qos = profile_to_qos(profile)
    assert qos_to_profile(qos) == profile
    assert profile_to_qos(QosProfile(history="unknown", depth=0)).depth == 100


def test_recover_is_idempotent_and_never_overwrites_the_kept_original(two_topic_bag):
    from snake_sim.bag.recover import recover

    path = two_topic_bag / "two_0.mcap"
    complete = recover(two_topic_bag)  # a finished bag: only metadata.yaml is rebuilt
    assert complete.complete and complete.messages == 150 and not list(two_topic_bag.glob("*.unfinished*"))
    original = path.read_bytes()[:-200]  # the recorder killed before the summary
    path.write_bytes(original)
    first = recover(two_topic_bag)
    assert not first.complete and first.rebuilt == ["two_0.mcap"] and first.messages > 0
    rebuilt = path.read_bytes()
    again = recover(two_topic_bag)
    assert again.complete and path.read_bytes() == rebuilt
    assert (two_topic_bag / "two_0.mcap.unfinished").read_bytes() == original
    assert not list(two_topic_bag.glob("*.unfinished.*")) and not (two_topic_bag.parent / "two.recovering").exists()
    with BagReader(two_topic_bag) as bag:
        assert bag.topics["/a"].message_count == first.messages - bag.topics["/b"].message_count


def test_an_interrupted_recovery_is_cleaned_up_or_finished(two_topic_bag):
    from snake_sim.bag.recover import READY, recover

    path = two_topic_bag / "two_0.mcap"
    path.write_bytes(path.read_bytes()[:-200])
    scratch = two_topic_bag.parent / "two.recovering"
    (scratch / "two").mkdir(parents=True)
    (scratch / "two" / "two_0.mcap").write_bytes(b"half written")  # killed while writing
    report = recover(two_topic_bag)
    assert report.rebuilt == ["two_0.mcap"] and not scratch.exists()
    with BagReader(two_topic_bag) as bag:
        good = list(bag.messages())
    # killed after the rebuilt file was complete, before it was moved in
    kept = (two_topic_bag / "two_0.mcap.unfinished").read_bytes()
    (scratch / "two_0").mkdir(parents=True)
    os.replace(path, scratch / "two_0" / "two_0_0.mcap")
    (two_topic_bag / "two_0.mcap.unfinished").rename(path)
    (scratch / READY).write_text("two_0.mcap\n")
    recover(two_topic_bag)
    assert not scratch.exists() and (two_topic_bag / "two_0.mcap.unfinished").read_bytes() == kept
    with BagReader(two_topic_bag) as bag:
        assert list(bag.messages()) == good


def test_a_corrupted_byte_is_reported_never_returned_as_data(two_topic_bag):
    path = two_topic_bag / "two_0.mcap"
    data = bytearray(path.read_bytes())
    with BagReader(two_topic_bag) as bag:
        clean = list(bag.messages())
    from mcap.reader import make_reader

    with path.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    chunk = chunks[len(chunks) // 2]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside a chunk's compressed data
    path.write_bytes(bytes(data))
    got = []
    with pytest.raises(CorruptBagError, match="two_0.mcap: chunk at byte .* is damaged"):
        with BagReader(two_topic_bag) as bag:
            for m in bag.messages():
                got.append(m)
    assert 0 < len(got) < len(clean) and got == clean[: len(got)]  # what precedes the damage, unchanged
    skipped = []
    with BagReader(two_topic_bag) as bag:
        around = list(bag.messages(on_damaged=skipped.append))
    assert [d.offset for d in skipped] == [chunk.chunk_start_offset]
    lost = [m for m in clean if skipped[0].start_time <= m.log_time <= skipped[0].end_time]
    assert lost and around == [m for m in clean if m not in lost]  # everything but the damaged chunk


def test_the_one_piece_message_record_writes_the_librarys_bytes(tmp_path, monkeypatch):
    # BagWriter's McapWriter writes each message record in one piece; the files must be the ones the
    # mcap library's own add_message writes: out-of-order log times, several chunks and files.
    import random

    from snake_sim.bag import writer as writer_module

    rng = random.Random(5)
    messages = [(rng.choice(("/a", "/b", "/c")), 10**9 + 500_000 * k + rng.randrange(-2_000_000, 2_000_000),
                 bytes(rng.randrange(256) for _ in range(rng.choice((8, 40, 300)))), 10**9 + k)
                for k in range(3000)]

    def write(name: str) -> tuple[bool, list[bytes]]:
        bag = tmp_path / name / "bag"  # the same bag name: the files record it
        with BagWriter(bag, chunk_size=4096, max_file_size=200_000) as w:
            for topic in ("/a", "/b", "/c"):
                w.add_topic(topic, FLOAT64, [RELIABLE])
            fast = w._mcap._fast
            for topic, log_time, data, publish_time in messages:
                w.write(topic, log_time, data, publish_time)
        files = sorted(bag.glob("*.mcap"))
        assert len(files) > 1
        return fast, [f.read_bytes() for f in files] + [(bag / "metadata.yaml").read_bytes()]

    fast, ours = write("ours")
    monkeypatch.setattr(writer_module.McapWriter, "add_message", writer_module._LibraryWriter.add_message)
    _, library = write("library")
    assert fast and ours == library


def test_the_writer_keeps_nothing_per_message(tmp_path):
    """Memory stays flat: nothing kept per message, and the chunk indexes MCAP's summary needs wait in
    a file beside the bag (SpilledChunkIndexes), so a day at 1 kHz costs what a minute does."""
    import tracemalloc

    writer = BagWriter(tmp_path / "mem")
    writer.add_topic("/a", FLOAT64, [RELIABLE])
    writer.add_topic("/b", FLOAT64, [RELIABLE])
    payload = bytes(300)
    for k in range(5000):  # warm up: first chunks, caches
        writer.write("/a", k, payload)
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        messages = 80_000
        for k in range(messages):
            writer.write("/a" if k % 2 else "/b", 10_000 + k, payload)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    chunks = messages * (300 + 31) / writer.chunk_size
    # The chunk being filled and a few caches; the 400 chunk indexes kept as objects were 0.28 MB.
    assert chunks > 400 and growth < writer.chunk_size + 32 * 1024, (chunks, growth)
    writer.close()
    with BagReader(tmp_path / "mem") as bag:  # the summary read back from the file is whole
        assert sum(1 for _ in bag.messages()) == 5000 + messages
    assert not list((tmp_path / "mem").glob(".chunk-index-*"))


@pytest.mark.slow  # mounts a read-only view (needs root, as CI has)
def test_recover_on_a_read_only_bag_is_one_line_and_touches_nothing(two_topic_bag, tmp_path, capsys):
    import subprocess

    from snake_sim.bag.recover import main

    view = tmp_path / "read_only"
    view.mkdir()
    mounted = subprocess.run(["mount", "--bind", str(two_topic_bag), str(view)], capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot bind-mount here: {mounted.stderr.strip()}")
    try:
        subprocess.run(["mount", "-o", "remount,ro,bind", str(view)], check=True)
        before = sorted((p.name, p.read_bytes()) for p in two_topic_bag.iterdir())
        assert main([str(view), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Read-only file system" in err and "originals" not in err
        assert "the original files are untouched" in err
        assert sorted((p.name, p.read_bytes()) for p in two_topic_bag.iterdir()) == before
    finally:
        subprocess.run(["umount", "-l", str(view)], check=False)


def _summary_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of each record of an MCAP file's summary section."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    out, at = [], summary_start
    while data[at] != 0x02:  # up to the footer
        out.append((at, data[at]))
        at += 9 + struct.unpack_from("<Q", data, at + 1)[0]
    return out


def test_a_damaged_summary_section_is_refused_and_recover_restores_every_message(two_topic_bag):
    from snake_sim.bag.recover import recover

    (mcap,) = two_topic_bag.glob("*.mcap")
    with BagReader(two_topic_bag) as bag:
        everything = [(m.topic, m.log_time, m.data) for m in bag.messages()]
    data = bytearray(mcap.read_bytes())
    chunk_index = next(at for at, opcode in _summary_records(bytes(data)) if opcode == 0x08)
    data[chunk_index] = 0x7F  # an unknown opcode: the mcap reader skips the record, and a chunk with it
    mcap.write_bytes(bytes(data))
    with pytest.raises(CorruptBagError, match="the summary section is damaged [(]CRC mismatch[)]; `recover`"):
        with BagReader(two_topic_bag) as bag:
            list(bag.messages())
    recover(two_topic_bag)
    with BagReader(two_topic_bag) as bag:
        assert [(m.topic, m.log_time, m.data) for m in bag.messages()] == everything


def test_a_chunk_index_that_points_nowhere_is_refused_even_without_a_summary_crc(two_topic_bag):
    (mcap,) = two_topic_bag.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    struct.pack_into("<I", data, len(data) - 8 - 4, 0)  # a writer that sets no summary CRC
    chunk_index = next(at for at, opcode in _summary_records(bytes(data)) if opcode == 0x08)
    offset = struct.unpack_from("<Q", data, chunk_index + 9 + 16)[0]  # after message start/end times
    struct.pack_into("<Q", data, chunk_index + 9 + 16, offset + 1)
    mcap.write_bytes(bytes(data))
    with pytest.raises(CorruptBagError, match="no chunk starts"):
        with BagReader(two_topic_bag) as bag:
            list(bag.messages())


@pytest.mark.parametrize("preset,compression,chunk_factor", [
    ("none", "zstd", 1), ("zstd_fast", "zstd", 1), ("zstd_small", "zstd", 16), ("fastwrite", "", 1)])
def test_storage_presets_choose_the_chunk_compression_and_size(tmp_path, preset, compression, chunk_factor):
    from mcap.reader import make_reader

    from snake_sim.bag.ros.recorder_node import open_writer, parse_args
    from snake_sim.bag.writer import DEFAULT_CHUNK_SIZE

    writer = open_writer(parse_args(["-o", str(tmp_path / "bag"), "/a", "--storage-preset-profile", preset]))
    assert writer.chunk_size == DEFAULT_CHUNK_SIZE * chunk_factor
    writer.add_topic("/a", FLOAT64, [RELIABLE])
    for i in range(5000):
        writer.write("/a", 1000 + i, cdr_float64(i))
    writer.close()
    (mcap,) = (tmp_path / "bag").glob("*.mcap")
    with mcap.open("rb") as f:
        assert {index.compression for index in make_reader(f).get_summary().chunk_indexes} == {compression}
    with BagReader(tmp_path / "bag") as bag:
        assert [cdr_float64(i) for i in range(5000)] == [m.data for m in bag.messages()]
