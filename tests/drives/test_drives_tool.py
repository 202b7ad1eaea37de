"""`host drives scan|check|configure` against python-canopen LocalNode drives on a python-can virtual bus."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from thirdparty_bus import EDS, FW_CONF, Rig, close, make_rig, wait_until

from hil.thirdparty.joint import Units
from host.cli import main


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = make_rig()
    yield r
    close(r)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[str], str]:
    rc = main(["drives", *argv])
    cap = capsys.readouterr()
    return rc, cap.out.splitlines(), cap.err


def test_scan_lists_every_node_with_identity_and_mapping(
    rig: Rig, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, _ = run(capsys, "scan", *rig.host_args(), "--json")
    assert rc == 0
    nodes = json.loads(out[-1])["nodes"]
    assert sorted(nodes) == ["1", "2", "3"]
    for n, info in nodes.items():
        obj = info["objects"]
        assert info["sdo"] and obj["0x1000:00"] == 0x20192 and obj["0x1018:01"] == 0x4F5646
        assert obj["0x1018:04"] == int(n)  # serial $NODEID
        assert obj["0x1800:01"] == 0x180 + int(n) and obj["0x1A00:02"] == 0x60640020
        assert obj["0x1016:01"] == 0x007F012C and obj["0x1017:00"] == 100 and obj["0x6076:00"] == 100
    rc, out, _ = run(capsys, "scan", *rig.host_args())
    text = "\n".join(out)
    assert rc == 0 and "node 2: NMT pre-operational" in text
    assert "TPDO1: COB-ID 0x182 valid, type 1, map 0x6041:00/16 0x6064:00/32\n" in text + "\n"
    assert "TPDO2: COB-ID 0x282 valid, type 1, map 0x606C:00/32" in text


def test_check_names_each_mismatch_and_configure_fixes_it(
    rig: Rig, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [*rig.host_args(), "--eds", str(EDS), "--firmware-config", str(FW_CONF)]
    rc, out, _ = run(capsys, "check", *args)
    assert rc == 1
    bad = [ln for ln in out if ": expected " in ln]
    # a drive at power-on is in mode 0: the firmware needs CST
    assert len(bad) == 6 and all("0x6060:00" in ln or "0x6061:00" in ln for ln in bad), out
    assert "node 3 (joint3): 0x6061:00 modes of operation display: expected 10" in "\n".join(bad)
    assert bad[0].endswith("actual 0")
    rc, out, _ = run(capsys, "configure", *args)
    assert rc == 0, out
    assert out[-1] == "check: 3 node(s) as configured"
    assert all(d.get(0x6061, 0) == 10 for d in rig.drives.values())
    rc, out, _ = run(capsys, "check", *args)
    assert rc == 0 and out[-1] == "check: 3 node(s) as configured"


def test_check_reports_scaling_objects_of_another_drive(capsys: pytest.CaptureFixture[str]) -> None:
    r = make_rig({2: Units(rated_torque_mnm=120), 3: Units(gear_ratio=50)})
    try:
        args = [*r.host_args(), "--eds", str(EDS), "--firmware-config", str(FW_CONF)]
        assert run(capsys, "configure", *args)[0] == 1
        rc, out, _ = run(capsys, "check", *args)
        assert rc == 1
        assert (
            "node 2 (joint2): 0x6076:00 motor rated torque (mN m): expected 100 (joint2_rated_torque_mNm), "
            "actual 120" in out
        )
        gear = [ln for ln in out if ln.startswith("node 3 (joint3): gear ratio")]
        assert gear == [
            "node 3 (joint3): gear ratio 0x6091:01/0x6091:02: expected 100 (joint3_gear_ratio), "
            "actual 50/1 = 50"
        ]
        assert not any(ln.startswith("node 1") and "expected" in ln for ln in out)
    finally:
        close(r)


OLD_LAYOUT = """
[1A00sub0]
ParameterName=Number of mapped objects
ObjectType=0x7
DataType=0x0005
AccessType=rw
DefaultValue=2
ParameterValue=3
PDOMapping=0

[1A00sub3]
ParameterName=Mapped object 3
ObjectType=0x7
DataType=0x0007
AccessType=rw
DefaultValue=0
ParameterValue=0x2C010010
PDOMapping=0

