from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from recongen.store.mcap_log import McapLog, decode_point_cloud, read_messages, summarize_mcap


def test_foxglove_messages_read_back_and_decode(tmp_path: Path) -> None:
    """The log in Foxglove's protobuf schemas: read by the mcap reader and decoded by mcap's protobuf
    decoder from the schemas the file carries, as Foxglove itself would."""
    path = tmp_path / "logs" / "views-00000.mcap"
    points = np.random.default_rng(1).random((50, 3)).astype(np.float32)
    depth = np.linspace(0.5, 2.0, 12, dtype=np.float32).reshape(3, 4)
    with McapLog(path) as log:
        log.point_cloud("/object/cloud", points, "object", t_ns=1)
        log.depth_image("/camera/depth", depth, "camera", t_ns=2)
        log.frame_transform(
            "/grasp/palm", "object", "palm", np.array([0.1, 0.2, 0.3]), np.array([0, 0, 0, 1.0]), 3
        )
        log.log("shard done", "warning", t_ns=4)
        log.json("/grasp/result", {"label": 1, "lift": 0.15}, t_ns=5)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s.encoding for s in summary.schemas.values()}
    assert schemas == {"foxglove.PointCloud": "protobuf", "foxglove.RawImage": "protobuf",
                       "foxglove.FrameTransform": "protobuf", "foxglove.Log": "protobuf"}  # fmt: skip
    encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
    assert encodings["/object/cloud"] == "protobuf" and encodings["/grasp/result"] == "json"
    topics = ["/object/cloud", "/camera/depth", "/grasp/palm"]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = {ch.topic: (sc, m) for sc, ch, _, m in reader.iter_decoded_messages(topics=topics)}
    cloud = decoded["/object/cloud"][1]
    assert [(fd.name, fd.offset, fd.type) for fd in cloud.fields] == [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)]
    np.testing.assert_array_equal(np.frombuffer(cloud.data, "<f4").reshape(-1, 3), points)
    img = decoded["/camera/depth"][1]
    assert (img.width, img.height, img.encoding, img.step) == (4, 3, "16UC1", 8)  # millimetres, as Kinects
    np.testing.assert_array_equal(np.frombuffer(img.data, "<u2").reshape(3, 4), np.rint(depth * 1000))
    tf = decoded["/grasp/palm"][1]
    assert tf.child_frame_id == "palm" and (tf.translation.x, tf.translation.y, tf.translation.z) == (
        0.1,
        0.2,
        0.3,
    )
    assert tf.rotation.w == 1.0 and tf.timestamp.nanos == 3
    summary_ = summarize_mcap(path)
    assert summary_["messages"] == 5
    assert summary_["topics"]["/object/cloud"] == {"schema": "foxglove.PointCloud", "messages": 1}
    msgs = {topic: (schema, msg) for topic, schema, msg in read_messages(path)}
    np.testing.assert_array_equal(decode_point_cloud(msgs["/object/cloud"][1]), points)
    assert msgs["/job/events"][0] == "foxglove.Log"
    assert msgs["/job/events"][1].level == 3 and msgs["/job/events"][1].message == "shard done"
    assert msgs["/grasp/result"][1] == {"label": 1, "lift": 0.15}


def test_failed_writer_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError), McapLog(path) as log:
        log.log("starting")
        raise RuntimeError("boom")
    assert not list(tmp_path.iterdir())
