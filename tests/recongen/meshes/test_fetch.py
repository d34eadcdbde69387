"""Fetching YCB archives from an HTTP server on 127.0.0.1 that the test starts (the real host is never asked):
a good archive unpacks into the dir source's layout, a corrupted one is refused with nothing unpacked, and a
download cut off resumes from where it stopped."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from recongen.meshes.fetch import (
    FetchError,
    NotOnServer,
    fetch_ycb,
    read_registry,
    ycb_archive,
    ycb_objects,
)
from recongen.meshes.sources import discover_dir
from tests.http_host import Host, ycb_tgz


def test_a_good_archive_unpacks_into_the_dir_sources_layout(
    ycb_host: tuple[Host, str], tmp_path: Path
) -> None:
    state, base = ycb_host
    state.files["/data/objects.json"] = b'{"objects": ["025_mug", "011_banana"]}'
    for name in ("025_mug", "011_banana"):
        state.files[f"/data/google/{ycb_archive(name)}"] = ycb_tgz(name)
    names = ycb_objects(base)
    assert names == ["025_mug", "011_banana"]
    got = fetch_ycb(names, tmp_path / "ycb", base)
    assert [f.unpacked for f in got] == [True, True]
    entries = discover_dir(tmp_path / "ycb", "ycb")
    assert [e.mesh_id for e in entries] == ["ycb/011_banana", "ycb/025_mug"]
    assert all(e.mesh_file.endswith("google_16k/textured.obj") for e in entries)
    registry = read_registry(tmp_path / "ycb" / ".cache" / "registry.txt")
    mug = state.files[f"/data/google/{ycb_archive('025_mug')}"]
    assert registry[ycb_archive("025_mug")] == hashlib.sha256(mug).hexdigest()
    asked = len(state.ranges)
    again = fetch_ycb(names, tmp_path / "ycb", base)  # cached and unpacked: the server is not asked again
    assert [f.unpacked for f in again] == [False, False] and len(state.ranges) == asked


def test_a_corrupted_archive_is_refused_and_nothing_is_unpacked(
    ycb_host: tuple[Host, str], tmp_path: Path
) -> None:
    state, base = ycb_host
    good = ycb_tgz("025_mug")
    state.files[f"/data/google/{ycb_archive('025_mug')}"] = good[:-40] + bytes(40)  # the tail zeroed
    registry = {ycb_archive("025_mug"): hashlib.sha256(good).hexdigest()}
    with pytest.raises(FetchError, match="checksum refused, nothing unpacked"):
        fetch_ycb(["025_mug"], tmp_path / "ycb", base, registry=registry)
    assert not (tmp_path / "ycb" / "025_mug").exists()
    assert not list((tmp_path / "ycb" / ".cache").glob("025_mug*"))  # no archive kept to be trusted later
    with pytest.raises(NotOnServer, match="404"):
        fetch_ycb(["999_nothing"], tmp_path / "ycb", base)


def test_an_interrupted_download_resumes_where_it_stopped(ycb_host: tuple[Host, str], tmp_path: Path) -> None:
    state, base = ycb_host
    path = f"/data/google/{ycb_archive('025_mug')}"
    # a texture of random bytes: an archive long enough to be cut mid-way
    state.files[path] = data = ycb_tgz("025_mug", np.random.default_rng(0).bytes(300_000))
    state.cut_once.add(path)
    with pytest.raises(FetchError, match="run the same command again"):
        fetch_ycb(["025_mug"], tmp_path / "ycb", base, retries=0)
    part = tmp_path / "ycb" / ".cache" / f"{ycb_archive('025_mug')}.part"
    kept = part.stat().st_size
    assert 0 < kept < len(data) and not (tmp_path / "ycb" / "025_mug").exists()
    registry = {ycb_archive("025_mug"): hashlib.sha256(data).hexdigest()}
    got = fetch_ycb(["025_mug"], tmp_path / "ycb", base, registry=registry)
    assert state.ranges[-1] == f"bytes={kept}-"  # only the rest was asked for
    assert got[0].sha256 == registry[ycb_archive("025_mug")] and got[0].unpacked
    assert (tmp_path / "ycb" / "025_mug" / "google_16k" / "textured.obj").is_file() and not part.exists()
