"""What each `host` subcommand's --help says: description and examples (options stay with the command)."""

from __future__ import annotations

import argparse

from host import env

# command -> (description, examples); None keeps the command's own description. `plot` and `monitor`
# carry both beside their options.
HELP: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "plan": (
        None,
        (
            "host plan scenarios/paper.toml -o traj.csv",
            "host plan scenarios/paper.toml -o traj.csv --plot plan.png",
            "host plan scenarios/paper.toml -o traj.csv --plot plan.pdf --figures 2,5   # plan-fig2.pdf, ...",
        ),
    ),
    "upload": (
        "Check a trajectory CSV against the robot (joint ranges and rates, the firmware's control rate, the "
        "start pose, the scenario's robot model against the firmware's), send it with its provenance "
        "(scenario, its SHA-256, planner version) to the firmware, which validates and stores both "
        "atomically, and verify what was stored by reading it back. A run in progress is never replaced.",
        (
            "host upload traj.csv --port /dev/ttyUSB0",
            "OVF_BAUD=921600 host upload traj.csv",
            "host upload traj.csv --scenario scenarios/paper.toml",
        ),
    ),
    "status": (
        "Show the firmware's version, state, control rate and overruns, the stored trajectory, latched "
        "faults, the last run and an upload in progress. Exit status 1 while faults are latched.",
        ("host status --port /dev/ttyUSB0", "host status --json | jq .state"),
    ),
    "start": (
        "Start executing the stored trajectory. The firmware enables the drives and checks the start pose "
        "and faults first; a refusal names the firmware's state.",
        ("host start --port /dev/ttyUSB0",),
    ),
    "stop": (
        "Abort the run: quick stop, drives disabled, back to idle. --reset-faults then clears the latched "
        "faults (after their cause is fixed).",
        ("host stop --port /dev/ttyUSB0", "host stop --reset-faults"),
    ),
    "log": (
        "Fetch the telemetry CSV of the last run from the firmware (docs/firmware.md lists its columns). "
        "The file is written only once complete; a run still in progress gives a partial log and a warning.",
        ("host log --port /dev/ttyUSB0 -o run.csv", "host log -o run.csv --quiet"),
    ),
}

LINK_COMMANDS = ("upload", "status", "start", "stop", "log", "monitor")


def apply(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Fills in the description and examples of every subcommand, and the environment of the link ones."""
    for name, p in sub.choices.items():
        if name in HELP:
            description, examples = HELP[name]
            p.description = description or p.description
            p.epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
        if name in LINK_COMMANDS:
            p.epilog = f"{p.epilog or ''}\n\n{env.help_text()}".strip()
        p.formatter_class = argparse.RawDescriptionHelpFormatter


def main_epilog() -> str:
    return "Run `host COMMAND --help` for a command's options and examples.\n\n" + env.help_text()
