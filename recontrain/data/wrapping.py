"""A dataset that adds keys to another's items and otherwise passes through to it: its length, its epoch
(which the views draw their SDF points by) and its columns, collate and labels."""

from __future__ import annotations

from typing import Any

from torch.utils.data import Dataset


class DatasetWrapper(Dataset):
    def __init__(self, data: Dataset):
        self.data = data

    @property
    def epoch(self) -> int:
        return self.data.epoch  # type: ignore[attr-defined, no-any-return]

    @epoch.setter
    def epoch(self, value: int) -> None:
        self.data.epoch = value  # type: ignore[attr-defined]

    def __len__(self) -> int:
        return len(self.data)  # type: ignore[arg-type]

    def __getattr__(self, name: str) -> Any:
        # only called for what this class lacks
        if name == "data":
            raise AttributeError(name)
        return getattr(self.data, name)
