"""MCAP bags in the ROS 2 profile, as rosbag2 writes them (pure Python: mcap, mcap_ros2; no rclpy).

What makes a file one that rosbag2, Foxglove, Rerun, pymcap-cli and rosbags accept:

* profile ``ros2``; schemas ``ros2msg`` named ``pkg/msg/Type`` holding the .msg text and every
  dependent definition (see :func:`gait_support.messages.schema_text`); messages ``cdr``;
* zstd-compressed chunks with message indexes, and a summary with statistics;
* per channel the metadata ``offered_qos_profiles`` (YAML list, rosbag2 metadata version 9) and
  ``topic_type_hash`` (RIHS01, when the interface package is installed);
* a metadata record ``rosbag2`` with ``serialized_metadata``: the bag's metadata YAML (the content of
  a rosbag2 ``metadata.yaml`` without its root key).

Crash safety: the writer flushes every finished chunk to the OS at once and closes a chunk when it
reaches ``chunk_size`` bytes or spans ``max_chunk_duration_s`` of log time, so a killed recorder
loses at most the chunk in progress. :class:`BagReader` reads such a truncated file (no summary, a
cut last record): every complete chunk's messages are returned and the unreadable byte count is
reported.

Writing a dict encodes it to CDR: the project's own per-frame types (:data:`FAST_TYPES`:
GaitState, SupportContributions, SupportLayout) with :mod:`gait_support.cdr` (the same bytes as
mcap_ros2, ~10× faster), any other type with mcap_ros2's pure-Python encoder; writing ``bytes``
(e.g. from an rclpy raw subscription or ``serialize_message``) stores them as they are. Reading
decodes FAST_TYPES with :mod:`gait_support.cdr` from the bag's own schema (mcap_ros2 when that
schema or the data is something it does not handle, e.g. big-endian CDR), the rest with mcap_ros2.
"""
from __future__ import annotations

import glob
import io
import logging
import math
import os
import struct
import time
import zlib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Metadata, Schema
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from . import __version__, cdr, topics as T
from .errors import InputError
from .messages import (contributions_from_msg, layout_from_msg, normalize_type, schema_text,
                       state_from_msg, state_to_fields, type_hash)

log = logging.getLogger("gait_support.bag")

MAGIC = b"\x89MCAP0\r\n"
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "kilted"
DEFAULT_CHUNK_SIZE = 512 * 1024
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # rmw's "infinite" duration, as rosbag2 writes it
_REC = struct.Struct("<BQ")

#: Types encoded and decoded by gait_support.cdr (the others by mcap_ros2).
FAST_TYPES = frozenset({T.GAIT_STATE, T.SUPPORT_CONTRIBUTIONS, T.SUPPORT_LAYOUT})


class BagError(InputError):
    """A bag cannot be written or read; the message is one line and names the file."""


# --------------------------------------------------------------------------------------------
# QoS as rosbag2 writes it
# --------------------------------------------------------------------------------------------
def qos_dict(qos: dict | None = None) -> dict:
    """A full rosbag2 (v9) QoS entry from a short one (history, depth, reliability, durability)."""
    q = dict(T.DEFAULT_QOS)
    q.update(qos or {})
    return {
        "history": str(q["history"]).lower(),
        "depth": int(q["depth"]),
        "reliability": str(q["reliability"]).lower(),
        "durability": str(q["durability"]).lower(),
        "deadline": dict(q.get("deadline", _INFINITE)),
        "lifespan": dict(q.get("lifespan", _INFINITE)),
        "liveliness": str(q.get("liveliness", "automatic")).lower(),
        "liveliness_lease_duration": dict(q.get("liveliness_lease_duration", _INFINITE)),
        "avoid_ros_namespace_conventions": bool(q.get("avoid_ros_namespace_conventions", False)),
    }


