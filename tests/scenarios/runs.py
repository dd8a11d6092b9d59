"""Where the scenario tests write their runs: one directory per checkout and per pytest-xdist
worker, so two checkouts (a worktree beside main) or two workers flying the same scenario at once
do not overwrite each other's logs."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parents[2]
RUNS_DIR = (
    Path(tempfile.gettempdir())
    / "zodiaq-test-runs"
    / hashlib.sha1(str(_CHECKOUT).encode()).hexdigest()[:10]
    / os.environ.get("PYTEST_XDIST_WORKER", "main")
)
