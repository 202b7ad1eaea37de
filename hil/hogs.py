"""CPU hogs: busy-looping processes beside a command (`python -m hil.hogs N [--timeout S] -- CMD ...`)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys


def start(n: int, nice: int = 0) -> list[subprocess.Popen[bytes]]:
    """n busy-looping processes (n < 0: one per CPU) at the given nice level."""
    count = (os.cpu_count() or 1) if n < 0 else n
    code = f"import os\nos.setpriority(os.PRIO_PROCESS, 0, {nice})\nwhile True:\n    pass\n"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(count)]


def stop(hogs: list[subprocess.Popen[bytes]]) -> None:
    for h in hogs:
        h.kill()
    for h in hogs:
        h.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.hogs", description=__doc__)
    ap.add_argument("n", type=int, help="number of hogs (-1: one per CPU)")
    ap.add_argument(
        "--timeout", type=float, default=3600.0, help="kill CMD after this many seconds (default 3600)"
    )
    args = sys.argv[1:] if argv is None else argv
    cut = args.index("--") if "--" in args else len(args)
    a = ap.parse_args(args[:cut])
    cmd = args[cut + 1 :]
    if not cmd:
        print("hogs: no command given (python -m hil.hogs N -- CMD ...)", file=sys.stderr)
        return 2
    hogs = start(a.n)
    print(f"hogs: {len(hogs)} CPU hog(s) running beside: {' '.join(cmd)}", file=sys.stderr, flush=True)
    try:
        rc = subprocess.run(cmd, check=False, timeout=a.timeout).returncode
    except subprocess.TimeoutExpired:
        print(f"hogs: {cmd[0]} did not finish within {a.timeout:.0f} s", file=sys.stderr)
        rc = 1
    except OSError as e:
        print(f"hogs: cannot run {cmd[0]}: {e.strerror}", file=sys.stderr)
        rc = 2
    finally:
        stop(hogs)
    return rc


if __name__ == "__main__":
    sys.exit(main())
