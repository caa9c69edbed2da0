"""The bag writer process (snake_sim.bag.writer_process): the same bag as BagWriter writes, its failures
as the OSError or BagError the writer met, and a whole bag however the parent ends. ROS-free."""

import errno
import os
import signal
import subprocess
import sys
import time

import pytest

from snake_sim.bag.errors import BagError
from snake_sim.bag.writer import BagWriter
from snake_sim.bag.writer_process import FLUSH_BYTES, BagWriterProcess

pytestmark = pytest.mark.slow  # each test starts the writer's process

STATE = bytes(range(256)) + bytes(116)  # a JointState's size, not its contents


def fill(writer, states: int = 3000, midway=lambda: None) -> None:
    writer.add_topic("/joint_states", "sensor_msgs/msg/JointState", [])
    writer.add_topic("/snake/energy/energy", "std_msgs/msg/Float64", [])
    for k in range(states):
        if k == states // 2:
            midway()
        writer.write("/joint_states", 1_000_000 * k, STATE)
        if k % 20 == 0:
            writer.write("/snake/energy/energy", 1_000_000 * k + 5, bytes(12), publish_time=7 + k)


def raw_messages(bag) -> list:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def test_the_process_writes_the_bag_the_writer_writes(tmp_path):
    settings = {"chunk_size": 16 * 1024, "max_file_size": 400_000, "custom_data": {"energy_source": "applied_work"}}
    direct = BagWriter(tmp_path / "direct", **settings)
    fill(direct)
    direct.close()
    piped = BagWriterProcess().open(tmp_path / "piped", **settings)
    # SIGTERM is what the swim's stop sends the whole process group: the child writes on.
    fill(piped, midway=lambda: os.kill(piped.proc.pid, signal.SIGTERM))
    assert piped.close() == tmp_path / "piped" and piped.proc.returncode == 0
    assert sum(t.message_count for t in piped.info.topics.values()) == 3000 + 150
    assert raw_messages(tmp_path / "piped") == raw_messages(tmp_path / "direct")
    files = sorted(p.name for p in (tmp_path / "piped").glob("*.mcap"))
    assert len(files) > 1 and files == sorted(p.name.replace("direct", "piped")
                                              for p in (tmp_path / "direct").glob("*.mcap"))
    metadata = (tmp_path / "piped" / "metadata.yaml").read_text()
    assert metadata == (tmp_path / "direct" / "metadata.yaml").read_text().replace("direct", "piped")
    assert "energy_source: applied_work" in metadata


def test_an_existing_bag_is_refused_as_the_writer_refuses_it(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "other").write_text("x")
    process = BagWriterProcess()
    with pytest.raises(BagError, match="already exists and is not empty"):
        process.open(tmp_path / "bag")
    assert process.proc.returncode == 3
    with pytest.raises(BagError, match="chunk size"):
        BagWriterProcess().open(tmp_path / "small_chunks", chunk_size=10)


def test_a_full_disk_is_the_oserror_at_the_next_flush_or_at_close(tiny_disk):
    writer = BagWriterProcess().open(tiny_disk / "bag")
    writer.add_topic("/joint_states", "sensor_msgs/msg/JointState", [])
    with pytest.raises(OSError) as failure:
        for k in range(20 * 1024 * 1024 // len(STATE)):  # far more than the disk holds
            writer.write("/joint_states", k, os.urandom(len(STATE)))  # that zstd cannot shrink
        writer.close()
    assert failure.value.errno == errno.ENOSPC and "No space left on device" in str(failure.value)
    assert writer.proc.returncode == 3
    assert list((tiny_disk / "bag").glob("*.mcap")) and not (tiny_disk / "bag" / "metadata.yaml").exists()


def test_a_killed_parent_leaves_a_whole_bag_of_what_it_sent(tmp_path):
    """SIGKILL ends the parent at once: the child finishes the bag from what reached it."""
    states = 4 * FLUSH_BYTES // len(STATE)
    script = (f"import os, signal, sys\nsys.path.insert(0, {str(os.path.dirname(__file__))!r})\n"
              "from test_writer_process import fill\nfrom snake_sim.bag.writer_process import BagWriterProcess\n"
              f"w = BagWriterProcess().open({str(tmp_path / 'bag')!r})\nfill(w, {states})\n"
              "os.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr
    deadline = time.monotonic() + 30
    while not (tmp_path / "bag" / "metadata.yaml").exists() and time.monotonic() < deadline:
        time.sleep(0.05)  # the child ends by itself at the end of its input
    assert (tmp_path / "bag" / "metadata.yaml").exists()
    got = [stamp for topic, stamp, _ in raw_messages(tmp_path / "bag") if topic == "/joint_states"]
    unsent = FLUSH_BYTES // len(STATE) + 1  # at most one buffer had not gone out
    assert states - unsent <= len(got) <= states and got == [1_000_000 * k for k in range(len(got))]
