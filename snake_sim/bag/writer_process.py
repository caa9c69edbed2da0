"""A bag written by a process of its own, for a recorder that shares its process with a busy loop.

A composed lockstep swim records in its own process (no message goes through Fast DDS to a recorder),
and there writing the file (framing, indexing, zstd) cost the loop about as much as its control law,
on the loop's own thread. :class:`BagWriterProcess` has :class:`~.writer.BagWriter`'s interface: it
checks each topic where it is added, frames each message into a buffer, and sends the buffer through a
pipe when it holds ``FLUSH_BYTES``; the child (``python -m snake_sim.bag.writer_process``) writes the
same messages in the same order with a BagWriter, on the other CPU, and finishes the bag when the pipe
closes, however the parent ends. The child ignores SIGINT and SIGTERM (the swim's stop reaches the
parent's whole process group): it ends at the end of its input.

A failure in the child (a full disk) comes back as the OSError it met, at the parent's next flush or
at :meth:`close`; a bag that failed is left as it is, for ``snake-bag recover``.
"""

from __future__ import annotations

import errno
import fcntl
import os
import pickle
import signal
import struct
import subprocess
import sys
from pathlib import Path

from snake_sim.bag.errors import BagError
from snake_sim.bag.qos import QosProfile
from snake_sim.bag.writer import BagInfo, BagWriter, describe_topic

FLUSH_BYTES = 64 * 1024  # what the parent collects before one write to the pipe
PIPE_BYTES = 1 << 20  # the pipe's capacity: the child may take a moment over a chunk's compression
_F_SETPIPE_SZ = 1031  # linux/fcntl.h

_MESSAGE = struct.Struct("<BIqqI")  # MESSAGE, topic number, log time, publish time, data length; the data
_CONTROL = struct.Struct("<BI")  # OPEN, TOPIC or CLOSE, pickle length; the pickle
_STATUS = struct.Struct("<I")  # from the child: pickle length; the pickle
MESSAGE, OPEN, TOPIC, CLOSE = 1, 2, 3, 4


class BagWriterProcess:
    """Starts the child at once (its imports overlap whatever the parent does next); :meth:`open`
    creates the bag with :class:`BagWriter`'s arguments and raises what BagWriter would."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert self.proc.stdin is not None and self.proc.stdout is not None  # both are pipes
        self._to_child, self._from_child = self.proc.stdin, self.proc.stdout
        self._pipe = self._to_child.fileno()
        try:
            fcntl.fcntl(self._pipe, _F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass  # above /proc/sys/fs/pipe-max-size: the default capacity only makes the parent wait sooner
        self._status = self._from_child.fileno()
        self.buffer = bytearray()
        self.info = BagInfo()
        self.dir: Path | None = None
        self._numbers: dict[str, int] = {}
        self.failed: Exception | None = None

    def open(self, bag_dir: Path | str, **bag_writer_args) -> BagWriterProcess:
        """Create the bag in the child with BagWriter's arguments; raises what BagWriter would."""
        self.dir = Path(bag_dir)
        self.info.custom_data = dict(bag_writer_args.get("custom_data") or {})
        self._control(OPEN, (str(bag_dir), bag_writer_args))
        self._send()
        answer = self._read_status()
        if answer != ("open",):
            self._end_child()
            raise _as_exception(answer)
        return self

    def add_topic(self, name: str, type_name: str, offered_qos_profiles: list[QosProfile],
                  type_hash: str | None = None, definition: bytes | None = None,
                  schema_encoding: str = "ros2msg", serialization_format: str = "cdr") -> None:
        """A topic to record, as :meth:`BagWriter.add_topic` takes it."""
        if name in self.info.topics:
            return
        topic = describe_topic(name, type_name, offered_qos_profiles, type_hash, definition, schema_encoding,
                               serialization_format)
        self.info.topics[name] = topic
        self._numbers[name] = len(self._numbers)
        self._control(TOPIC, topic)

    def write(self, topic: str, log_time: int, data: bytes, publish_time: int | None = None) -> None:
        """One message, framed into the buffer (sent when it fills)."""
        buffer = self.buffer
        buffer += _MESSAGE.pack(MESSAGE, self._numbers[topic], log_time,
                                log_time if publish_time is None else publish_time, len(data))
        buffer += data
        self.info.topics[topic].message_count += 1
        if len(buffer) >= FLUSH_BYTES:
            self._send()

    def close(self) -> Path:
        """Send what is left, let the child finish the bag, and wait for it; the bag directory."""
        self._control(CLOSE, None)
        self._send()
        answer = self._end_child()
        if answer != ("closed",):
            raise _as_exception(answer)
        if self.dir is None:
            raise BagError("the bag was never opened")
        return self.dir

    # --- the pipe ---------------------------------------------------------------------------------
    def _control(self, kind: int, value) -> None:
        data = pickle.dumps(value)
        self.buffer += _CONTROL.pack(kind, len(data))
        self.buffer += data

    def _send(self) -> None:
        if self.failed is None:
            self._check_child()
        if self.failed is None:
            with memoryview(self.buffer) as view:
                sent = 0
                try:
                    while sent < len(view):
                        sent += os.write(self._pipe, view[sent:])
                except BrokenPipeError:
                    answer = self._end_child()
                    error = _as_exception(answer)
                    self.failed = error if isinstance(error, OSError) else OSError(errno.EIO, str(error))
        self.buffer.clear()
        if self.failed is not None:
            if not self._to_child.closed:
                self._end_child()  # it reads on to the end of its input and exits
            raise self.failed

    def _check_child(self) -> None:
        """A failure the child has reported since the last send (without waiting)."""
        os.set_blocking(self._status, False)
        try:
            head = os.read(self._status, _STATUS.size)
        except BlockingIOError:
            return
        finally:
            os.set_blocking(self._status, True)
        if head:
            self.failed = _as_exception(self._read_status(head))

    def _read_status(self, head: bytes = b""):
        head += _read_exactly(self._status, _STATUS.size - len(head))
        if len(head) < _STATUS.size:
            return ("ended", self.proc.poll())
        (length,) = _STATUS.unpack(head)
        return pickle.loads(_read_exactly(self._status, length))

    def _end_child(self):
        """Close the pipe; the child's last word (what it said, or how it ended) once it has exited."""
        try:
            self._to_child.close()
        except BrokenPipeError:
            pass
        answer = self._read_status() if not self._from_child.closed else ("ended", self.proc.poll())
        self.proc.wait()
        self._from_child.close()
        return answer

