"""Byte-for-byte checks of lockstep runs: beside CPU hogs against the twin, one rig output against another."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hil.report.runfiles import fail, shown

LOGS = ("truth.bin", "telemetry.csv")  # what a lockstep flight must reproduce to the byte


def same_logs(a: Path, b: Path) -> dict[str, bool]:
    """For each of LOGS: present in both run folders and equal to the byte."""
    return {
        f: (a / f).is_file() and (b / f).is_file() and (a / f).read_bytes() == (b / f).read_bytes()
        for f in LOGS
    }


def twin_of(r: dict[str, Any], runs: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The lockstep run flown without hogs that r (flown beside them) repeats."""
    key = (r["kind"], r["seed"], r["feedforward"])
    return next(
        (
            t
            for t in runs
            if not t["hogs"]
            and t["clock"] == r["clock"] == "lockstep"
            and (t["kind"], t["seed"], t["feedforward"]) == key
        ),
        None,
    )


def reproducibility(out: Path, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each run flown beside CPU hogs against its twin flown without: byte-identical truth and telemetry."""
    checks = []
    for r in runs:
        if not r["hogs"]:
            continue
        twin = twin_of(r, runs)
        c: dict[str, Any] = {
            "run": r["name"],
            "twin": None if twin is None else twin["name"],
            "hogs": r["hogs"],
        }
        if twin is not None:
            c |= same_logs(out / "runs" / r["name"], out / "runs" / twin["name"])
        c["ok"] = bool(twin is not None and all(c[f] for f in LOGS))
        if not c["ok"]:
            fail(r, f"not byte-identical to its twin {c['twin']}: {c}")
        checks.append(c)
    return checks


def compare_with(out: Path, other: Path, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Each lockstep run against the run of the same name in another rig's results (e.g. the idle
    machine's): the same firmware, byte-identical truth.bin and telemetry.csv, the same verdict."""
    res: dict[str, Any] = {"with": shown(other), "runs": []}
    try:
        theirs = {r["name"]: r for r in json.loads((other / "report.json").read_text())["runs"]}
        sha = [(d / "ovf-fw.sha256").read_text().split()[0] for d in (out, other)]
    except (OSError, ValueError, KeyError, IndexError) as e:
        res["error"] = f"no results to compare with in {other} ({e}): fly them first (make hil)"
        res["ok"] = False
        return res
    res["same_firmware"] = sha[0] == sha[1]
    for r in runs:
        if r["clock"] != "lockstep":
            continue
        c: dict[str, Any] = {"run": r["name"], "present": r["name"] in theirs}
        c |= same_logs(out / "runs" / r["name"], other / "runs" / r["name"])
        c["same_verdict"] = c["present"] and theirs[r["name"]]["ok"] == r["ok"]
        c["ok"] = bool(c["present"] and all(c[f] for f in LOGS) and c["same_verdict"])
        if not c["ok"]:
            fail(r, f"differs from {r['name']} in {other}: {c}")
        res["runs"].append(c)
    res["ok"] = bool(res["same_firmware"] and res["runs"] and all(c["ok"] for c in res["runs"]))
    return res
