"""Runs seeds on every core: one campaign-run process per core, one JSON line per run, a progress bar."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from queue import Queue
from typing import Any, TextIO

from campaign.prepare import DRIVER, Prepared
from host.errors import HostError, UsageError

Run = dict[str, Any]


class DriverError(HostError):
    """campaign-run failed (exit status 1)."""


def jobs_default() -> int:
    return max(1, len(os.sched_getaffinity(0)))


class Bar:
    """One rewritten line on a terminal (runs, runs/s, failures so far), a few plain lines otherwise."""

    def __init__(self, total: int, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.total, self.stream, self.quiet = total, stream or sys.stderr, quiet
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()
        self.last = -1.0
        self.quarter = -1

    def __call__(self, done: int, bad: int) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        rate = done / max(now - self.t0, 1e-9)
        width = 30
        fill = width * done // max(self.total, 1)
        text = (
            f"campaign [{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} runs, "
            f"{rate:.1f} runs/s, {bad} not within target"
        )
        if self.tty:
            if now - self.last > 0.1 or done == self.total:
                self.stream.write("\r" + text)
                self.stream.flush()
                self.last = now
            if done == self.total:
                self.stream.write("\n")
        elif 4 * done // max(self.total, 1) != self.quarter:
            self.quarter = 4 * done // max(self.total, 1)
            self.stream.write(text + "\n")


def run_seeds(
    prep: Prepared,
    seeds: Sequence[int],
    extra: Sequence[str] = (),
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    judge: Callable[[Run], bool] | None = None,
    driver: Path = DRIVER,
) -> list[Run]:
    """Every seed once, split over `jobs` processes; the runs in seed order."""
    if not driver.is_file():
        raise UsageError(f"campaign: {driver} not built (make {driver.relative_to(driver.parents[2])})")
    seeds = list(seeds)
    if not seeds:
        return []
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise UsageError("campaign: seeds must be consecutive")
    n = min(jobs or jobs_default(), len(seeds))
    lines: Queue[tuple[int, str | None]] = Queue()
    procs: list[subprocess.Popen[str]] = []
    base = [str(driver), *prep.driver_args(), *extra]
    for k in range(n):
        count = len(range(k, len(seeds), n))
        cmd = [*base, "--seeds", str(seeds[0] + k), str(count), "--stride", str(n)]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(p)

    def pump(k: int, p: subprocess.Popen[str]) -> None:
        assert p.stdout is not None
        for line in p.stdout:
            lines.put((k, line))
        lines.put((k, None))

    threads = [threading.Thread(target=pump, args=(k, p), daemon=True) for k, p in enumerate(procs)]
    for t in threads:
        t.start()
    runs: list[Run] = []
    open_streams, bad = n, 0
    while open_streams:
        _, line = lines.get()
        if line is None:
            open_streams -= 1
            continue
        run = json.loads(line)
        runs.append(run)
        if judge is not None and not judge(run):
            bad += 1
        if progress:
            progress(len(runs), bad)
    errors = []
    for p in procs:
        assert p.stderr is not None
        err = p.stderr.read().strip()
        if p.wait() != 0:
            errors.append(err.splitlines()[0] if err else f"exit status {p.returncode}")
    if errors:
        raise DriverError(f"campaign: campaign-run failed: {errors[0]}")
    if len(runs) != len(seeds):
        raise DriverError(f"campaign: {len(runs)} results for {len(seeds)} seeds")
    return sorted(runs, key=lambda r: int(r["seed"]))


def replay(
    prep: Prepared, seed: int, path_csv: Path, extra: Sequence[str] = (), driver: Path = DRIVER
) -> Run:
    """One seed with its path (every 5th cycle) written to path_csv."""
    cmd = [str(driver), *prep.driver_args(), *extra, "--seeds", str(seed), "1", "--path", str(path_csv)]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise DriverError(f"campaign: campaign-run failed: {p.stderr.strip().splitlines()[0:1]}")
    run: Run = json.loads(p.stdout)
    return run