def qos_yaml(profiles: list[dict]) -> str:
    """offered_qos_profiles as rosbag2 stores it in channel metadata (a YAML list)."""
    return yaml.safe_dump([qos_dict(p) for p in profiles], default_flow_style=False,
                          sort_keys=False).strip()


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------
class _FlushingStream:
    """A file that hands every write to the OS at once (mcap writes whole chunks per call)."""

    def __init__(self, f):
        self._f = f

    def write(self, data) -> int:
        n = self._f.write(data)
        self._f.flush()
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self):
        self._f.flush()

    def close(self):
        self._f.close()


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    schema_id: int
    qos: dict
    count: int = 0
    encoder: object = None


class BagWriter:
    """Write an MCAP bag (ROS 2 profile). Use as a context manager or call :meth:`close`.

    ``chunk_size``: bytes of uncompressed messages per chunk (the most a crash loses);
    ``max_chunk_duration_s``: also close a chunk once it spans this much log time (None: never).
    """

    def __init__(self, path: str | os.PathLike, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 max_chunk_duration_s: float | None = 1.0, compression: str = "zstd"):
        self.path = Path(path)
        if chunk_size <= 0:
            raise ValueError("chunk_size must be positive")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE, "": CompressionType.NONE}.get(compression)
        if comp is None:
            raise ValueError(f"unknown compression {compression!r} (zstd, lz4, none)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.path, "wb")
        except OSError as e:
            raise BagError(f"{self.path}: cannot create bag: {e.strerror}") from None
        self._stream = _FlushingStream(self._file)
        # No attachment index: this writer has no attachments, and an empty attachment group
        # makes validators report a summary offset pointing at a missing group.
        self._w = McapWriter(self._stream, chunk_size=chunk_size, compression=comp,
                             index_types=IndexType.CHUNK | IndexType.MESSAGE | IndexType.METADATA,
                             enable_crcs=True)
        self._w.start(profile="ros2", library=f"gait_support/{__version__} (mcap python)")
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._chunk_ns = None if max_chunk_duration_s is None else int(max_chunk_duration_s * 1e9)
        self._chunk_start: int | None = None
        self._count = 0
        self._t_min: int | None = None
        self._t_max: int | None = None
        self._closed = False
        self._fast = _fast_adder(self._w)

    # -- topics ----------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str | None = None, qos: dict | None = None) -> None:
        """Register a topic (type ``pkg/msg/Type``; the project's topics know their own type)."""
        if msgtype is None:
            msgtype = T.TYPES.get(topic)
            if msgtype is None:
                raise BagError(f"{self.path}: topic {topic} needs a message type")
        msgtype = normalize_type(msgtype)
        if topic in self._topics:
            if self._topics[topic].msgtype != msgtype:
                raise BagError(f"{self.path}: topic {topic} already has type "
                               f"{self._topics[topic].msgtype}, not {msgtype}")
            return
        schema_id = self._schemas.get(msgtype)
        if schema_id is None:
            schema_id = self._w.register_schema(name=msgtype, encoding="ros2msg",
                                                data=schema_text(msgtype).encode())
            self._schemas[msgtype] = schema_id
        q = T.qos_for(topic) if qos is None else qos
        meta = {"offered_qos_profiles": qos_yaml([q])}
        h = type_hash(msgtype)
        if h:
            meta["topic_type_hash"] = h
        cid = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=schema_id,
                                       metadata=meta)
        self._topics[topic] = _Topic(topic, msgtype, cid, schema_id, q)

    def _encoder(self, t: _Topic):
        if t.encoder is None:
            t.encoder = _fast_codec(t.msgtype, schema_text(t.msgtype))
            t.encoder = t.encoder.encode if t.encoder is not None else None
        if t.encoder is None:
            from mcap_ros2._dynamic import serialize_dynamic

            t.encoder = serialize_dynamic(t.msgtype, schema_text(t.msgtype))[t.msgtype]
        return t.encoder

    def encode(self, topic: str, fields) -> bytes:
        """CDR bytes of a dict of fields (or an object with the fields) for a registered topic."""
        t = self._topics.get(topic) or self._auto_topic(topic)
        try:
            return self._encoder(t)(fields)
        except cdr.CdrError as e:  # names the field
            raise BagError(f"{self.path}: cannot encode a {t.msgtype} for {topic}: {e}") from None
        except Exception as e:  # mcap_ros2 raises plain ValueError/TypeError/struct.error
            raise BagError(f"{self.path}: cannot encode a {t.msgtype} for {topic}: {e}") from None

    def _auto_topic(self, topic: str) -> _Topic:
        self.add_topic(topic)
        return self._topics[topic]

    # -- messages --------------------------------------------------------------------------
    def write(self, topic: str, data, log_time_ns: int | None = None,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Write one message: ``data`` is CDR bytes (stored as is) or a dict of fields (encoded).

        ``log_time_ns``: receive time (default now); ``publish_time_ns``: send time (default
        log time). The project's topics are registered on first use.
        """
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")
        t = self._topics.get(topic) or self._auto_topic(topic)
        if isinstance(data, (bytes, bytearray, memoryview)):
            payload = bytes(data)
        else:
            payload = self.encode(topic, data)
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if self._chunk_ns is not None:
            if self._chunk_start is None:
                self._chunk_start = log_time_ns
            elif abs(log_time_ns - self._chunk_start) >= self._chunk_ns:
                self._w.flush()  # closes the chunk in progress (a no-op if it is empty)
                self._chunk_start = log_time_ns
        if self._fast is not None:
            self._fast(t.channel_id, log_time_ns, payload, publish_time_ns, sequence)
        else:
            self._w.add_message(channel_id=t.channel_id, log_time=log_time_ns, data=payload,
                                publish_time=publish_time_ns, sequence=sequence)
        t.count += 1
        self._count += 1
        self._t_min = log_time_ns if self._t_min is None else min(self._t_min, log_time_ns)
        self._t_max = log_time_ns if self._t_max is None else max(self._t_max, log_time_ns)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS."""
        if not self._closed:
            self._w.flush()
            self._chunk_start = None

    @property
    def message_count(self) -> int:
        return self._count

    @property
    def size(self) -> int:
        """Bytes handed to the file so far (whole chunks; the chunk in progress is not counted)."""
        return self._stream.tell()

    def rosbag2_metadata(self) -> dict:
        """The bag's rosbag2 metadata (what serialized_metadata holds), as a dict."""
        start = self._t_min or 0
        duration = (self._t_max - self._t_min) if self._count else 0
        name = self.path.name
        return {
            "version": ROSBAG2_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": int(duration)},
            "starting_time": {"nanoseconds_since_epoch": int(start)},
            "message_count": int(self._count),
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.msgtype,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": [qos_dict(t.qos)],
                                    "type_description_hash": type_hash(t.msgtype) or ""},
                 "message_count": t.count}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": int(start)},
                       "duration": {"nanoseconds": int(duration)},
                       "message_count": int(self._count)}],
            "custom_data": {"gait_support_version": __version__},
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Write the rosbag2 metadata record, the summary and the footer; close the file."""
        if self._closed:
            return
        self._closed = True
        try:
            meta = yaml.safe_dump(self.rosbag2_metadata(), default_flow_style=False,
                                  sort_keys=False)
            self._w.add_metadata("rosbag2", {"serialized_metadata": meta})
            self._w.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def split_path(path, index: int) -> Path:
    """The ``index``-th file of a split recording: ``out/support.mcap`` → ``out/support_3.mcap``
    (rosbag2's ``<name>_<index>`` naming)."""
    p = Path(path)
    return p.with_name(f"{p.stem}_{int(index)}{p.suffix or '.mcap'}")


def split_paths(path) -> list[Path]:
    """The files of a split recording written for ``path``, in order (none: an empty list)."""
    p = Path(path)
    found = []
    for f in p.parent.glob(f"{glob.escape(p.stem)}_*{glob.escape(p.suffix or '.mcap')}"):
        k = f.name[len(p.stem) + 1:len(f.name) - len(f.suffix)]
        if k.isdigit() and f == split_path(p, int(k)):
            found.append((int(k), f))
    return [f for _, f in sorted(found)]


class SplitBagWriter:
    """A recording in several bags: ``split_path(path, 0)``, ``_1``, … A new file is started before
    the first message at ``split_duration_s`` or more of log time after the file's first, or once
    the file holds ``split_size`` bytes of whole chunks (the chunk in progress and the summary come
    on top; 0: no limit of that kind); each file is closed (summary, index, rosbag2
    metadata) when the next one starts, so each is a complete bag on its own and the writer's
    memory (the index of one file) does not grow with the recording. The last message received on
    each of the ``sticky`` topics (a latched topic such as the support layout, without which the
    file's support messages cannot be read) is written again at the start of every new file.

    It has BagWriter's ``add_topic``, ``write``, ``flush``, ``message_count``, ``close``."""

    def __init__(self, path, split_duration_s: float = 0.0, split_size: int = 0,
                 sticky: Iterable[str] = (T.LAYOUT,), **writer_args):
        if split_duration_s < 0 or split_size < 0:
            raise ValueError("split_duration_s and split_size must be 0 (no limit) or more")
        self.path = Path(path)
        self._split_ns = int(split_duration_s * 1e9)
        self._split_size = int(split_size)
        self._args = writer_args
        self._sticky = {t: None for t in sticky}
        self._topics: list[tuple] = []
        self.paths: list[Path] = []
        self._count = 0
        self._t0: int | None = None
        self._open()

    def _open(self) -> None:
        self.writer = BagWriter(split_path(self.path, len(self.paths)), **self._args)
        self.paths.append(self.writer.path)
        for args in self._topics:
            self.writer.add_topic(*args)
        self._t0 = None

    def add_topic(self, topic: str, msgtype: str | None = None, qos: dict | None = None) -> None:
        self.writer.add_topic(topic, msgtype, qos)
        self._topics.append((topic, msgtype, qos))

    def _full(self, log_time_ns: int) -> bool:
        w = self.writer
        if not w.message_count:
            return False
        return ((self._split_ns and log_time_ns - self._t0 >= self._split_ns)
                or (self._split_size and w.size >= self._split_size))

    def write(self, topic: str, data, log_time_ns: int | None = None,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        if self._full(log_time_ns):
            self.writer.close()
            self._open()
            for t, kept in self._sticky.items():  # again at the new file's start
                if kept is not None and t != topic:
                    self.writer.write(t, kept[0], log_time_ns, kept[1], kept[2])
        if self._t0 is None:
            self._t0 = log_time_ns
        if topic in self._sticky:
            if not isinstance(data, (bytes, bytearray, memoryview)):
                data = self.writer.encode(topic, data)
            self._sticky[topic] = (bytes(data), log_time_ns if publish_time_ns is None
                                   else publish_time_ns, sequence)
        self.writer.write(topic, data, log_time_ns, publish_time_ns, sequence)
        self._count += 1

    def flush(self) -> None:
        self.writer.flush()

    @property
    def message_count(self) -> int:
        """Messages received (the sticky messages written again not counted)."""
        return self._count

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> "SplitBagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------
@dataclass
class BagMessage:
    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    channel_id: int


@dataclass
class ReadReport:
    """What a read found: complete (footer reached) or not, and what could not be read."""
    path: Path
    size: int = 0
    messages: int = 0
    chunks: int = 0
    complete: bool = False
    unreadable_bytes: int = 0
    problems: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        if self.complete and not self.problems:
            return f"{self.path}: {self.messages} messages in {self.chunks} chunks"
        what = "; ".join(self.problems) if self.problems else "no summary"
        return (f"{self.path}: {self.messages} messages recovered, {self.unreadable_bytes} of "
                f"{self.size} bytes unreadable ({what})")


class BagReader:
    """Read an MCAP bag written by this module, rosbag2 or any ROS 2 profile writer.

    Reads records in file order, so it needs no summary: a truncated file (a killed recorder) yields
    every message of its complete chunks; :attr:`report` then tells how many bytes were unreadable.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            self._f = open(self.path, "rb")
        except FileNotFoundError:
            split = split_paths(self.path)
            hint = (f" (a split recording: {split[0].name} … {split[-1].name}, {len(split)} "
                    f"files, each a bag of its own)" if split else "")
            raise BagError(f"{self.path}: no such file{hint}") from None
        except IsADirectoryError:
            raise BagError(f"{self.path}: is a directory, not an MCAP file") from None
        except OSError as e:
            raise BagError(f"{self.path}: cannot open: {e.strerror}") from None
        size = os.fstat(self._f.fileno()).st_size
        self.report = ReadReport(self.path, size=size)
        magic = self._f.read(len(MAGIC))
        if magic != MAGIC:
            self._f.close()
            if not magic:
                raise BagError(f"{self.path}: empty file, not an MCAP bag")
            raise BagError(f"{self.path}: not an MCAP file (starts with {magic[:8]!r})")
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict] = {}
        self._decoders: dict[int, object] = {}
        self._done = False

    # -- records ---------------------------------------------------------------------------
    def _records(self) -> Iterator[tuple[int, bytes, int]]:
        """(opcode, body, offset) of each complete top-level record, in file order."""
        f = self._f
        while True:
            pos = f.tell()
            head = f.read(_REC.size)
            if len(head) < _REC.size:
                self._cut(pos, "file ends without a footer" if not head else
                          f"record header cut at byte {pos}")
                return
            opcode, length = _REC.unpack(head)
            if length > self.report.size - pos:
                self._cut(pos, f"record (opcode 0x{opcode:02x}) at byte {pos} cut short")
                return
            body = f.read(length)
            if len(body) < length:
                self._cut(pos, f"record at byte {pos} cut short")
                return
            yield opcode, body, pos
            if opcode == Opcode.FOOTER:
                self.report.complete = True
                return

    def _cut(self, pos: int, why: str) -> None:
        self.report.unreadable_bytes += max(0, self.report.size - pos)
        self.report.problems.append(why)

    def _chunk_records(self, body: bytes, pos: int) -> list:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        data = chunk.data
        if chunk.compression == "zstd":
            import zstandard
            data = zstandard.ZstdDecompressor().decompress(data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame
            data = lz4.frame.decompress(data)
        elif chunk.compression:
            raise BagError(f"unsupported chunk compression {chunk.compression!r}")
        if len(data) != chunk.uncompressed_size:
            raise BagError(f"chunk size {len(data)} != {chunk.uncompressed_size}")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise BagError("chunk CRC mismatch")
        out = []
        mv = memoryview(data)
        off, n = 0, len(data)
        while off + 9 <= n:
            op, ln = _REC.unpack_from(mv, off)
            off += 9
            if off + ln > n:
                raise BagError("record inside chunk cut short")
            out.append((op, mv[off:off + ln]))
            off += ln
        return out

    def _handle(self, opcode: int, body, want: set | None) -> Iterator[BagMessage]:
        try:
            yield from self._handle_record(opcode, body, want)
        except (McapError, EOFError, UnicodeDecodeError, struct.error, ValueError) as e:
            name = Opcode(opcode).name if opcode in {o.value for o in Opcode} else hex(opcode)
            raise BagError(f"{self.path}: corrupt {name.lower()} record "
                           f"({type(e).__name__}: {e})") from None

    def _handle_record(self, opcode: int, body, want: set | None) -> Iterator[BagMessage]:
        if opcode == Opcode.MESSAGE:
            cid, seq, log_time, pub_time = struct.unpack_from("<HIQQ", body, 0)
            ch = self.channels.get(cid)
            if ch is None:
                self.report.problems.append(f"message on unknown channel {cid}")
                return
            if want is not None and ch.topic not in want:
                return
            sch = self.schemas.get(ch.schema_id)
            self.report.messages += 1
            yield BagMessage(ch.topic, sch.name if sch else "", log_time, pub_time,
                             bytes(body[22:]), cid)
        elif opcode == Opcode.SCHEMA:
            s = Schema.read(ReadDataStream(io.BytesIO(bytes(body))))
            self.schemas[s.id] = s
        elif opcode == Opcode.CHANNEL:
            c = Channel.read(ReadDataStream(io.BytesIO(bytes(body))))
            self.channels[c.id] = c
        elif opcode == Opcode.METADATA:
            m = Metadata.read(ReadDataStream(io.BytesIO(bytes(body))))
            self.metadata[m.name] = dict(m.metadata)
        elif opcode == Opcode.HEADER:
            self.header = Header.read(ReadDataStream(io.BytesIO(bytes(body))))

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Every recoverable message (undecoded), in file order; a bag is read once."""
        if self._done:
            raise BagError(f"{self.path}: already read (open a new BagReader)")
        self._done = True
        want = set(topics) if topics is not None else None
        finished = False  # read to the end (not stopped early by the caller, nor by an error)
        try:
            for opcode, body, pos in self._records():
                if opcode == Opcode.CHUNK:
                    try:
                        inner = self._chunk_records(body, pos)
                    except Exception as e:  # a corrupt chunk: skip it, count its bytes
                        self.report.unreadable_bytes += len(body) + _REC.size
                        self.report.problems.append(f"chunk at byte {pos} unreadable ({e})")
                        continue
                    self.report.chunks += 1
                    for op, b in inner:
                        yield from self._handle(op, b, want)
                elif opcode == Opcode.DATA_END:
                    # The summary section repeats schemas and channels only: done.
                    self.report.complete = True
                    finished = True
                    return
                else:
                    yield from self._handle(opcode, body, want)
            finished = True
        finally:
            if finished and (not self.report.complete or self.report.problems):
                log.warning("%s", self.report)

    def decode(self, m: BagMessage):
        """Decode a message: FAST_TYPES with gait_support.cdr (named tuples, numeric arrays as
        numpy), the others with mcap_ros2 (attribute access, lists for arrays)."""
        dec = self._decoders.get(m.channel_id)
        if dec is None:
            ch = self.channels[m.channel_id]
            sch = self.schemas.get(ch.schema_id)
            if sch is None or sch.encoding != "ros2msg" or ch.message_encoding != "cdr":
                raise BagError(f"{self.path}: topic {ch.topic} is not ros2msg/cdr")
            text = sch.data.decode()
            fast = _fast_codec(sch.name, text)
            slow = _LazyMcapDecoder(sch.name, text)
            dec = slow if fast is None else _FastDecoder(fast, slow)
            self._decoders[m.channel_id] = dec
        return dec(m.data)

    def _decode_or_bag_error(self, m: BagMessage):
        try:
            return self.decode(m)
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"{self.path}: cannot decode a {m.msgtype} on {m.topic} at "
                           f"log time {m.log_time_ns}: {e}") from None

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, object, int]]:
        """(topic, decoded message, log_time_ns) for every recoverable message, in file order."""
        for m in self.raw_messages(topics):
            yield m.topic, self._decode_or_bag_error(m), m.log_time_ns

    def states(self) -> Iterator:
        """The GaitStates of /gait_support/state, in file order; a BagError if the topic holds
        another type or a message cannot be decoded."""
        for m in self.raw_state_messages():
            yield gait_state(self._decode_or_bag_error(m))

    def raw_state_messages(self) -> Iterator[BagMessage]:
        """The undecoded messages of /gait_support/state (a BagError if it holds another type)."""
        checked = set()  # channel ids of GaitState
        for m in self.raw_messages([T.STATE]):
            if m.channel_id not in checked:
                if normalize_type(m.msgtype or "x/y") != T.GAIT_STATE:
                    raise BagError(f"{self.path}: {T.STATE} holds {m.msgtype or 'no schema'}, "
                                   f"not {T.GAIT_STATE}")
                checked.add(m.channel_id)
            yield m

    def rosbag2_metadata(self) -> dict | None:
        """The parsed ``serialized_metadata`` (after reading), or None if the bag has none."""
        rec = self.metadata.get("rosbag2")
        if not rec or "serialized_metadata" not in rec:
            return None
        return yaml.safe_load(rec["serialized_metadata"])

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_MSG_HEAD = struct.Struct("<BQHIQQ")


