"""HIL rig, small parts: firmware config reader, disturbance switches, the cuttable pty cable, run table."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time
import tty
from pathlib import Path

import pytest

from hil import fwconf, procs
from hil.disturb import NONE, SWITCHES, Disturbances
from hil.paths import REPO
from hil.ptylink import PtyLink
from hil.report import judge
from hil.rig import cli, config, monitor, orchestrate, prepare, procedure, runs
from host.link import provenance


def test_config_parse_comments_defaults_and_errors() -> None:
    cfg = fwconf.parse("rate_hz = 100   # HIL\n\n# comment\njoint2_node_id = 0x0A\njoint2_gear_ratio=50\n")
    assert fwconf.integer(cfg, "rate_hz") == 100
    assert fwconf.integer(cfg, "joint2_rpdo_cob_id") == 0x200 + 10  # follows the node id (CiA 301)
    assert fwconf.num(cfg, "sync_cob_id") == 0x80 and fwconf.num(cfg, "heartbeat_timeout_ms") == 300
    assert fwconf.integer(cfg, "joint2_tpdo_cob_id") == 0x18A and fwconf.num(cfg, "joint2_gear_ratio") == 50.0
    assert fwconf.integer(cfg, "joint2_node_id") == 10
    with pytest.raises(ValueError, match="line 2"):
        fwconf.parse("rate_hz = 100\nno equals sign\n")
    with pytest.raises(ValueError, match="line 2: rate_hz is already set on line 1"):
        fwconf.parse("rate_hz = 100\nrate_hz = 0500\n")
    with pytest.raises(KeyError):
        fwconf.get(cfg, "no_such_key")


def test_config_round_trip_through_render() -> None:
    cfg = fwconf.parse("rate_hz = 0100\ncan_interface = vcan1\njoint1_gear_ratio = 1e2\n")
    assert (cfg["rate_hz"], cfg["can_interface"], cfg["joint1_gear_ratio"]) == ("100", "vcan1", "100")
    assert fwconf.parse(fwconf.render(cfg, "two\nlines")) == cfg


def test_disturbance_switches_turn_each_effect_off() -> None:
    d = Disturbances()
    assert d.without("friction").coulomb_nm == 0.0 and d.without("friction").viscous_nms == 0.0
    assert d.without("encoder").encoder_step_counts == 1
    assert NONE.frame_loss == 0.0 and NONE.tilt_force_n == 0.0 and NONE.vision_noise_m == 0.0
    assert set(SWITCHES) >= {
        "lag",
        "torque-limit",
        "friction",
        "encoder",
        "vision-noise",
        "vision-latency",
        "tilt",
        "frame-loss",
    }
    with pytest.raises(ValueError, match="unknown disturbance"):
        d.without("gravity")


def _open(path: str) -> int:
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    return fd


def _read(fd: int, n: int, timeout: float = 30.0) -> bytes:
    """Up to n bytes, as soon as they are there; a short timeout only where nothing may arrive (a
    busy machine can delay the cable's thread by seconds)."""
    got = b""
    t_end = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < t_end:
        try:
            got += os.read(fd, n - len(got))
        except BlockingIOError:
            time.sleep(0.01)
    return got


def test_pty_cable_passes_bytes_both_ways_and_can_be_cut() -> None:
    link = PtyLink()
    fw, host = _open(link.fw_path), _open(link.host_path)
    try:
        os.write(host, bytes(range(256)))
        assert _read(fw, 256) == bytes(range(256))
        os.write(fw, b"\x00ack\n")
        assert _read(host, 5) == b"\x00ack\n"
        link.cut_after(10)
        os.write(host, b"0123456789abcdef")
        assert _read(fw, 10) == b"0123456789"
        assert _read(fw, 6, timeout=0.5) == b""  # the rest of the write is lost
        os.write(fw, b"lost")
        assert _read(host, 4, timeout=0.3) == b""
        link.reconnect()
        os.write(host, b"back")
        assert _read(fw, 4) == b"back"
    finally:
        os.close(fw)
        os.close(host)
        link.close()


def test_default_run_list() -> None:
    table = runs.default_runs(6, 2, True)
    names = [r.name for r in table]
    nominal = [r for r in table if r.name.startswith("nominal-")]
    assert [r.name for r in nominal] == [f"nominal-{i}" for i in range(1, 7)] and len(
        {r.seed for r in nominal}
    ) == 6
    assert all(r.clock == "lockstep" and not r.hogs for r in nominal)
    # one real-time flight, and the twin of a nominal run beside CPU hogs
    assert [r.name for r in table if r.clock == "realtime"] == ["realtime-1"]
    twin = [r for r in table if r.hogs]
    assert len(twin) == 1 and any(
        (n.seed, n.kind, n.feedforward) == (twin[0].seed, "track", 1) for n in nominal
    )
    assert [r.feedforward for r in table if r.name.startswith("ff-off")] == [0, 0]
    assert {r.fault["kind"] for r in table if r.fault} == {
        "heartbeat-stop",
        "emcy",
        "bus-quiet",
        "vision-freeze",
        "encoder-stick",
    }
    assert "drill-upload-cut" in names


def test_hogs_run_beside_a_command_and_are_gone_after_it(tmp_path: Path) -> None:
    from hil import hogs

    busy = hogs.start(2, 19)
    try:
        assert len(busy) == 2 and all(h.poll() is None for h in busy)
    finally:
        hogs.stop(busy)
    assert all(h.returncode is not None for h in busy)
    mark = tmp_path / "ran"
    assert (
        hogs.main(["1", "--", sys.executable, "-c", f"open({str(mark)!r}, 'w').close()"]) == 0
        and mark.exists()
    )
    assert (
        hogs.main(["1", "--timeout", "0.5", "--", sys.executable, "-c", "import time; time.sleep(30)"]) == 1
    )
    assert hogs.main(["1"]) == 2


def test_every_run_kind_has_a_procedure_and_a_judge_and_bad_runs_are_refused() -> None:
    assert set(procedure.PROCEDURES) == set(runs.KINDS) == set(judge.JUDGES)
    with pytest.raises(ValueError, match="kind 'hover' is not one of"):
        runs.RunDef("x", "hover", 1)
    with pytest.raises(ValueError, match="clock 'fast'"):
        runs.RunDef("x", "track", 1, clock="fast")


def test_lockstep_holds_start_end_and_the_link_runs_first_tick(tmp_path: Path) -> None:
    traj = tmp_path / "traj.csv"
    traj.write_text("t,x\n0.0,1\n0.01,1\n12.5,1\n")
    cfg = {"hold_after_end_s": "1.5"}
    track = procedure.lockstep_holds(procedure.PROCEDURES["track"], traj, cfg, via_link=False)
    assert track == [runs.HOLD_START_S, pytest.approx(runs.HOLD_START_S + 12.5 + 1.5 + runs.HOLD_END_AFTER_S)]
    cut = procedure.lockstep_holds(procedure.PROCEDURES["upload-cut"], traj, cfg, via_link=True)
    t_end = runs.HOLD_START_S + runs.START_AT_S
    assert cut == [0.0, runs.HOLD_START_S, t_end, t_end + procedure.END_HOLD_GAP_S]
    drill = procedure.lockstep_holds(procedure.PROCEDURES["drill"], traj, cfg, via_link=False)
    assert drill == [runs.HOLD_START_S, runs.HOLD_START_S + runs.DRILL_RECORD_S]


def test_run_config_binds_the_rig_keys(tmp_path: Path) -> None:
    rd = runs.RunDef("nominal-3", "track", 3, feedforward=0)
    cfg = fwconf.parse(fwconf.render(config.run_config(rd, tmp_path, "vcan2", 2, 1.0, True), "t"))
    assert (cfg["can_interface"], cfg["feedforward"], cfg["lockstep"]) == ("vcan2", "0", "1")
    assert int(cfg["vision_udp_port"]) == config.VISION_PORT0 + 2 and int(cfg["rate_hz"]) == runs.HIL_RATE_HZ
    assert set(fwconf.RIG_KEYS) <= set(cfg)
    assert 2 <= int(cfg["sync_counter_overflow"]) <= 240  # CiA 301: the counter is on, in its range
    assert cfg["traj_path"].startswith(str(tmp_path))


def test_selecting_runs_and_the_fly_command() -> None:
    a = cli.parser().parse_args(["all", "--only", "nominal-2,drill-emcy", "--without", "friction", "-n", "3"])
    sel = cli.select_runs(a)
    assert [r.name for r in sel] == ["nominal-2", "drill-emcy"] and all(
        r.dist["coulomb_nm"] == 0.0 for r in sel
    )
    (g,) = cli.groups(a, sel)
    cmd = cli.fly_command(a, g)
    assert cmd[cmd.index("--only") + 1] == "nominal-2,drill-emcy" and cmd[-2:] == ["--parallel", "3"]
    assert g.nice is None and "--iface" not in cmd  # alone: no host priorities, the default bus


def test_an_out_dir_outside_the_build_dir_is_shared_into_the_guest(tmp_path: Path) -> None:
    """The guest sees the host read-only and /tmp as its own tmpfs: --out elsewhere must be a writable
    share beside the build dir (run-on-vcan's --rw replaces its default), or the fly step finds nothing."""
    a = cli.parser().parse_args(["all", "--only", "nominal-2", "--out", str(tmp_path / "rig")])
    cmd = cli.fly_command(a, cli.groups(a, cli.select_runs(a))[0])
    rw = [cmd[i + 1] for i, c in enumerate(cmd[: cmd.index("--")]) if c == "--rw"]
    assert rw == [str(REPO / "build"), str((tmp_path / "rig").resolve())]
    b = cli.parser().parse_args(["all", "--only", "nominal-2"])
    assert "--rw" not in cli.fly_command(b, cli.groups(b, cli.select_runs(b))[0])  # the default share


def test_the_realtime_flight_flies_in_a_guest_of_its_own_ahead_of_the_lockstep_ones() -> None:
    a = cli.parser().parse_args(["all"])
    sel = cli.select_runs(a)
    rt, ls = cli.groups(a, sel)
    assert [r.name for r in rt.runs] == ["realtime-1"] and rt.parallel == 1
    assert {r.name for r in ls.runs} == {r.name for r in sel} - {"realtime-1"} and ls.parallel == 3
    assert rt.nice is not None and ls.nice is not None and rt.nice < 0 < ls.nice
    rcmd, lcmd = cli.fly_command(a, rt), cli.fly_command(a, ls)
    assert rcmd[rcmd.index("--only") + 1] == "realtime-1" and rcmd[rcmd.index("--smp") + 1] == "1"
    # its own slot: a vcan interface, UDP port and summary file no lockstep slot uses (direct path)
    assert rcmd[rcmd.index("--iface") + 1] == "vcan3" and rcmd[rcmd.index("--slot-base") + 1] == "3"
    assert lcmd[lcmd.index("--slot-base") + 1] == "0" and "--iface" not in lcmd
    assert rcmd[rcmd.index("--fly-json") + 1] != lcmd[lcmd.index("--fly-json") + 1]


def test_guest_timeout_covers_every_run_in_its_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    """The fly step's timeout follows the runs, not an idle machine: however the greedy slots fall, every
    run using its whole budget still ends within it (at most ceil(n / slots) runs follow each other)."""
    monkeypatch.delenv("RUN_ON_VCAN_TIMEOUT", raising=False)
    a = cli.parser().parse_args(["all"])
    for g in cli.groups(a, cli.select_runs(a)):
        cmd = cli.fly_command(a, g)
        timeout = float(cmd[cmd.index("--timeout") + 1])
        worst = max(orchestrate.run_budget_s(r, runs.DILATION["guest"]) for r in g.runs)
        rounds = -(-len(g.runs) // g.parallel)
        assert timeout >= rounds * worst + cli.BOOT_BUDGET_S
    lock = runs.RunDef("n", "track", 1)
    assert orchestrate.run_budget_s(lock, 8.0) == orchestrate.run_budget_s(lock, 16.0)  # not dilated
    real = runs.RunDef("r", "track", 1, clock="realtime")
    assert orchestrate.run_budget_s(real, 16.0) > orchestrate.run_budget_s(real, 8.0)  # dilated
    monkeypatch.setenv("RUN_ON_VCAN_TIMEOUT", "77")  # explicit: run-on-vcan's own option wins
    assert "--timeout" not in cli.fly_command(a, cli.groups(a, cli.select_runs(a))[0])


def _fake_fly_one(
    out: Path, rd: runs.RunDef, port_kind: str, dil: float, iface: str, slot: int, cpu: int | None
) -> int:
    """A run in a slot process: the drill named 'hang-*' never ends (but cleans up when ended)."""
    try:
        (out / f"{rd.name}.started").write_text(f"{iface} {slot} {cpu}")
        if rd.name.startswith("hang"):
            time.sleep(600)
        return 0 if rd.name.startswith("ok") else 3
    finally:
        (out / f"{rd.name}.cleaned").write_text("")


def test_slots_fly_in_forked_processes_and_a_hung_run_is_ended(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(orchestrate, "fly_one", _fake_fly_one)
    monkeypatch.setattr(orchestrate, "run_budget_s", lambda rd, dil: 1.0 if rd.name == "hang-1" else 3600.0)
    monkeypatch.setattr(orchestrate, "KILL_GRACE_S", 3600.0)  # only SIGTERM can end it within the test
    monkeypatch.setattr(orchestrate, "STAGGER_S", 3600.0)  # lockstep start-ups are not spread
    monkeypatch.setattr(orchestrate, "cpus", lambda: [2, 5])
    rds = [runs.RunDef(n, "track", 1) for n in ("ok-1", "bad-1", "hang-1", "ok-2")]
    walls, errors = orchestrate.run_slots(tmp_path, rds, "raw", 1.0, ["vcanA", "vcanB"], slot_base=4)
    assert errors == 2 and set(walls) == {r.name for r in rds}  # bad-1's status, hang-1 ended
    assert walls["hang-1"] < 600  # ended by the rig, not by its own end; its clean-up ran (below)
    assert all((tmp_path / f"{r.name}.cleaned").is_file() for r in rds)
    assert (tmp_path / "ok-1.started").read_text() == "vcanA 4 2"
    assert (tmp_path / "bad-1.started").read_text() == "vcanB 5 5"  # the CPU ok-1 does not fly on
    real = [runs.RunDef("ok-3", "track", 1), runs.RunDef("rt-1", "track", 1, clock="realtime")]
    monkeypatch.setattr(orchestrate, "STAGGER_S", 1.0)
    t0 = time.monotonic()
    orchestrate.run_slots(tmp_path, real, "raw", 1.0, ["vcanA", "vcanB"])
    assert time.monotonic() - t0 >= 1.0  # beside a real-time run the start-ups are spread
    assert (tmp_path / "rt-1.started").read_text().endswith(" None")  # a real-time run is not pinned


def test_lockstep_runs_are_spread_over_the_cpus() -> None:
    assert orchestrate.place([0, 1], []) == 0
    assert orchestrate.place([0, 1], [0]) == 1
    assert orchestrate.place([0, 1], [0, 1]) == 0
    assert orchestrate.place([0, 1], [1, 1, 0]) == 0
    assert orchestrate.place([3, 7], [None, 3]) == 7  # a run that is not pinned takes no CPU


def test_fly_json_merges_the_groups_and_keeps_the_runs_of_a_group_that_did_not_fly(tmp_path: Path) -> None:
    a = cli.parser().parse_args(["all", "-n", "2", "--no-drills", "--out", str(tmp_path)])
    sel = cli.select_runs(a)
    rt, ls = cli.groups(a, sel)
    (tmp_path / ls.fly_json).write_text(
        '{"mode": "guest", "dilation": 8.0, "parallel": 3, "wall_s": 50.0, "errors": 0, '
        '"run_wall_s": {"nominal-1": 30.0}}'
    )
    cli.merge_fly(tmp_path, sel, [rt, ls], 60.0)
    fly = json.loads((tmp_path / "fly.json").read_text())
    assert [r["name"] for r in fly["runs"]] == [r.name for r in sel]  # realtime-1 too: judged, failed
    assert fly["run_wall_s"] == {"nominal-1": 30.0} and fly["wall_s"] == 60.0 and fly["mode"] == "guest"
    assert fly["groups"]["realtime"]["runs"] == ["realtime-1"]


def test_rig_and_report_import_no_function_body_modules() -> None:
    """No import hidden in a function body (circles, e.g. report <-> rig, show up at the top)."""
    report_files = sorted((REPO / "hil" / "report").glob("*.py"))
    for path in [*sorted((REPO / "hil" / "rig").glob("*.py")), *report_files]:
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                inner = [
                    (n.module or "") if isinstance(n, ast.ImportFrom) else n.names[0].name
                    for n in ast.walk(fn)
                    if isinstance(n, ast.Import | ast.ImportFrom)
                ]
                # matplotlib only where a figure is drawn (its import costs ~1 s)
                allowed = [m for m in inner if m.startswith("matplotlib")]
                assert len(inner) == len(allowed), f"{path.name}: {fn.name} imports inside its body"
    assert report_files and not any(
        isinstance(n, ast.ImportFrom) and (n.module or "").startswith("hil.rig")
        for path in report_files
        for n in ast.walk(ast.parse(path.read_text()))
    )


def test_a_real_time_bring_up_the_machine_did_not_keep_up_with_is_an_overload(tmp_path: Path) -> None:
    """No IDLE while the plant lagged: the machine's fault (flown again, then degraded); else a failure."""
    res = {"error": "RuntimeError('firmware never reached IDLE (drives not seen?)')", "events": []}
    (tmp_path / "sim.json").write_text('{"max_wall_lag_s": 14.4}')
    why = monitor.overload(res, tmp_path, "track", 1, 8.0)
    assert why is not None and "bring-up" in why
    (tmp_path / "sim.json").write_text('{"max_wall_lag_s": 0.05}')  # under two periods of 80 ms
    assert monitor.overload(res, tmp_path, "track", 1, 8.0) is None


def test_the_slower_second_trajectory_carries_the_plans_provenance(tmp_path: Path) -> None:
    """traj-alt.csv gets a sidecar of its own bytes: `host upload` finds its provenance (the plan's
    scenario, the planner marked slowed) instead of storing it with empty metadata."""
    src, dst = tmp_path / "traj.csv", tmp_path / "traj-alt.csv"
    rows = [f"{i / 100:.2f}," + ",".join(f"{0.1 * i + c:.3f}" for c in range(9)) for i in range(5)]
    src.write_text("t,x,y,psi,theta1,theta2,theta3,x_ch,y_ch,psi_ch\n" + "\n".join(rows) + "\n")
    plan = provenance.of_scenario(REPO / "scenarios" / "paper.toml", "9.9.9")
    provenance.sidecar(src).write_text(plan.sidecar_text(src.read_bytes()))
    prepare.write_slow_variant(src, dst, 1.25)
    got, source = provenance.of_csv(dst)
    assert source == str(provenance.sidecar(dst)) and len(dst.read_text().splitlines()) == 1 + 6
    assert (got.scenario, got.scenario_sha) == (plan.scenario, plan.scenario_sha)
    assert got.scenario_file == plan.scenario_file  # `host upload` checks the robot model against it
    assert got.planner == "ovf-host 9.9.9 slowed 1.25x"
    assert len(got.planner) <= provenance.TEXT_MAX["planner"]  # the link carries all of it
    src.write_text(src.read_text() + "0.05,1,1,1,1,1,1,1,1,1\n")  # the plan's sidecar no longer matches
    with pytest.raises(SystemExit, match="no provenance"):
        prepare.write_slow_variant(src, dst, 1.25)


def _echo() -> int:
    line = sys.stdin.readline().strip()
    print(f"got {line} in {os.getcwd()} with {os.environ.get('FORKED_MARK')}", flush=True)
    return 7


def _boom() -> int:
    raise ValueError("boom")


def _sleeper() -> int:
    time.sleep(600)
    return 0


def test_a_forked_child_talks_over_pipes_and_ends_with_its_own_status(tmp_path: Path) -> None:
    """The plant's process: a function forked from the rig (no exec), with pipes for its stdin and
    stdout, its stderr a file, its own working directory and preexec; never back into the caller."""
    parent = os.getpid()
    with (tmp_path / "err").open("wb") as err:
        p = procs.Forked(_echo, err, tmp_path, lambda: os.environ.__setitem__("FORKED_MARK", "set"))
        assert os.getpid() == parent and "FORKED_MARK" not in os.environ
        p.stdin.write(b"hello\n")
        p.stdin.flush()
        assert p.stdout.readline() == f"got hello in {tmp_path} with set\n".encode()
        assert p.wait(60) == 7 and p.returncode == 7 and p.poll() == 7
        q = procs.Forked(_boom, err, tmp_path)
        assert q.wait(60) == 1 and os.getpid() == parent
        r = procs.Forked(_sleeper, err, tmp_path)
        with pytest.raises(subprocess.TimeoutExpired):
            r.wait(0.2)
        procs.terminate(r, 60)
        assert r.returncode == -signal.SIGTERM
    assert "ValueError: boom" in (tmp_path / "err").read_text()
