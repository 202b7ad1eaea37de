"""report.json of a rig output: every run judged, Table 2, the byte-for-byte checks, the figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from hil.paths import SCENARIO
from hil.report.compare import compare_with, reproducibility
from hil.report.criteria import CRITERIA, PAPER_TABLE2
from hil.report.figures import figures
from hil.report.judge import judge_run
from hil.report.runfiles import read_json
from hil.report.summary import mismatch_row, summary_text, table
from host.plan.scenario import load


def graded(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table 2's runs: the tracking runs flown in lockstep on an idle machine against the nominal body."""
    return [
        r
        for r in runs
        if r["kind"] == "track" and r["clock"] == "lockstep" and not r["hogs"] and not r["mismatch"]
    ]


def rig_figures(out: Path, fly: dict[str, Any], rig_wall_s: float | None) -> dict[str, Any]:
    """How the rig flew (fly.json) and which firmware (ovf-fw.sha256)."""
    sha = out / "ovf-fw.sha256"
    return {
        "wall_s": rig_wall_s,
        "fly_wall_s": fly.get("wall_s"),
        "mode": fly.get("mode"),
        "dilation": fly.get("dilation"),
        "parallel": fly.get("parallel"),
        "firmware_sha256": sha.read_text().split()[0] if sha.is_file() else None,
    }


def sections(runs: list[dict[str, Any]], table2: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's per-topic views of the judged runs."""
    return {
        "table2": {
            "feedforward_on": table([r for r in table2 if r["feedforward"]]),
            "feedforward_off": table([r for r in table2 if not r["feedforward"]]),
            "paper": PAPER_TABLE2,
        },
        "sync_counter": {r["name"]: r.get("sync_counter") for r in runs if r.get("sync_counter") is not None},
        "realtime": {
            r["name"]: {k: r.get(k) for k in ("realtime", "latency", "overruns", "overruns_in_run", "ok")}
            for r in runs
            if r["clock"] == "realtime" and r["kind"] == "track"
        },
    }


def main(out: Path, rig_wall_s: float | None = None, compare: Path | None = None) -> int:
    """report.json (and the figures) of the flights in out; exit status 0 if every criterion holds.
    With compare: every lockstep run must also match the run of the same name there."""
    sc = load(SCENARIO)
    ref = np.loadtxt(out / "traj.csv", delimiter=",", skiprows=1)
    fly = read_json(out / "fly.json")
    runs = [judge_run(out, rdef, ref, sc) for rdef in fly.get("runs", [])]
    repro = reproducibility(out, runs)
    compared = None if compare is None else compare_with(out, compare, runs)
    failures = [r["name"] for r in runs if not r["ok"]]
    if compared is not None and not compared["ok"] and not failures:
        failures = [f"comparison with {compare}: {compared.get('error', 'differs')}"]
    table2 = graded(runs)
    report = {
        "pass": not failures and bool(runs),
        "failures": failures,
        "criteria": CRITERIA,
        "lockstep": bool(table2)
        and all(r["clock"] == "lockstep" for r in runs if r["kind"] != "track" or r in table2),
        "rig": rig_figures(out, fly, rig_wall_s),
        **sections(runs, table2),
        "reproducibility": repro,
        **({} if compared is None else {"compared": compared}),
        "mismatch": {r["name"]: mismatch_row(out, r) for r in runs if r["mismatch"]},
        "drills": {r["name"]: r.get("drill") for r in runs if r["kind"] != "track"},
        "runs": runs,
    }
    report["figures"] = figures(out, ref, runs, sc, [r for r in table2 if r["feedforward"]])
    (out / "report.json").write_text(json.dumps(report, indent=1))
    print(summary_text(report))
    return 0 if report["pass"] else 1
