"""The link's state on disk: the shared key file and the persisted sequence number.

The only I/O in link/ (load_key and SequenceStore); the rest of the package stays pure.

Key file: 64 hexadecimal digits (the 32-byte key), optionally followed by one newline, e.g.
``(umask 077; openssl rand -hex 32 > link.key)``. Text rather than raw bytes so the same key can
be copied to the surface machine and compared by eye. The file must be a regular file with no
group or other permission bits (mode & 0o077 == 0), else it is refused.

Sequence file: one line ``<seq> <crc32 of the digits, 8 hex>``, replaced atomically (temporary
file in the same directory, fsync, os.replace, fsync of the directory). A missing file reads as 0:
the first use of a fresh key (delete it only together with a key change: on the robot, 0 lets
every frame ever recorded under the same key be replayed). A file that fails its check, or that
group or others may write, raises AuthError rather than guessing: 0 would reopen old frames to
replay, and any other guess could lock the surface out. An operator decides.
"""

from __future__ import annotations

import os
import re
import stat
import zlib

from zodiaq_fw.durable import replace_durably, temporary_path
from zodiaq_fw.errors import AuthError
from zodiaq_fw.link.auth import KEY_LEN

_HEX_DIGITS = frozenset(b"0123456789abcdefABCDEF")
_KEY_FILE_MAX_BYTES = 2 * KEY_LEN + 2  # digits and a CR LF
_SEQ_LINE = re.compile(rb"(\d{1,20}) ([0-9a-f]{8})\n")
_SEQ_FILE_MAX_BYTES = 64


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in the key file at path; AuthError (one line naming it) if unusable."""
    name = os.fspath(path)
    try:
        with open(name, "rb") as file:
            # fstat of the open file, not stat of the name, so the checked file is the one read.
            st = os.fstat(file.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise AuthError(f"link key file {name}: not a regular file")
            mode, size = stat.S_IMODE(st.st_mode), st.st_size
            if mode & 0o077:
                raise AuthError(
                    f"link key file {name}: mode {mode:#o} lets group or others at it; "
                    f"want 0o600 (chmod 600 {name})"
                )
            data = file.read(_KEY_FILE_MAX_BYTES + 1)
    except FileNotFoundError as err:
        raise AuthError(f"link key file {name}: missing") from err
    except OSError as err:
        raise AuthError(f"link key file {name}: cannot read ({err.strerror})") from err
    digits = data.removesuffix(b"\r\n") if data.endswith(b"\r\n") else data.removesuffix(b"\n")
    if len(digits) != 2 * KEY_LEN:
        raise AuthError(
            f"link key file {name}: {size} bytes; want {2 * KEY_LEN} hex digits "
            f"({KEY_LEN}-byte key) and an optional newline"
        )
    if not _HEX_DIGITS.issuperset(digits):
        raise AuthError(f"link key file {name}: not {2 * KEY_LEN} hexadecimal digits")
    return bytes.fromhex(digits.decode("ascii"))


def _seq_line(seq: int) -> bytes:
    digits = str(seq).encode("ascii")
    return digits + b" %08x\n" % zlib.crc32(digits)


class SequenceStore:
    """The last accepted (robot) or last used (surface) sequence number, persisted atomically."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._path = os.fspath(path)
        self._tmp_path = temporary_path(self._path)

    @property
    def path(self) -> str:
        return self._path

    @property
    def tmp_path(self) -> str:
        """Where save() writes before the rename; a leftover here (a crash) is ignored by load()."""
        return self._tmp_path

    def load(self) -> int:
        """The stored seq, 0 when there is no file; AuthError when it cannot be trusted."""
        try:
            with open(self._path, "rb") as file:
                mode = stat.S_IMODE(os.fstat(file.fileno()).st_mode)
                data = file.read(_SEQ_FILE_MAX_BYTES + 1)
        except FileNotFoundError:
            return 0
        except OSError as err:
            raise AuthError(f"sequence file {self._path}: cannot read ({err.strerror})") from err
        if mode & 0o022:
            raise AuthError(
                f"sequence file {self._path}: mode {mode:#o} lets group or others rewind it; "
                f"want 0o600"
            )
        match = _SEQ_LINE.fullmatch(data)
        if match is None or _seq_line(int(match[1])) != data:
            raise AuthError(
                f"sequence file {self._path}: corrupt ({data[:_SEQ_FILE_MAX_BYTES]!r}); "
                "refusing to guess the last sequence number"
            )
        return int(match[1])

    def save(self, seq: int) -> None:
        """Persist seq so that after any crash load() returns either it or the previous value."""
        if seq < 0:
            raise ValueError(f"sequence file {self._path}: seq {seq} is negative")
        try:
            replace_durably(self._path, _seq_line(seq))
        except OSError as err:
            raise AuthError(
                f"sequence file {self._path}: cannot save seq {seq} ({err.strerror or err})"
            ) from err
