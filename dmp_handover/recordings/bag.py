"""rosbag2 input and output at the level of raw messages.

Writing (:class:`RecordingWriter`) and reading (:func:`iter_raw_messages`, :func:`read_topics`)
of rosbag2 directory bags with ``rosbags``: MCAP (the Jazzy default) or sqlite3, message
definitions of ROS 2 Jazzy. Messages travel as CDR bytes with their ROS type name, so a ROS
node can record what a raw subscription hands it and replay what it reads without decoding.
Every failure to read a bag raises :class:`~dmp_handover.errors.RecordingError` naming the bag
(and the topic where one is known).
"""

from __future__ import annotations

import functools
from collections.abc import Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import MessageDefinitionFormat, Qos
from rosbags.rosbag2 import ReaderError, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from dmp_handover.errors import RecordingError

STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
_STORAGE_PLUGINS = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_BAG_VERSION = 9  # rosbag2 metadata version written by ROS 2 Jazzy


@functools.cache
def jazzy_typestore() -> Typestore:
    """The ROS 2 Jazzy message definitions (shared, do not register types into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class RawMessage:
    """One message of a bag as stored: topic, ROS type name, log time and CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


class RecordingWriter:
    """Write a rosbag2 directory bag (MCAP by default) from raw CDR bytes or message objects.

    The bag is created when the writer is constructed and finished by :meth:`close` (or by
    leaving a ``with`` block). Connections are declared with :meth:`add_connection` using a ROS
    type name; messages are either CDR bytes (what an ``rclpy`` raw subscription receives) or
    ``rosbags`` message objects of the Jazzy typestore.

    Parameters
    ----------
    path : path-like
        The bag directory to create; it must not exist (its parent is created if needed).
    storage : {"mcap", "sqlite3"}
        Storage plugin. ``"mcap"`` is the ROS 2 Jazzy default.
    compression : {"zstd", None}
        MCAP chunk compression (readable by every MCAP reader). Must be None for sqlite3.
    custom_data : mapping of str to str, optional
        Free key/value pairs stored in ``metadata.yaml``.

    Raises
    ------
    RecordingError
        The path exists already or cannot be created.
    ValueError
        Unknown ``storage`` or ``compression``.

    Examples
    --------
    >>> with RecordingWriter(tmp_path / "robot") as writer:            # doctest: +SKIP
    ...     writer.add_connection("/joint_states", "sensor_msgs/msg/JointState")
    ...     writer.write("/joint_states", stamp_ns, raw_cdr_bytes)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        storage: str = "mcap",
        compression: str | None = "zstd",
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage: expected one of {STORAGES}, got {storage!r}")
        if compression not in ("zstd", None):
            raise ValueError(f"compression: expected 'zstd' or None, got {compression!r}")
        if compression is not None and storage != "mcap":
            raise ValueError("compression: only MCAP storage is compressed; pass None for sqlite3")
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f"recording {self.path}: exists already, not overwriting")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(
            self.path, version=_BAG_VERSION, storage_plugin=_STORAGE_PLUGINS[storage]
        )
        if compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise RecordingError(f"recording {self.path}: cannot be created ({err})") from err
        self._connections: dict[str, Any] = {}
        self._typestores: dict[str, Typestore] = {}
        self._closed = False

    @property
    def topics(self) -> dict[str, str]:
        """The declared topics and their ROS type names."""
        return {topic: conn.msgtype for topic, conn in self._connections.items()}

    def add_connection(
        self,
        topic: str,
        msgtype: str,
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
        qos: Sequence[Qos] = (),
    ) -> None:
        """Declare ``topic`` carrying messages of the ROS type ``msgtype``.

        Parameters
        ----------
        topic : str
            Absolute topic name (starts with ``/``), declared once.
        msgtype : str
            ROS 2 type name ``package/msg/Name``. Types of ROS 2 Jazzy need nothing else.
        msgdef : str, optional
            Full ``ros2msg`` definition (with its ``MSG:`` dependencies) of a type that is not part
            of Jazzy, or to keep the definition of a foreign bag.
        rihs01 : str, optional
            The type hash matching ``msgdef``; computed from it when omitted.
        qos : sequence of rosbags ``Qos``
            Offered QoS profiles to store with the topic.

        Raises
        ------
        ValueError
            Bad topic name, topic declared twice, or a type that is unknown and has no ``msgdef``.
        """
        self._check_open()
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise ValueError(f"topic: expected an absolute topic name, got {topic!r}")
        if topic in self._connections:
            raise ValueError(f"topic: {topic} is declared already")
        store = self._typestore_for(msgtype, msgdef)
        if msgdef is None:
            msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
        if rihs01 is None:
            rihs01 = store.hash_rihs01(msgtype)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=list(qos)
        )
        self._typestores[topic] = store

    def write(
        self, topic: str, timestamp_ns: int, message: bytes | bytearray | memoryview | Any
    ) -> None:
        """Write one message with log time ``timestamp_ns`` (nanoseconds since the epoch).

        Parameters
        ----------
        topic : str
            A declared topic; a ``rosbags`` message object on an undeclared topic declares it.
        timestamp_ns : int
            Log (receive) time, >= 0.
        message : bytes or rosbags message
            CDR bytes of the topic's type, or a message object of the Jazzy typestore.

        Raises
        ------
        ValueError
            Undeclared topic for raw bytes, negative time, or an object of another type.
        TypeError
            ``message`` is neither bytes nor a rosbags message object.
        """
        self._check_open()
        timestamp = int(timestamp_ns)
        if timestamp != timestamp_ns or timestamp < 0:
            raise ValueError(f"timestamp_ns: expected a non-negative integer, got {timestamp_ns!r}")
        if isinstance(message, bytes | bytearray | memoryview):
            if topic not in self._connections:
                raise ValueError(
                    f"topic: {topic} is not declared; call add_connection(topic, msgtype) first"
                )
            data = bytes(message)
        else:
            msgtype = getattr(message, "__msgtype__", None)
            if not isinstance(msgtype, str):
                raise TypeError(
                    "message: expected CDR bytes or a rosbags message object, got "
                    f"{type(message).__name__} (record rclpy messages with raw=True subscriptions)"
                )
            if topic not in self._connections:
                self.add_connection(topic, msgtype)
            declared = self._connections[topic].msgtype
            if msgtype != declared:
                raise ValueError(f"message: topic {topic} carries {declared}, got a {msgtype}")
            data = self._typestores[topic].serialize_cdr(message, msgtype)
        self._writer.write(self._connections[topic], timestamp, data)

    def close(self) -> None:
        """Finish the bag (index, metadata.yaml). Closing twice does nothing."""
        if not self._closed:
            self._closed = True
            self._writer.close()

    def abort(self) -> None:
        """Stop writing after an error; the bag directory is left incomplete."""
        if not self._closed:
            self._closed = True
            self._writer.abort()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"recording {self.path}: writer is closed")

    def _typestore_for(self, msgtype: str, msgdef: str | None) -> Typestore:
        store = jazzy_typestore()
        if msgdef is None:
            if msgtype not in store.types:
                raise ValueError(f"msgtype: {msgtype!r} is not a ROS 2 Jazzy type; pass its msgdef")
            return store
        try:
            types = get_types_from_msg(msgdef, msgtype)
        except (TypesysError, ValueError) as err:
            raise ValueError(f"msgdef: cannot parse the definition of {msgtype} ({err})") from err
        custom = get_typestore(Stores.ROS2_JAZZY)
        custom.register(types)
        return custom


def _describe(path: Path) -> str:
    return f"recording {path}"


@contextmanager
def open_bag(path: str | Path) -> Iterator[AnyReader]:
    """Open a rosbag2 bag (directory, ``.mcap`` or ``.db3``) with errors that name the bag.

    Raises
    ------
    RecordingError
        Missing path, not a bag, unreadable metadata or storage, unknown message definitions.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{_describe(path)}: no such file or directory")
    try:
        reader = AnyReader([path], default_typestore=jazzy_typestore())
        reader.open()
    except (AnyReaderError, ReaderError, TypesysError, FileNotFoundError, OSError, KeyError) as err:
        raise RecordingError(f"{_describe(path)}: not a readable rosbag2 bag ({err})") from err
    except Exception as err:
        raise RecordingError(
            f"{_describe(path)}: corrupt bag ({type(err).__name__}: {err})"
        ) from err
    try:
        yield reader
    finally:
        reader.close()


