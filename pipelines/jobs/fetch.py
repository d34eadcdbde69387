"""The fetch job: a public data set's meshes into a folder the `dir` source reads (docs/datasets.md)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from pipelines.errors import BadInput

DATASETS = ("ycb",)
NOT_HOSTED = {
    "grasp-database": "the Grasp Database is not publicly hosted: ask its authors for a copy, put it in a "
    "folder (one <object>/<object>.obj per object) and point paper.toml's first [[meshes.sources]] path "
    "at it",
}


def fetch(
    dataset: str,
    to: Path,
    objects: list[str] | None = None,
    base_url: str | None = None,
    registry: Path | None = None,
    on_object: Callable[[str, int, int], None] | None = None,
) -> list[object]:
    """Fetch `objects` (default: every one the archive lists) of `dataset` into `to`. Bad input (an unknown
    data set or object, an unreadable registry) is `BadInput`; a failed download or check is `FetchError`."""
    from recongen.meshes.fetch import (
        YCB_BASE_URL,
        FetchError,
        NotOnServer,
        fetch_ycb,
        read_registry,
        ycb_objects,
    )

    if dataset in NOT_HOSTED:
        raise BadInput(NOT_HOSTED[dataset])
    if dataset not in DATASETS:
        raise BadInput(f"unknown data set {dataset!r}; one of {', '.join(DATASETS)}")
    try:
        known = read_registry(registry) if registry is not None else None
    except OSError as err:
        raise BadInput(f"--registry {registry}: {err.strerror or err}") from None
    except FetchError as err:
        raise BadInput(str(err)) from None
    url = base_url or YCB_BASE_URL
    try:
        names = objects or ycb_objects(url)
        return list(fetch_ycb(names, to, url, known, on_object=on_object))
    except NotOnServer as err:
        raise BadInput(str(err)) from None
