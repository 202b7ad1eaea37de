"""A Python job on the run-on-vcan bus whose result is its last stdout line that starts with a mark (JSON)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from hil.paths import REPO

RUN_ON_VCAN = REPO / "hil" / "vm" / "run-on-vcan"


def python() -> str:
    """The repository's interpreter (its .venv), else the running one."""
    venv = REPO / ".venv" / "bin" / "python"
    return str(venv if venv.exists() else sys.executable)


def run_json(
    args: list[str], mark: str, timeout_s: str, *, cwd: Path = REPO, options: tuple[str, ...] = ()
) -> tuple[dict[str, Any], subprocess.CompletedProcess[str]]:
    """`run-on-vcan --timeout T [options] -- python args...` in cwd: the job's marked JSON result and the
    finished process (its stderr copied to ours). Raises RuntimeError when the job printed no result."""
    cmd = [str(RUN_ON_VCAN), "--timeout", timeout_s, *options, "--", python(), *args]
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    sys.stderr.write(r.stderr)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(mark)]
    if not lines:
        raise RuntimeError(f"no result (rc {r.returncode}):\n{r.stdout}\n{r.stderr}")
    res: dict[str, Any] = json.loads(lines[-1].removeprefix(mark))
    return res, r