def read_topics(path: str | Path) -> dict[str, str]:
    """The topics of a bag and their ROS type names.

    Raises
    ------
    RecordingError
        The bag cannot be read, or a topic has connections of several types.
    """
    with open_bag(path) as reader:
        topics: dict[str, str] = {}
        for conn in reader.connections:
            previous = topics.setdefault(conn.topic, conn.msgtype)
            if previous != conn.msgtype:
                raise RecordingError(
                    f"{_describe(Path(path))}, topic {conn.topic}: several message types "
                    f"({previous}, {conn.msgtype})"
                )
        return topics


def iterate_connections(
    reader: Any, path: Path, connections: list[Any], topics: Collection[str]
) -> Iterator[RawMessage]:
    """The raw messages of ``connections`` of an open rosbags reader (``AnyReader`` or
    ``rosbag2.Reader``), log-time order; a corrupt chunk is a RecordingError naming the bag
    and ``topics``."""
    try:
        for conn, timestamp, data in reader.messages(connections=connections):
            yield RawMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))
    except RecordingError:
        raise
    except Exception as err:
        raise RecordingError(
            f"{_describe(path)}, topics {', '.join(sorted(topics))}: corrupt data "
            f"({type(err).__name__}: {err})"
        ) from err


def iter_raw_messages(
    path: str | Path, topics: Collection[str] | None = None
) -> Iterator[RawMessage]:
    """The messages of a bag in log-time order, as stored (CDR bytes and ROS type name).

    For replaying a recording byte for byte (``bag_replay``). The bag is opened and the topics
    are checked before this returns, so a bad bag fails here and not at the first message.

    Parameters
    ----------
    path : path-like
        A rosbag2 directory (MCAP or sqlite3) or a single ``.mcap`` / ``.db3`` file.
    topics : collection of str, optional
        Only these topics (all of them must be in the bag); None for every topic.

    Returns
    -------
    iterator of RawMessage
        ``(topic, msgtype, timestamp_ns, data)`` with non-decreasing ``timestamp_ns``.

    Raises
    ------
    RecordingError
        Unreadable, empty or corrupt bag, or a requested topic that is not in it.
    """
    path = Path(path)
    context = open_bag(path)
    reader = context.__enter__()
    try:
        available = {conn.topic for conn in reader.connections}
        wanted = set(available) if topics is None else set(topics)
        missing = sorted(wanted - available)
        if missing:
            raise RecordingError(f"{_describe(path)}, topic {missing[0]}: not in the bag")
        if reader.message_count == 0:
            raise RecordingError(f"{_describe(path)}: contains no messages")
        connections = [conn for conn in reader.connections if conn.topic in wanted]
    except BaseException:
        context.__exit__(None, None, None)
        raise

    def generate() -> Iterator[RawMessage]:
        try:
            yield from iterate_connections(reader, path, connections, wanted)
        finally:
            context.__exit__(None, None, None)

    return generate()