def _fast_adder(w):
    """``mcap.writer.Writer.add_message`` without its per-message objects and small writes: the
    same records, index entries and statistics, written straight into its chunk builder (mcap
    1.6's private attributes; None when they are not there, and the public method is used)."""
    try:
        stats = w._Writer__statistics
        size = w._Writer__chunk_size
        finalize = w._Writer__finalize_chunk
        cb = w._Writer__chunk_builder
        if cb is None or not hasattr(cb.record_writer, "_buffer"):
            return None
        stats.channel_message_counts, stats.message_count  # noqa: B018  (present)
    except AttributeError:
        return None
    from mcap.records import MessageIndex
    head = _MSG_HEAD.pack
    op = int(Opcode.MESSAGE)

    def add(channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int):
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        idx = cb.message_indices.get(channel_id)
        if idx is None:
            idx = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = cb.record_writer._buffer
        idx.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(head(op, 22 + len(data), channel_id, sequence, log_time, publish_time))
        buf.write(data)
        if buf.tell() > size:
            finalize()
    return add


def _fast_codec(msgtype: str, text: str):
    """gait_support.cdr's codec for one of FAST_TYPES, or None (another type, or a schema it
    does not handle: mcap_ros2 then)."""
    try:
        if normalize_type(msgtype) not in FAST_TYPES:
            return None
        return cdr.codec(normalize_type(msgtype), text)
    except (cdr.Unsupported, ValueError):
        return None


