"""rosbag2-compatible MCAP bags without ROS: write (recorder), read (replay, tests), repair.

A bag is a directory with `metadata.yaml` and one `<name>_0.mcap` file: profile "ros2", schemas in
"ros2msg" encoding with the full concatenated message definitions, CDR payloads, and the rosbag2
`offered_qos_profiles` per channel, so that `ros2 bag info/play`, rosbags and mcap tools read it.
"""
from __future__ import annotations

import io
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Schema
from mcap.writer import CompressionType, Writer

from ems_dp.errors import EmsDpError

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80 + "\n"


def _share_dirs() -> list[Path]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    return dirs


def find_msg_file(pkg: str, name: str, share_dirs: list[Path] | None = None) -> Path:
    for d in share_dirs or _share_dirs():
        p = d / pkg / "msg" / f"{name}.msg"
        if p.is_file():
            return p
    raise FileNotFoundError(f"message definition {pkg}/msg/{name} not found under AMENT_PREFIX_PATH")


def _deps(text: str, pkg: str) -> list[tuple[str, str]]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        base = re.sub(r"\[.*\]$", "", parts[0])
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES or base.startswith("string<=") or base.startswith("wstring<="):
            continue
        if "/" in base:
            dp, dn = base.split("/")[0], base.split("/")[-1]
        elif base == "Header":
            dp, dn = "std_msgs", "Header"
        else:
            dp, dn = pkg, base
        out.append((dp, dn))
    return out


def full_definition(type_name: str, share_dirs: list[Path] | None = None) -> str:
    """Concatenated ros2msg definition (main text, then every dependency once, rosbag2 style)."""
    pkg, _, name = type_name.split("/")
    main = find_msg_file(pkg, name, share_dirs).read_text()
    seen: list[tuple[str, str]] = []
    stack = _deps(main, pkg)
    while stack:
        dep = stack.pop(0)
        if dep in seen:
            continue
        seen.append(dep)
        stack.extend(_deps(find_msg_file(*dep, share_dirs).read_text(), dep[0]))
    text = main
    for dp, dn in seen:
        text += "\n" + SEPARATOR + f"MSG: {dp}/{dn}\n" + find_msg_file(dp, dn, share_dirs).read_text()
    return text


def qos_yaml(reliable: bool, transient_local: bool, depth: int, keep_all: bool = False) -> str:
    """rosbag2's offered_qos_profiles string for one publisher (rmw enums: history 1 keep-last, 2 keep-all)."""
    prof = [{"history": 2 if keep_all else 1, "depth": depth, "reliability": 1 if reliable else 2,
             "durability": 1 if transient_local else 2,
             "deadline": {"sec": 2147483647, "nsec": 4294967295},
             "lifespan": {"sec": 2147483647, "nsec": 4294967295}, "liveliness": 1,
             "liveliness_lease_duration": {"sec": 2147483647, "nsec": 4294967295},
             "avoid_ros_namespace_conventions": False}]
    return yaml.safe_dump(prof, sort_keys=False)


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: str
    count: int = 0


COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class BagWriter:
    """Writes a rosbag2 directory with one chunked MCAP file (compression: one of COMPRESSION)."""

    def __init__(self, directory, chunk_size: int = 1 << 20, compression: str = "zstd"):
        if compression not in COMPRESSION:
            raise EmsDpError(f"compression must be one of {', '.join(COMPRESSION)}, got {compression!r}")
        if not (isinstance(chunk_size, int) and chunk_size > 0):
            raise EmsDpError(f"chunk_size must be a positive number of bytes, got {chunk_size!r}")
        self.dir = Path(directory)
        if self.dir.exists() and any(self.dir.iterdir()):
            raise FileExistsError(f"bag directory {self.dir} exists and is not empty")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.dir.name}_0.mcap"
        self._fh = open(self.dir / self.file_name, "wb")
        comp = COMPRESSION[compression]
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=comp)
        self._w.start(profile="ros2", library="ems_dp")
        self.compression = compression
        self.topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self.t_min: int | None = None
        self.t_max: int | None = None
        self.closed = False

    def add_topic(self, name: str, type_name: str, definition: str, qos: str) -> None:
        if type_name not in self._schemas:
            self._schemas[type_name] = self._w.register_schema(name=type_name, encoding="ros2msg",
                                                                data=definition.encode())
        cid = self._w.register_channel(topic=name, message_encoding="cdr", schema_id=self._schemas[type_name],
                                       metadata={"offered_qos_profiles": qos})
        self.topics[name] = _Topic(name, type_name, cid, qos)

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS: a crash after this loses nothing before it."""
        if not self.closed:
            self._w.flush()

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        t = self.topics[topic]
        self._w.add_message(channel_id=t.channel_id, log_time=log_time_ns, data=data,
                            publish_time=log_time_ns, sequence=t.count)
        t.count += 1
        self.t_min = log_time_ns if self.t_min is None else min(self.t_min, log_time_ns)
        self.t_max = log_time_ns if self.t_max is None else max(self.t_max, log_time_ns)

    def close(self, custom: dict | None = None) -> None:
        """Finish the MCAP file (index, summary) and write metadata.yaml; custom: string entries for both
        (an MCAP metadata record "ems_dp" and metadata.yaml's custom_data)."""
        if self.closed:
            return
        if custom:
            self._w.add_metadata("ems_dp", {k: str(v) for k, v in custom.items()})
        self._w.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        write_metadata(self.dir, [self.file_name], [(t.name, t.type, t.qos, t.count) for t in self.topics.values()],
                       self.t_min or 0, self.t_max or 0, self.compression,
                       {k: str(v) for k, v in (custom or {}).items()})
        self.closed = True


def write_metadata(directory: Path, files: list[str], topics: list[tuple[str, str, str, int]], t_min: int,
                   t_max: int, compression: str = "zstd", custom: dict | None = None) -> None:
    """rosbag2 metadata.yaml (format version 9); custom: more custom_data entries (strings)."""
    total = sum(t[3] for t in topics)
    meta = {"rosbag2_bagfile_information": {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(t_max - t_min)},
        "starting_time": {"nanoseconds_since_epoch": int(t_min)},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": n, "type": ty, "serialization_format": "cdr",
                                "offered_qos_profiles": q, "type_description_hash": ""},
             "message_count": c} for n, ty, q, c in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": files,
        "files": [{"path": f, "starting_time": {"nanoseconds_since_epoch": int(t_min)},
                   "duration": {"nanoseconds": int(t_max - t_min)}, "message_count": total} for f in files],
        "custom_data": {"mcap_compression": compression, "writer": "ems_dp", **(custom or {})},
        "ros_distro": "jazzy",
    }}
    tmp = directory / "metadata.yaml.tmp"
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    os.replace(tmp, directory / "metadata.yaml")


def mcap_file(bag: Path) -> Path:
    bag = Path(bag)
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{bag}: no .mcap file in the bag directory")
    return files[0]


def _complete(path: Path) -> bool:
    """True if the MCAP file ends with its footer magic (closed cleanly)."""
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() < 16:
            return False
        fh.seek(-8, os.SEEK_END)
        return fh.read(8) == b"\x89MCAP0\r\n"


# the errors a damaged file raises while it is parsed or decompressed (zstandard's ZstdError included)
def _damage_errors():
    from mcap.exceptions import McapError
    errors = [McapError, EOFError, ValueError, OSError, struct.error, KeyError, IndexError]
    try:
        import zstandard
        errors.append(zstandard.ZstdError)
    except ImportError:
        pass
    return tuple(errors)


def _chunk_records(chunk, errors):
    """The records of a chunk, and whether the chunk is damaged. A damaged chunk's messages are none of
    them trusted, as a corruption that decompresses without an error decodes into wrong values (a step
    index of 4e9): only its schemas and channels are kept, as far as they parse."""
    import zlib
    from mcap.records import Channel, Message
    from mcap.stream_reader import ReadDataStream
    data = b""
    damaged = False
    if chunk.compression == "zstd":
        import zstandard
        d = zstandard.ZstdDecompressor().decompressobj()
        try:
            for i in range(0, len(chunk.data), 1 << 14):
                data += d.decompress(chunk.data[i:i + (1 << 14)])
        except errors:
            damaged = True
    elif chunk.compression in ("", "none"):
        data = chunk.data
    else:
        return [], True
    damaged = damaged or len(data) != chunk.uncompressed_size or (
        chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc)
    stream = ReadDataStream(io.BytesIO(data))
    out = []
    try:
        while stream.count + 9 <= len(data):
            opcode, length = stream.read1(), stream.read8()
            if stream.count + length > len(data):
                damaged = True
                break
            if opcode == 0x03:          # schema
                out.append(Schema.read(stream))
            elif opcode == 0x04:        # channel
                out.append(Channel.read(stream))
            elif opcode == 0x05:
                out.append(Message.read(stream, length))
            else:
                stream.read(length)
    except errors:
        damaged = True
    if damaged:
        out = [r for r in out if not isinstance(r, Message)]
    return out, damaged