def _read_exactly(fd: int, count: int) -> bytes:
    out = b""
    while len(out) < count:
        more = os.read(fd, count - len(out))
        if not more:
            break
        out += more
    return out


def _as_exception(answer) -> Exception:
    kind = answer[0] if answer else None
    if kind == "OSError":
        _, number, text, filename = answer
        return OSError(number, text, filename) if filename else OSError(number, text)
    if kind == "BagError":
        return BagError(answer[1])
    if kind == "ended":
        return OSError(errno.EPIPE, f"the bag writer process ended (exit code {answer[1]})")
    return OSError(errno.EIO, f"the bag writer process failed: {answer!r}")


# --- the child ----------------------------------------------------------------------------------------
def _report(out, answer) -> None:
    data = pickle.dumps(answer)
    out.write(_STATUS.pack(len(data)) + data)
    out.flush()


def _failure(exc: Exception):
    if isinstance(exc, OSError):
        return ("OSError", exc.errno, exc.strerror or str(exc), exc.filename)
    return ("BagError", str(exc))


def serve(source: int, out) -> int:
    """Write what the file descriptor ``source`` (the parent's pipe) carries; answers on ``out``. The exit
    code: 0, or 3 when the bag could not be written."""
    server = _Server(out)
    pending = b""
    while chunk := os.read(source, PIPE_BYTES):
        pending += chunk
        at, code = server.take(pending)
        if code is not None:
            return code
        pending = pending[at:]
    return server.finish()


class _Server:
    """The child's side: the frames of the pipe applied to a BagWriter in order."""

    def __init__(self, out) -> None:
        self.out = out
        self.writer: BagWriter | None = None
        self.topics: list[str] = []
        self.failed = False

    def take(self, pending: bytes) -> tuple[int, int | None]:
        """Apply every whole frame of ``pending``: (the bytes used, an exit code once the bag is done)."""
        at = 0
        while len(pending) - at >= _CONTROL.size:
            kind = pending[at]
            if kind == MESSAGE:
                if len(pending) - at < _MESSAGE.size:
                    break
                _, number, log_time, publish_time, length = _MESSAGE.unpack_from(pending, at)
                start = at + _MESSAGE.size
                if len(pending) < start + length:
                    break
                at = start + length
                self.message(number, log_time, pending[start:at], publish_time)
                continue
            _, length = _CONTROL.unpack_from(pending, at)
            start = at + _CONTROL.size
            if len(pending) < start + length:
                break
            value = pickle.loads(pending[start:start + length])
            at = start + length
            code = self.control(kind, value)
            if code is not None:
                return at, code
        return at, None

    def message(self, number: int, log_time: int, data: bytes, publish_time: int) -> None:
        """One message for topic ``number``, in the order it was sent."""
        if self.writer is not None and not self.failed:
            try:
                self.writer.write(self.topics[number], log_time, data, publish_time)
            except (OSError, BagError) as exc:
                self.fail(exc)

    def control(self, kind: int, value) -> int | None:
        """OPEN, TOPIC or CLOSE; the exit code when the bag is done (closed, or not opened)."""
        if kind == OPEN:
            try:
                self.writer = BagWriter(value[0], **value[1])
            except (OSError, BagError) as exc:
                _report(self.out, _failure(exc))
                return 3
            _report(self.out, ("open",))
        elif kind == TOPIC:
            self.topics.append(value.name)
            if self.writer is not None and not self.failed:
                try:
                    self.writer.add_topic_info(value)
                except (OSError, BagError) as exc:
                    self.fail(exc)
        elif kind == CLOSE:
            if self.writer is None or self.failed:
                return 3
            try:
                self.writer.close()
            except (OSError, BagError) as exc:
                _report(self.out, _failure(exc))
                return 3
            _report(self.out, ("closed",))
            return 0
        return None

    def fail(self, exc: Exception) -> None:
        """The first write error: said to the parent, and nothing more is written."""
        self.failed = True
        _report(self.out, _failure(exc))

    def finish(self) -> int:
        """The parent ended without closing (killed): finish what arrived, so the bag is whole up to there."""
        if self.writer is not None and not self.failed:
            try:
                self.writer.close()
            except (OSError, BagError):
                return 3
        return 3 if self.failed else 0


def main() -> int:
    """The child: serve the pipe on stdin until it closes; the exit code."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return serve(sys.stdin.fileno(), sys.stdout.buffer)


if __name__ == "__main__":
    sys.exit(main())
