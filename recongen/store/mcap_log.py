"""MCAP logs in Foxglove's own protobuf schemas (foxglove-schemas-protobuf), so Foxglove shows a shard's
clouds, depth images, transforms and events as they are; results without a Foxglove schema are JSON.
Chunks are zstd-compressed (docs/reference.md#storage)."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import register_schema

from recongen import __version__
from recongen.store.records import commit_file, partial_path

LOG_LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR,
              "fatal": Log.FATAL}  # fmt: skip


def _stamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


class McapLog:
    """One MCAP file, written to a temporary name and renamed into place by close()."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = partial_path(self.path)
        self._file = open(self._tmp, "wb")  # noqa: SIM115 - closed by close() or abort()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        try:
            self._writer.start(profile="", library=f"recon-grasp {__version__}")
        except BaseException:
            self.abort()
            raise
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def _channel(self, topic: str, message: Message | None) -> int:
        if topic not in self._channels:
            schema_id, encoding = 0, "json"
            if message is not None:
                name, encoding = message.DESCRIPTOR.full_name, "protobuf"
                if name not in self._schemas:
                    self._schemas[name] = register_schema(self._writer, type(message))
                schema_id = self._schemas[name]
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id
            )
        return self._channels[topic]

    def _add(self, topic: str, message: Message | None, data: bytes, t_ns: int) -> None:
        self._writer.add_message(self._channel(topic, message), log_time=t_ns, data=data, publish_time=t_ns)

    def write(self, topic: str, message: Message, t_ns: int | None = None) -> None:
        """A Foxglove (protobuf) message."""
        self._add(topic, message, message.SerializeToString(), time.time_ns() if t_ns is None else t_ns)

    def json(self, topic: str, record: dict[str, Any], t_ns: int | None = None) -> None:
        """A record with no Foxglove schema (an attempt's outcome, say), as JSON."""
        data = json.dumps(record, separators=(",", ":")).encode()
        self._add(topic, None, data, time.time_ns() if t_ns is None else t_ns)

    def point_cloud(self, topic: str, points: np.ndarray, frame_id: str, t_ns: int | None = None) -> None:
        pts = np.ascontiguousarray(np.asarray(points, dtype="<f4").reshape(-1, 3))
        t = time.time_ns() if t_ns is None else t_ns
        fields = [PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32) for i, n in
                  enumerate("xyz")]  # fmt: skip
        msg = PointCloud(
            timestamp=_stamp(t), frame_id=frame_id, point_stride=12, fields=fields, data=pts.tobytes()
        )
        msg.pose.orientation.w = 1.0
        self.write(topic, msg, t)

    def depth_image(self, topic: str, depth: np.ndarray, frame_id: str, t_ns: int | None = None) -> None:
        """Depth in metres (NaN or 0: no return) as a Kinect driver publishes it: 16UC1 millimetres, 0 where
        there is no return. Half the bytes of 32FC1; the shards keep the exact values."""
        mm = np.nan_to_num(np.asarray(depth, dtype=np.float64) * 1000.0, nan=0.0)
        img = np.ascontiguousarray(np.clip(np.rint(mm), 0, 65535).astype("<u2"))
        t = time.time_ns() if t_ns is None else t_ns
        msg = RawImage(timestamp=_stamp(t), frame_id=frame_id, width=img.shape[1], height=img.shape[0],
                       encoding="16UC1", step=img.shape[1] * 2, data=img.tobytes())  # fmt: skip
        self.write(topic, msg, t)

    def frame_transform(
        self,
        topic: str,
        parent: str,
        child: str,
        translation: np.ndarray,
        quat_xyzw: np.ndarray,
        t_ns: int | None = None,
    ) -> None:
        t = time.time_ns() if t_ns is None else t_ns
        msg = FrameTransform(timestamp=_stamp(t), parent_frame_id=parent, child_frame_id=child)
        msg.translation.x, msg.translation.y, msg.translation.z = map(float, translation)
        msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = map(float, quat_xyzw)
        self.write(topic, msg, t)

    def log(
        self, message: str, level: str = "info", name: str = "recon-grasp", t_ns: int | None = None
    ) -> None:
        t = time.time_ns() if t_ns is None else t_ns
        self.write(
            "/job/events", Log(timestamp=_stamp(t), level=LOG_LEVELS[level], message=message, name=name), t
        )

    def close(self) -> None:
        """Finish the file and rename it into place; on a write error (a full disk) nothing is left behind."""
        try:
            self._writer.finish()
            self._file.close()
            commit_file(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        with contextlib.suppress(OSError):  # closing flushes, which fails again on a full disk
            self._file.close()
        with contextlib.suppress(OSError):
            self._tmp.unlink()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def read_messages(path: Path | str) -> Iterator[tuple[str, str, Any]]:
    """(topic, schema name, message) for every message of a log: Foxglove messages decoded by mcap's protobuf
    decoder (objects of foxglove-schemas-protobuf's classes), JSON records as dicts."""
    decoders = DecoderFactory()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                yield channel.topic, "", json.loads(message.data)
                continue
            decode = decoders.decoder_for(channel.message_encoding, schema)
            if decode is None:
                raise ValueError(f"{path}: no decoder for {channel.message_encoding} on {channel.topic}")
            yield channel.topic, schema.name if schema else "", decode(message.data)


def summarize_mcap(path: Path | str) -> dict[str, Any]:
    """Topics with their schema and message count, from the file's summary section."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise ValueError(f"{path}: no summary section (was the writer finished?)")
    schemas = {sid: s.name for sid, s in summary.schemas.items()}
    counts = summary.statistics.channel_message_counts
    topics = {
        ch.topic: {"schema": schemas.get(ch.schema_id, ""), "messages": int(counts.get(cid, 0))}
        for cid, ch in summary.channels.items()
    }
    return {"messages": int(summary.statistics.message_count), "topics": topics}


def decode_point_cloud(message: Any) -> np.ndarray:
    """The xyz points of a foxglove.PointCloud of float32 x, y, z fields (as `McapLog.point_cloud` writes)."""
    return np.frombuffer(message.data, dtype="<f4").reshape(-1, message.point_stride // 4)[:, :3]
