"""MCAP logs with Foxglove schemas (JSON encoding), so any shard's log opens in Foxglove."""

from __future__ import annotations

import base64
import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from recongen import __version__
from recongen.store.records import commit_file, partial_path

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_BYTES = {"type": "string", "contentEncoding": "base64"}

FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PointCloud": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}},
        "point_stride": {"type": "integer", "minimum": 0},
        "fields": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "name": {"type": "string"},
                    "offset": {"type": "integer"},
                    "type": {"type": "integer"},
                },
            },
        },
        "data": _BYTES,
    },
    "foxglove.RawImage": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "encoding": {"type": "string"},
        "step": {"type": "integer"},
        "data": _BYTES,
    },
    "foxglove.FrameTransform": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VEC3,
        "rotation": _QUAT,
    },
    "foxglove.Log": {
        "timestamp": _TIME,
        "level": {"type": "integer"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
FLOAT32 = 7  # foxglove.NumericType.FLOAT32


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _b64(arr: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(arr).tobytes()).decode("ascii")


class McapLog:
    """One MCAP file, written to a temporary name and renamed into place by close()."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = partial_path(self.path)
        self._file = open(self._tmp, "wb")  # noqa: SIM115 - closed by close() or abort()
        self._writer = Writer(self._file)
        try:
            self._writer.start(profile="", library=f"recon-grasp {__version__}")
        except BaseException:
            self.abort()
            raise
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def _channel(self, topic: str, schema: str | None) -> int:
        if topic not in self._channels:
            schema_id = 0
            if schema is not None:
                if schema not in self._schemas:
                    body = {"title": schema, "type": "object", "properties": FOXGLOVE_SCHEMAS[schema]}
                    self._schemas[schema] = self._writer.register_schema(
                        name=schema, encoding="jsonschema", data=json.dumps(body).encode()
                    )
                schema_id = self._schemas[schema]
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        return self._channels[topic]

    def write(self, topic: str, schema: str | None, message: dict[str, Any], t_ns: int | None = None) -> None:
        t = time.time_ns() if t_ns is None else t_ns
        data = json.dumps(message, separators=(",", ":")).encode()
        self._writer.add_message(self._channel(topic, schema), log_time=t, data=data, publish_time=t)

    def point_cloud(self, topic: str, points: np.ndarray, frame_id: str, t_ns: int | None = None) -> None:
        pts = np.asarray(points, dtype="<f4").reshape(-1, 3)
        t = time.time_ns() if t_ns is None else t_ns
        msg = {
            "timestamp": _stamp(t),
            "frame_id": frame_id,
            "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
            "point_stride": 12,
            "fields": [{"name": n, "offset": 4 * i, "type": FLOAT32} for i, n in enumerate("xyz")],
            "data": _b64(pts),
        }
        self.write(topic, "foxglove.PointCloud", msg, t)

    def depth_image(self, topic: str, depth: np.ndarray, frame_id: str, t_ns: int | None = None) -> None:
        img = np.asarray(depth, dtype="<f4")
        t = time.time_ns() if t_ns is None else t_ns
        msg = {
            "timestamp": _stamp(t),
            "frame_id": frame_id,
            "width": int(img.shape[1]),
            "height": int(img.shape[0]),
            "encoding": "32FC1",
            "step": int(img.shape[1]) * 4,
            "data": _b64(img),
        }
        self.write(topic, "foxglove.RawImage", msg, t)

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
        msg = {
            "timestamp": _stamp(t),
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": dict(zip("xyz", map(float, translation), strict=True)),
            "rotation": dict(zip("xyzw", map(float, quat_xyzw), strict=True)),
        }
        self.write(topic, "foxglove.FrameTransform", msg, t)

    def log(
        self, message: str, level: str = "info", name: str = "recon-grasp", t_ns: int | None = None
    ) -> None:
        t = time.time_ns() if t_ns is None else t_ns
        msg = {"timestamp": _stamp(t), "level": LOG_LEVELS[level], "message": message, "name": name}
        self.write("/job/events", "foxglove.Log", {**msg, "file": "", "line": 0}, t)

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


def read_messages(path: Path | str) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """(topic, schema name, decoded JSON message) for every message of an MCAP log."""
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            yield channel.topic, schema.name if schema else "", json.loads(message.data)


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


def decode_point_cloud(message: dict[str, Any]) -> np.ndarray:
    """The xyz points of a foxglove.PointCloud message written by `McapLog.point_cloud`."""
    raw = base64.b64decode(message["data"])
    return np.frombuffer(raw, dtype="<f4").reshape(-1, message["point_stride"] // 4)[:, :3]