def recover(path: Path):
    """Schemas, channels and messages of an MCAP file, as far as it can be read: up to its last complete
    record (a recorder that was killed), and past a damaged chunk (a corrupted file: the messages of the
    chunks before and after it). Returns (schemas, channels, messages, truncated, damaged_chunks)."""
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader
    errors = _damage_errors()
    schemas, channels, messages = {}, {}, []
    truncated = False
    damaged_chunks = 0
    with open(path, "rb") as fh:
        records = iter(StreamReader(fh, emit_chunks=True).records)
        while True:
            try:
                rec = next(records)
            except StopIteration:
                break
            except errors:
                truncated = True
                break
            inner = [rec]
            if isinstance(rec, Chunk):
                inner, bad = _chunk_records(rec, errors)
                damaged_chunks += bad
            for r in inner:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message):
                    messages.append(r)
    return schemas, channels, messages, truncated, damaged_chunks


def topic_matches(name: str, wanted: str) -> bool:
    """Whether the resolved topic `name` in a bag is `wanted`: an absolute name exactly, a relative one
    (the contract's names) in any namespace."""
    if wanted.startswith("/"):
        return name == wanted
    return name == "/" + wanted or name.endswith("/" + wanted)


def read_messages(bag, topics=None, damage: dict | None = None):
    """Yield (topic, decoded message, log_time_ns) from a bag, decoding CDR from the stored schemas.

    topics: names to read (see topic_matches), None = all. Needs no ROS installation (mcap-ros2-support's
    dynamic decoder). A file that was not closed (the recorder was killed) is read up to its last
    complete chunk; a damaged one as far as `recover` can. damage (a dict): filled with `truncated`,
    `damaged_chunks` and `undecodable` (messages whose data did not decode) where the file was not read
    whole through its index.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = mcap_file(bag)
    errors = _damage_errors()
    damage = {} if damage is None else damage
    damage.update(truncated=False, damaged_chunks=0, undecodable=0)

    def wanted(name: str) -> bool:
        return topics is None or any(topic_matches(name, w) for w in topics)

    if _complete(path):
        # all or nothing through the index (decoded before any is handed out): a file that fails is damaged
        try:
            with open(path, "rb") as fh:
                reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                summary = reader.get_summary()
                names = None
                if topics is not None and summary is not None:
                    names = [ch.topic for ch in summary.channels.values() if wanted(ch.topic)]
                    if not names:
                        return
                got = [(channel.topic, decoded, message.log_time)
                       for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=names)
                       if wanted(channel.topic)]
        except errors:
            got = None
        if got is not None:
            yield from got
            return
    schemas, channels, messages, truncated, bad = recover(path)
    damage.update(truncated=truncated, damaged_chunks=bad)
    factory = DecoderFactory()
    decoders = {}
    for m in messages:
        ch = channels.get(m.channel_id)
        if ch is None or not wanted(ch.topic) or ch.schema_id not in schemas:
            continue
        try:
            if ch.id not in decoders:
                decoders[ch.id] = factory.decoder_for(ch.message_encoding, schemas[ch.schema_id])
            decoded = decoders[ch.id](m.data)
        except errors:
            damage["undecodable"] += 1
            continue
        yield ch.topic, decoded, m.log_time


def repair(bag) -> dict:
    """Rewrite a bag whose recorder died: every complete message into a new indexed MCAP, metadata.yaml.

    The damaged file is kept beside it as `<name>.mcap.damaged`. Returns message counts, whether the file
    had been closed (footer present) and whether it ended inside a record (truncated).
    """
    bag = Path(bag)
    path = mcap_file(bag)
    was_closed = _complete(path)
    schemas, channels, messages, truncated, damaged_chunks = recover(path)
    if not channels:
        raise EmsDpError(f"{path}: no channel could be recovered")
    damaged = path.with_name(path.name + ".damaged")
    os.replace(path, damaged)
    tmp = path.with_name(path.name + ".tmp")
    counts = {}
    t_min = min((m.log_time for m in messages), default=0)
    t_max = max((m.log_time for m in messages), default=0)
    with open(tmp, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="ems_dp repair")
        sid = {k: w.register_schema(name=s.name, encoding=s.encoding, data=s.data) for k, s in schemas.items()}
        cid = {k: w.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                     schema_id=sid.get(c.schema_id, 0), metadata=dict(c.metadata))
               for k, c in channels.items()}
        for m in messages:
            w.add_message(channel_id=cid[m.channel_id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        w.finish()
    os.replace(tmp, path)
    topics = [(c.topic, schemas[c.schema_id].name if c.schema_id in schemas else "", c.metadata.get(
        "offered_qos_profiles", ""), counts.get(k, 0)) for k, c in channels.items()]
    if bag.is_dir():
        write_metadata(bag, [path.name], topics, t_min, t_max)
    return {"messages": len(messages), "was_closed": was_closed, "truncated": truncated,
            "damaged_chunks": damaged_chunks,
            "topics": {t[0]: t[3] for t in topics},
            "damaged_copy": str(damaged)}