def copy_recording(
    source: str | Path,
    destination: str | Path,
    *,
    storage: str = "sqlite3",
    compression: str | None = None,
) -> Path:
    """Copy a bag to another storage (e.g. MCAP to sqlite3), messages and definitions unchanged.

    Parameters
    ----------
    source, destination : path-like
        An existing bag; a bag directory to create.
    storage, compression
        As for :class:`RecordingWriter`.

    Returns
    -------
    Path
        ``destination``.

    Raises
    ------
    RecordingError
        The source cannot be read or the destination exists.
    """
    source = Path(source)
    destination = Path(destination)
    with open_bag(source) as reader:
        connections = list(reader.connections)
        with RecordingWriter(destination, storage=storage, compression=compression) as writer:
            for conn in connections:
                if conn.topic in writer.topics:
                    continue
                known = conn.msgtype in jazzy_typestore().types
                if known and conn.digest in ("", jazzy_typestore().hash_rihs01(conn.msgtype)):
                    writer.add_connection(conn.topic, conn.msgtype)
                elif conn.msgdef.format == MessageDefinitionFormat.MSG:
                    writer.add_connection(
                        conn.topic,
                        conn.msgtype,
                        msgdef=conn.msgdef.data,
                        rihs01=conn.digest or None,
                    )
                else:
                    raise RecordingError(
                        f"{_describe(source)}, topic {conn.topic}: type {conn.msgtype} differs "
                        "from ROS 2 Jazzy and has no .msg definition to copy"
                    )
            for message in iterate_connections(reader, source, connections,
                                               {c.topic for c in connections}):
                writer.write(message.topic, message.timestamp_ns, message.data)
    return destination


