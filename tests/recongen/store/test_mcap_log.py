from pathlib import Path

import numpy as np
import pytest

from recongen.store.mcap_log import McapLog, decode_point_cloud, read_messages, summarize_mcap


def test_foxglove_messages_read_back_and_decode(tmp_path: Path) -> None:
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
        log.write("/grasp/result", None, {"label": 1, "lift": 0.15}, t_ns=5)
    summary = summarize_mcap(path)
    assert summary["messages"] == 5
    assert summary["topics"]["/object/cloud"] == {"schema": "foxglove.PointCloud", "messages": 1}
    assert summary["topics"]["/camera/depth"]["schema"] == "foxglove.RawImage"
    msgs = {topic: (schema, msg) for topic, schema, msg in read_messages(path)}
    np.testing.assert_array_equal(decode_point_cloud(msgs["/object/cloud"][1]), points)
    img = msgs["/camera/depth"][1]
    assert (img["width"], img["height"], img["encoding"], img["step"]) == (4, 3, "32FC1", 16)
    import base64

    np.testing.assert_array_equal(np.frombuffer(base64.b64decode(img["data"]), "<f4").reshape(3, 4), depth)
    tf = msgs["/grasp/palm"][1]
    assert tf["child_frame_id"] == "palm" and tf["translation"] == {"x": 0.1, "y": 0.2, "z": 0.3}
    assert msgs["/job/events"] == ("foxglove.Log", msgs["/job/events"][1])
    assert msgs["/job/events"][1]["level"] == 3 and msgs["/job/events"][1]["message"] == "shard done"
    assert msgs["/grasp/result"][1] == {"label": 1, "lift": 0.15}


def test_failed_writer_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError), McapLog(path) as log:
        log.log("starting")
        raise RuntimeError("boom")
    assert not list(tmp_path.iterdir())