[1801sub1]
ParameterName=COB-ID
ObjectType=0x7
DataType=0x0007
AccessType=rw
DefaultValue=$NODEID+0x280
ParameterValue=$NODEID+0x80000280
PDOMapping=0
"""  # one TPDO with statusword, position and the 16-bit velocity 0x2C01; TPDO2 off


def dcf_with(tmp_path: Path, sections: str, name: str = "joint.dcf") -> Path:
    """The EDS with some sections replaced (a DCF: ParameterValue set)."""
    text = EDS.read_text()
    for block in sections.strip().split("\n\n"):
        head = block.splitlines()[0]
        start = text.index(head + "\n")
        end = text.find("\n[", start + 1)
        text = text[:start] + block.strip() + "\n" + (text[end:] if end >= 0 else "")
    p = tmp_path / name
    p.write_text(text)
    return p


def test_configure_remaps_pdos_per_dcf(rig: Rig, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    old = dcf_with(tmp_path, OLD_LAYOUT, "old.dcf")
    rc, out, _ = run(capsys, "configure", *rig.host_args(), "--dcf", f"2={old}", "--node", "2")
    assert rc == 0, out
    d = rig.drives[2]
    assert d.get(0x1A00, 0) == 3 and d.get(0x1A00, 3) == 0x2C010010 and d.get(0x1801, 1) == 0x80000282
    args = [*rig.host_args(), "--dcf", f"2={EDS}", "--node", "2"]
    rc, out, _ = run(capsys, "check", *args)
    assert rc == 1
    src = f"({EDS.name} DefaultValue)"
    assert f"node 2 (node 2): 0x1A00:00 Number of mapped objects: expected 2 {src}, actual 3" in out
    assert f"node 2 (node 2): 0x1801:01 COB-ID: expected 0x282, valid {src}, actual 0x80000282" in out
    rc, out, _ = run(capsys, "configure", *args)
    assert rc == 0, out
    assert d.get(0x1A00, 0) == 2 and d.get(0x1801, 1) == 0x282 and d.get(0x1A01, 1) == 0x606C0020
    # the drive now sends both TPDOs at SYNC, in the new layout
    rig.joints[2].angle_rad = 1.0
    rig.joints[2].rate_rad_s = 0.5
    rig.frames(0.05)
    rig.send(0x000, bytes([0x01, 2]))
    assert wait_until(lambda: d.nmt_state == 0x05)
    rig.send(0x080, b"")
    got = dict(rig.frames(1.0))
    assert 0x182 in got and 0x282 in got, got
    assert len(got[0x182]) == 6 and int.from_bytes(got[0x182][2:6], "little", signed=True) == 83443
    assert int.from_bytes(got[0x282], "little", signed=True) == 477  # 0.5 rad/s x 100 in motor rpm


def test_inputs_that_disagree_or_are_wrong_are_exit_2(
    rig: Rig, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = dcf_with(
        tmp_path,
        "[1400sub1]\nParameterName=COB-ID\nObjectType=0x7\nDataType=0x0007\nAccessType=rw\n"
        "DefaultValue=$NODEID+0x200\nParameterValue=0x210\nPDOMapping=0",
    )
    rc, _, err = run(
        capsys, "check", *rig.host_args(), "--dcf", f"1={other}", "--firmware-config", str(FW_CONF)
    )
    assert rc == 2 and "0x1400:01" in err and "joint1_rpdo_cob_id" in err and "make them agree" in err
    assert run(capsys, "check", *rig.host_args(), "--dcf", "one=x.dcf")[0] == 2
    rc, _, err = run(capsys, "check", *rig.host_args(), "--eds", str(tmp_path / "none.eds"))
    assert rc == 2 and "no such file" in err
    rc, _, err = run(capsys, "check", *rig.host_args())
    assert rc == 2 and "--eds" in err
    bad = tmp_path / "bad.conf"
    bad.write_text("joint1_node_id = 300\n")
    rc, _, err = run(capsys, "check", *rig.host_args(), "--eds", str(EDS), "--firmware-config", str(bad))
    assert rc == 2 and "joint1_node_id" in err


def test_no_interface_no_answer_and_abort_codes(rig: Rig, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(capsys, "scan", "--bustype", "socketcan", "--interface", "nosuchcan7", "--listen", "0.1")
    assert rc == 1 and "cannot open CAN interface 'nosuchcan7' (socketcan)" in err
    rc, _, err = run(
        capsys, "scan", "--bustype", "virtual", "--channel", rig.channel + "-empty", "--listen", "0.2"
    )
    assert rc == 1 and "no node answered" in err
    args = [*rig.host_args(), "--eds", str(EDS)]
    rc, out, _ = run(capsys, "check", *args, "--node", "1", "--node", "9", "--timeout", "0.3")
    assert rc == 1
    assert any(ln.startswith("node 9 (node 9): no answer: no SDO answer within 0.3 s") for ln in out), out
    rc, out, _ = run(capsys, "configure", *args, "--node", "1", "--store")
    assert rc == 1
    assert any("0x1010:01" in ln and "SDO abort 0x06020000 (Object does not exist)" in ln for ln in out), out


def test_a_drive_without_gear_and_encoder_objects_is_not_failed_for_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = EDS.read_text()
    for head in (
        "[6091]",
        "[6091sub0]",
        "[6091sub1]",
        "[6091sub2]",
        "[608F]",
        "[608Fsub0]",
        "[608Fsub1]",
        "[608Fsub2]",
    ):
        start = text.index(head + "\n")
        text = text[:start] + text[text.index("\n[", start + 1) + 1 :]
    text = text.replace("39=0x608F\n40=0x6091\n", "").replace("SupportedObjects=41", "SupportedObjects=39")
    eds = tmp_path / "plain.eds"
    eds.write_text(text)
    r = make_rig(nodes=(1,), eds=eds)
    try:
        args = [*r.host_args(), "--eds", str(eds), "--node", "1"]
        cfg = tmp_path / "fw.conf"
        cfg.write_text("joint2_node_id = 5\njoint3_node_id = 6\n")
        rc, out, _ = run(capsys, "configure", *args, "--firmware-config", str(cfg))
        assert rc == 0, out
        assert not any("gear" in ln or "encoder" in ln for ln in out)
        wrong = tmp_path / "fw2.conf"
        wrong.write_text("joint2_node_id = 5\njoint3_node_id = 6\njoint1_rated_torque_mNm = 90\n")
        rc, out, _ = run(capsys, "check", *args, "--firmware-config", str(wrong))
        assert rc == 1 and [ln for ln in out if "expected" in ln] == [
            "node 1 (joint1): 0x6076:00 motor rated torque (mN m): expected 90 (joint1_rated_torque_mNm), "
            "actual 100"
        ]
    finally:
        close(r)