class _LazyMcapDecoder:
    """mcap_ros2's decoder of one schema, generated on first use."""

    def __init__(self, name: str, text: str):
        self.name, self.text, self.fn = name, text, None

    def __call__(self, data):
        if self.fn is None:
            from mcap_ros2._dynamic import generate_dynamic

            self.fn = generate_dynamic(self.name, self.text)[self.name]
        return self.fn(data)


class _FastDecoder:
    def __init__(self, fast: "cdr.Codec", slow: _LazyMcapDecoder):
        self.fast, self.slow = fast, slow

    def __call__(self, data):
        try:
            return self.fast.decode(data)
        except cdr.Unsupported:  # e.g. big-endian CDR
            return self.slow(data)


def gait_state(msg):
    """A GaitState from a decoded GaitState message: messages.state_from_msg, with a shortcut for
    gait_support.cdr's named tuples (the same values, fewer conversions)."""
    if not isinstance(msg, tuple):
        return state_from_msg(msg)
    from .state import GaitState

    cps, fls = msg.contact_points, msg.foot_loads
    if isinstance(cps, cdr.Records):
        names, feet = cps.column("name"), cps.column("foot")
        cpos, cfor = cps.column("position"), cps.column("force")
    elif cps:
        feet = tuple([c.foot for c in cps])
        cpos = np.array([c.position for c in cps], dtype=float)
        cfor = np.array([c.force for c in cps], dtype=float)
        names = tuple([c.name for c in cps])
    else:
        feet, names, cpos, cfor = (), (), np.zeros((0, 3)), np.zeros((0, 3))
    if isinstance(fls, cdr.Records):
        fnames, bodies = fls.column("foot"), fls.column("body")
        ff, fc = fls.column("force"), fls.column("center_of_pressure")
        ft = fls.column("free_torque")
    elif fls:
        bodies = tuple([f.body for f in fls])
        ff = np.array([f.force for f in fls], dtype=float)
        fc = np.array([f.center_of_pressure for f in fls], dtype=float)
        ft = np.array([f.free_torque for f in fls], dtype=float)
        fnames = tuple([f.foot for f in fls])
    else:
        bodies, fnames, ff, fc, ft = (), (), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
    st = msg.header.stamp
    return GaitState(
        time=float(msg.trial_time), coordinate_names=msg.coordinate_names,
        q=msg.q, qd=msg.qd, qdd=msg.qdd,
        muscle_names=msg.muscle_names, muscle_forces=msg.muscle_forces,
        actuator_names=msg.actuator_names, actuator_forces=msg.actuator_forces,
        contact_names=names, contact_feet=feet if any(feet) else (),
        contact_positions=cpos, contact_forces=cfor,
        foot_names=fnames, foot_bodies=bodies if any(bodies) else (),
        foot_forces=ff, foot_cops=fc, foot_torques=ft,
        model=msg.model, body_weight=float(msg.body_weight),
        stamp_ns=int(st.sec) * 1_000_000_000 + int(st.nanosec))


