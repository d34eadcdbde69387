"""Errors a job reports as one line: bad input (exit 2, nothing written) and storage faults (exit 1)."""

from __future__ import annotations

import contextlib
import errno
import os
import re
from collections.abc import Iterator
from pathlib import Path


class BadInput(Exception):
    """Usage, config, source, lock or resume problem, reported as one line."""


class ConfigError(BadInput):
    """A pipeline file, key or value that cannot be used; the message is one line for the user."""


class LockHeld(BadInput):
    """Another driver holds the run (or the same slice of it)."""


class ConfigChanged(BadInput):
    """The run was created with a different config."""


STORAGE_ERRNOS = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EACCES, errno.EPERM, errno.EROFS, errno.EIO}
)
"""Errors of the storage rather than of the code: a full disk, a quota, permissions, a read-only or failing
file system. Retrying does not help; freeing space or fixing permissions, then resuming, does."""

_HDF5_ERRNO = re.compile(r"errno = (\d+)")


def storage_errno(err: BaseException) -> int | None:
    """The errno of a storage fault, or None for any other error. HDF5 reports a failed write as an
    OSError whose errno is that of the write, or only in its message ('errno = 28')."""
    if not isinstance(err, OSError):
        return None
    code = err.errno
    if code is None and (m := _HDF5_ERRNO.search(str(err))):
        code = int(m.group(1))
    return code if code in STORAGE_ERRNOS else None


def fault_location(err: OSError, fallback: Path) -> Path:
    """The folder a storage fault happened in: that of the file the error names, else `fallback`."""
    name = err.filename if isinstance(err.filename, str | Path) else None
    return Path(name).parent if name else fallback


class StorageError(Exception):
    """A write of the job failed for a storage reason (`STORAGE_ERRNOS`). The job stopped cleanly: finished
    work is kept, temporary files are removed; the CLI prints the one-line message and exits 1."""

    def __init__(self, code: int, where: Path, detail: str = ""):
        self.errno, self.where = code, where
        cause = os.strerror(code)
        message = f"{cause[0].lower()}{cause[1:]} under {where}"
        super().__init__(f"{message}: {detail}" if detail else message)

    @classmethod
    def of(cls, err: OSError, fallback: Path, detail: str = "") -> StorageError:
        """The StorageError of `err`, which `storage_errno` must have found to be a storage fault."""
        return cls(storage_errno(err) or errno.EIO, fault_location(err, fallback), detail)


@contextlib.contextmanager
def storage_faults(fallback: Path, detail: str = "") -> Iterator[None]:
    """A storage fault (OSError) raised in the block becomes a StorageError naming its folder (`fallback`
    where the error names no file); other errors pass unchanged."""
    try:
        yield
    except OSError as err:
        if storage_errno(err) is None:
            raise
        raise StorageError.of(err, fallback, detail) from None
