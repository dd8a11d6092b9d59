"""picamera2.outputs stand-in: FileOutput(file=None, pts=None, split=None). With pts (a path or
an open text file) it writes each frame's timestamp as picamera2's Output.outputtimestamp does:
f"{timestamp // 1000}.{timestamp % 1000:03}" (ms, then us), one line per frame."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class FileOutput:
    def __init__(self, file: Any = None, pts: Any = None, split: int | None = None) -> None:
        self.recording = False
        self._needs_close = isinstance(file, (str, Path))
        self._file = open(file, "wb") if self._needs_close else file  # noqa: SIM115
        self.ptsoutput = open(pts, "w") if isinstance(pts, str) else pts  # noqa: SIM115
        self._firstframe = True

    def start(self) -> None:
        self.recording = True

    def stop(self) -> None:
        self.recording = False
        if self._needs_close:
            self._file.close()

    def outputframe(
        self,
        frame: bytes,
        keyframe: bool = True,
        timestamp: int | None = None,
        packet: Any = None,
        audio: bool = False,
    ) -> None:
        if self._file is None or not self.recording:
            return
        if self._firstframe:
            if not keyframe:
                return
            self._firstframe = False
        self._file.write(frame)
        self._file.flush()
        if self.ptsoutput is not None and timestamp is not None:
            print(f"{timestamp // 1000}.{timestamp % 1000:03}", file=self.ptsoutput, flush=True)
