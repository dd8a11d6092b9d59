"""Small files that survive a crash or a power cut: replaced whole, never torn.

Written to a temporary file beside the target, fsynced, renamed over it, and the folder fsynced so
the rename itself is on the card: after any crash the file holds the old content or the new one.
Used for the link's sequence numbers, the depth zero and the dive marker.
"""

from __future__ import annotations

import os


def temporary_path(path: str | os.PathLike[str]) -> str:
    """Where replace_durably() writes before the rename (a crash may leave it behind)."""
    directory, base = os.path.split(os.fspath(path))
    return os.path.join(directory or ".", f".{base}.tmp")


def replace_durably(path: str | os.PathLike[str], data: bytes, mode: int = 0o600) -> None:
    """Make `path` hold `data` (file mode `mode`) atomically and durably; OSError on failure."""
    tmp = temporary_path(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
    with os.fdopen(fd, "wb") as file:
        # A leftover temporary file keeps its old mode through O_CREAT; force ours.
        os.fchmod(file.fileno(), mode)
        file.write(data)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(os.path.dirname(tmp), os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