def read_messages(path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, object, int]]:
    """(topic, decoded message, log_time_ns) of every recoverable message of an MCAP bag."""
    with BagReader(path) as r:
        yield from r.messages(topics)


# --------------------------------------------------------------------------------------------
# The project's streams
# --------------------------------------------------------------------------------------------
def _state_log_time(st, i: int) -> int:
    if st.stamp_ns is not None:
        return int(st.stamp_ns)
    return int(round(float(st.time) * 1e9))


def write_states(path, states: Iterable, chunk_size: int = DEFAULT_CHUNK_SIZE) -> int:
    """Write GaitStates to /gait_support/state (log time: stamp, else trial time); returns count."""
    n = 0
    with BagWriter(path, chunk_size=chunk_size, max_chunk_duration_s=None) as w:
        w.add_topic(T.STATE)
        for i, st in enumerate(states):
            if st.stamp_ns is None and not (math.isfinite(st.time) and 0 <= st.time < 1e9):
                raise BagError(f"{path}: state {i}: time {st.time!r} s cannot be a log time "
                               "(finite, non-negative, below 1e9 s)")
            t = _state_log_time(st, i)
            w.write(T.STATE, state_to_fields(st), t, t)
            n += 1
    return n


def read_states(path) -> Iterator:
    """The GaitStates of /gait_support/state of a bag, in file order."""
    with BagReader(path) as r:
        yield from r.states()


def read_support(path) -> Iterator[tuple]:
    """(Layout, SupportFrame) for each /gait_support/support message, joined by layout_id.

    Frames whose layout has not been seen yet are held back until it comes (a recorder may get the
    latched layout after the first frames); frames whose layout never comes are skipped with a
    warning.
    """
    layouts: dict[int, object] = {}
    pending: deque = deque()
    for topic, msg, _ in read_messages(path, [T.LAYOUT, T.SUPPORT]):
        if topic == T.LAYOUT:
            lay = layout_from_msg(msg)
            layouts[int(msg.layout_id)] = lay
            while pending and int(pending[0].layout_id) in layouts:
                p = pending.popleft()
                lay_p = layouts[int(p.layout_id)]
                yield lay_p, contributions_from_msg(p, lay_p)
        else:
            lay = layouts.get(int(msg.layout_id))
            if lay is None or pending:
                pending.append(msg)
                continue
            yield lay, contributions_from_msg(msg, lay)
    if pending:
        log.warning("%s: %d support frames skipped: their layout (%s) is not in the bag", path,
                    len(pending), ", ".join(sorted({str(int(p.layout_id)) for p in pending})))
