"""Fetching the YCB objects' meshes from the YCB project's public archive into the layout the `dir` source
reads (`<to>/<object>/google_16k/textured.obj`, ...), with pooch: a cache of the archives, sha256 checks
against a registry, and downloads that resume where an interrupted one stopped (docs/datasets.md).

The archive layout (the YCB project's own download script): `<base>/objects.json` lists the objects as
{"objects": [name, ...]}; `<base>/google/<name>_google_16k.tgz` unpacks to `<name>/google_16k/`.
"""

from __future__ import annotations

import shutil
import tarfile
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pooch
import requests

from recongen.store.records import atomic_output

YCB_BASE_URL = "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/"
REGISTRY = "registry.txt"
"""In the cache: one `archive sha256` line per archive fetched, written on first download (the YCB host
publishes no checksums) and checked on every later one; a user's own `--registry` is checked first."""
CHUNK = 1 << 16


class FetchError(Exception):
    """A fetch that cannot go on: a refused checksum, a bad archive, a download cut off too often."""


class NotOnServer(FetchError):
    """A name the archive does not have: the user's input."""


def ycb_archive(name: str) -> str:
    """The google_16k archive's file name of a YCB object."""
    return f"{name}_google_16k.tgz"


class ResumingDownloader:
    """A pooch downloader that streams into `<cache>/<archive>.part` and, when a part is already there from
    an interrupted run, asks the server for the rest with an HTTP Range request (a server that ignores it
    sends the whole file again, which then replaces the part)."""

    def __init__(self, part: Path, timeout: float = 60.0):
        self.part, self.timeout = part, timeout

    def __call__(self, url: str, output_file: Any, pooch_obj: Any) -> None:
        have = self.part.stat().st_size if self.part.exists() else 0
        headers = {"Range": f"bytes={have}-"} if have else {}
        with requests.get(url, headers=headers, stream=True, timeout=self.timeout) as r:
            if r.status_code == 404:
                raise NotOnServer(f"{url}: not on the server (HTTP 404)")
            if r.status_code != 416:  # 416: the part already holds the whole file
                r.raise_for_status()
                with self.part.open("ab" if r.status_code == 206 else "wb") as f:
                    for block in r.iter_content(CHUNK):
                        f.write(block)
        shutil.move(self.part, output_file)  # pooch checks the hash of the whole file before keeping it


@dataclass
class Fetched:
    name: str
    archive: Path
    sha256: str
    unpacked: bool
    """False when the object's folder was already complete."""


def read_registry(path: Path) -> dict[str, str]:
    """`archive sha256` lines (blank lines and # comments skipped)."""
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            parts = line.split()
            if len(parts) != 2:
                raise FetchError(f"{path}: each line is 'archive sha256', got {line!r}")
            out[parts[0]] = parts[1].lower()
    return out


def ycb_objects(base_url: str, timeout: float = 60.0) -> list[str]:
    """Every object the archive lists in its objects.json."""
    url = base_url.rstrip("/") + "/objects.json"
    with requests.get(url, timeout=timeout) as r:
        if r.status_code == 404:
            raise NotOnServer(f"{url}: no object list on the server (HTTP 404)")
        r.raise_for_status()
        try:
            names = r.json()["objects"]
        except (ValueError, KeyError, TypeError) as err:
            raise FetchError(f"{url}: not a YCB objects.json ({err})") from None
    return [str(n) for n in names]


def fetch_ycb(
    names: list[str],
    to: Path,
    base_url: str = YCB_BASE_URL,
    registry: dict[str, str] | None = None,
    cache: Path | None = None,
    on_object: Callable[[str, int, int], None] | None = None,
    retries: int = 2,
) -> list[Fetched]:
    """Download (or take from the cache) each object's google_16k archive, check its sha256 against
    `registry` or the cache's own record, check that it unpacks to `<name>/google_16k/` with a mesh, and
    unpack it into `to`. An archive whose checksum is refused is deleted and nothing of it is unpacked; a
    download cut off is resumed, up to `retries` times here and again by the next call."""
    cache = cache or to / ".cache"
    cache.mkdir(parents=True, exist_ok=True)
    pooch.get_logger().setLevel("WARNING")  # the caller reports progress; pooch would say each download too
    known = read_registry(cache / REGISTRY) if (cache / REGISTRY).is_file() else {}
    given = registry or {}
    out = []
    for i, name in enumerate(names):
        archive = ycb_archive(name)
        if on_object:
            on_object(name, i, len(names))
        want = given.get(archive) or known.get(archive)
        url = base_url.rstrip("/") + "/google/" + archive
        downloader = ResumingDownloader(cache / f"{archive}.part")
        for attempt in range(retries + 1):
            try:
                path = Path(pooch.retrieve(url, f"sha256:{want}" if want else None, fname=archive,
                                           path=cache, downloader=downloader))  # fmt: skip
                break
            except ValueError as err:  # pooch's hash mismatch; it has deleted the download
                raise FetchError(
                    f"{archive}: checksum refused, nothing unpacked ({_first_line(err)})"
                ) from None
            except requests.RequestException as err:  # the part is kept: the next attempt resumes it
                if attempt == retries:
                    raise FetchError(f"{archive}: download failed ({_first_line(err)}); run the same "
                                     "command again to resume it") from None  # fmt: skip
        sha = want or pooch.file_hash(str(path))  # pooch has checked a known hash, of a cached file too
        if archive not in known:
            known[archive] = sha
            _write_registry(cache / REGISTRY, known)
        out.append(Fetched(name, path, sha, _unpack(path, name, to)))
    return out


def _first_line(err: BaseException) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


def _write_registry(path: Path, entries: dict[str, str]) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text("".join(f"{k} {v}\n" for k, v in sorted(entries.items())))


MESH_FILES = ("textured.obj", "nontextured.ply", "nontextured.stl")


def _unpack(archive: Path, name: str, to: Path) -> bool:
    """Unpack `<name>/google_16k/` into `to` through a temporary folder beside it, so a killed unpack leaves
    no half object; False if the object is there already."""
    target = to / name
    if any((target / "google_16k" / f).is_file() for f in MESH_FILES):
        return False
    try:
        with (
            tarfile.open(archive, "r:*") as tar,
            tempfile.TemporaryDirectory(dir=to, prefix=".unpack-") as tmp,
        ):
            members = tar.getmembers()
            if not any(
                m.name.startswith(f"{name}/google_16k/") and m.name.endswith(MESH_FILES) for m in members
            ):
                raise FetchError(f"{archive.name}: no {name}/google_16k/ mesh in the archive")
            tar.extractall(tmp, members=[m for m in members if m.name.startswith(f"{name}/")], filter="data")
            if target.exists():
                shutil.rmtree(target)
            (Path(tmp) / name).rename(target)
    except tarfile.TarError as err:
        archive.unlink(missing_ok=True)
        raise FetchError(f"{archive.name}: not a readable archive ({err}); removed from the cache") from None
    return True
