from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from pipelines.engine.timings import time_spent, time_summary, timed, timings_path


def test_each_run_of_a_part_adds_its_seconds_and_the_sums_keep_the_order_parts_first_ran(
    tmp_path: Path,
) -> None:
    for part in ("grasps", "pointsdf", "grasps"):  # the grasps stage resumed after training began
        with timed(tmp_path, part):
            time.sleep(0.02)
    lines = [json.loads(t) for t in timings_path(tmp_path).read_text().splitlines()]
    assert [line["part"] for line in lines] == ["grasps", "pointsdf", "grasps"]
    assert all(line["finished"] and line["seconds"] >= 0.02 for line in lines)
    spent = time_spent(tmp_path)
    assert list(spent) == ["grasps", "pointsdf"]
    assert spent["grasps"] == pytest.approx(lines[0]["seconds"] + lines[2]["seconds"])
    minutes = sum(spent.values()) / 60
    assert time_summary(spent) == f"{minutes:.1f} min: grasps {spent['grasps'] / 60:.1f}, pointsdf 0.0"


def test_a_part_stopped_by_an_error_still_counts_and_the_error_goes_on(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt), timed(tmp_path, "views"):
        raise KeyboardInterrupt
    (line,) = [json.loads(t) for t in timings_path(tmp_path).read_text().splitlines()]
    assert line["part"] == "views" and line["finished"] is False


def test_a_line_cut_short_by_a_kill_is_left_out(tmp_path: Path) -> None:
    with timed(tmp_path, "meshes"):
        pass
    with timings_path(tmp_path).open("a") as f:
        f.write('{"part": "grasps", "seco')  # kill -9 mid-write
    with timed(tmp_path, "views"):  # the next command appends after the torn line
        pass
    assert list(time_spent(tmp_path)) == ["meshes", "views"]


def test_timings_that_cannot_be_written_leave_an_error_on_its_way_out_as_it_was(tmp_path: Path) -> None:
    (tmp_path / "logs").write_text("a file where the logs folder should be")
    with pytest.raises(KeyboardInterrupt), timed(tmp_path, "trials"):  # Ctrl-C stays Ctrl-C
        raise KeyboardInterrupt
    with pytest.raises(OSError), timed(tmp_path, "trials"):  # a finished part reports its failed write
        pass
    assert time_spent(tmp_path) == {} and time_summary({}) == ""