# metadata.yaml entries that describe how the file was written rather than what it holds
_METADATA_WRITER_FIELDS = frozenset({"ros_distro", "version"})


def _bag_metadata(path: Path) -> dict[str, Any]:
    metadata_file = path / "metadata.yaml"
    try:
        info = yaml.safe_load(metadata_file.read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise RecordingError(f"{_describe(path)}: unreadable metadata.yaml ({err})") from err
    return {key: value for key, value in info.items() if key not in _METADATA_WRITER_FIELDS}


def recording_differences(first: str | Path, second: str | Path) -> list[str]:
    """How the contents of two rosbag2 directories differ; empty if they hold the same.

    Compares what a recording means, not how its storage file was compressed: the topics and
    their types, every message's topic, log time and serialized (CDR) bytes in log-time order,
    and the ``metadata.yaml`` entries (counts, times, topics, QoS, type hashes, custom data),
    leaving out only the writer's own ``ros_distro`` and format ``version``. A compressor
    upgrade that changes the ``.mcap`` bytes is no difference; a changed message is.

    Returns
    -------
    list of str
        One line per difference found (at most the first differing message is reported).

    Raises
    ------
    RecordingError
        Either recording cannot be read.
    """
    first, second = Path(first), Path(second)
    differences: list[str] = []
    meta_a, meta_b = _bag_metadata(first), _bag_metadata(second)
    for key in sorted(set(meta_a) | set(meta_b)):
        if meta_a.get(key) != meta_b.get(key):
            differences.append(f"metadata.yaml {key}: {meta_a.get(key)!r} != {meta_b.get(key)!r}")
    topics_a, topics_b = read_topics(first), read_topics(second)
    if topics_a != topics_b:
        differences.append(f"topics: {topics_a} != {topics_b}")
        return differences
    index = -1
    for index, (a, b) in enumerate(
        zip(iter_raw_messages(first), iter_raw_messages(second), strict=False)
    ):
        if a != b:
            differences.append(
                f"message {index}: {a.topic} at {a.timestamp_ns} ns ({len(a.data)} bytes) != "
                f"{b.topic} at {b.timestamp_ns} ns ({len(b.data)} bytes)"
            )
            return differences
    count_a = sum(1 for _ in iter_raw_messages(first))
    count_b = sum(1 for _ in iter_raw_messages(second))
    if count_a != count_b:
        differences.append(f"message count: {count_a} != {count_b} (same first {index + 1})")
    return differences
