"""`./dev run PROGRAM [ARGS]`: any program, .venv/bin first on PATH, or one line saying why not.

These run the real script as a developer would; .venv exists (the tests run in it), so `dev`
only reuses it.
"""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEV = REPO / "dev"
VENV_BIN = REPO / ".venv" / "bin"

pytestmark = pytest.mark.skipif(os.name == "nt", reason="POSIX shell programs")


def dev(*args: str, path: str | None = None, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    if path is not None:
        env["PATH"] = path
    return subprocess.run(
        [str(DEV), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def one_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, f"want one line, got {stderr!r}"
    return lines[0]


def test_a_program_outside_the_venv_runs_with_its_status() -> None:
    assert dev("run", "true").returncode == 0
    assert dev("run", "false").returncode == 1
    done = dev("run", "sh", "-c", "echo out; echo err >&2; exit 7")
    assert (done.returncode, done.stdout, done.stderr) == (7, "out\n", "err\n")


def test_the_venv_is_first_on_path_and_active() -> None:
    done = dev("run", "sh", "-c", 'echo "$PATH"; echo "$VIRTUAL_ENV"; command -v python')
    assert done.returncode == 0, done.stderr
    path, virtual_env, python = done.stdout.splitlines()
    assert path.split(os.pathsep)[0] == str(VENV_BIN), path
    assert path.endswith(os.pathsep + os.environ["PATH"]), "then the caller's PATH"
    assert virtual_env == str(REPO / ".venv")
    assert python == str(VENV_BIN / "python")


def test_programs_resolve_on_path_the_venv_first(tmp_path: Path) -> None:
    own = tmp_path / "bin"
    own.mkdir()
    for name, body in (("zodiaq-sim", "echo impostor"), ("only-here", 'echo "here $*"; exit 4')):
        script = own / name
        script.write_text(f"#!/bin/sh\n{body}\n")
        script.chmod(0o755)
    path = os.pathsep.join([str(own), os.environ["PATH"]])
    sim = dev("run", "zodiaq-sim", "--help", path=path)
    assert sim.returncode == 0 and sim.stdout.startswith("usage: zodiaq-sim"), sim
    here = dev("run", "only-here", "a b", "c", path=path)
    assert (here.returncode, here.stdout) == (4, "here a b c\n")


def test_the_venv_programs_still_run() -> None:
    done = dev("run", "zodiaq-sim", "--help")
    assert done.returncode == 0 and done.stdout.startswith("usage: zodiaq-sim"), done
    done = dev("run", "python", "-c", "import sys; print(sys.prefix)")
    assert done.stdout.strip() == str(REPO / ".venv"), done


def test_a_missing_program_is_one_line_and_127(tmp_path: Path) -> None:
    done = dev("run", "no-such-program")
    assert done.returncode == 127
    line = one_line(done.stderr)
    assert line.startswith("dev: no-such-program: not found"), line
    done = dev("run", "./no-such-program", cwd=tmp_path)
    assert done.returncode == 127
    assert one_line(done.stderr) == "dev: ./no-such-program: not found"


def test_a_file_that_cannot_run_is_one_line_and_126(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("not a program\n")
    done = dev("run", "./notes.txt", cwd=tmp_path)
    assert done.returncode == 126
    assert one_line(done.stderr) == "dev: ./notes.txt: not an executable file"
    no_interpreter = tmp_path / "broken"
    no_interpreter.write_text("#!/no/such/interpreter\n")
    no_interpreter.chmod(0o755)
    done = dev("run", str(no_interpreter))
    assert done.returncode == 126
    assert one_line(done.stderr).startswith(f"dev: {no_interpreter}: cannot run: "), done.stderr


def test_run_without_a_program_says_how() -> None:
    done = dev("run")
    assert done.returncode == 2
    assert one_line(done.stderr) == "dev: run needs a program: ./dev run PROGRAM [ARGS]"


def test_the_program_takes_the_place_of_dev() -> None:
    # exec, not a child: a signal that ends the program ends `./dev run` the same way.
    done = dev("run", "sh", "-c", "kill -TERM $$")
    assert done.returncode == -signal.SIGTERM, done
