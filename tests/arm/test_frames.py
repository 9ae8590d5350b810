"""The serial frames, byte for byte against the golden frames the firmware tests share."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.arm_commander import frames as p

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "arm" / "golden_frames.txt"


def golden() -> list[tuple[str, str, int, bytes, list[int]]]:
    out = []
    for line in GOLDEN.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        head, _, vals = line.partition(":")
        name, kind, seq, hexdata = head.split()
        out.append((name, kind, int(seq), bytes.fromhex(hexdata), [int(v) for v in vals.split()]))
    return out


def test_crc_is_ccitt_false() -> None:
    assert p.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("frame", golden(), ids=lambda f: f[0])
def test_golden_frames(frame: tuple[str, str, int, bytes, list[int]]) -> None:
    _name, kind, seq, data, vals = frame
    parser = p.FrameParser()
    got = parser.feed(data)
    if kind == "BAD":
        assert got == [] and sum(parser.errors.values()) >= 1
        return
    assert len(got) == 1 and got[0].seq == seq
    f = got[0]
    if kind == "CMD":
        assert p.encode_command(seq, [v / 100 for v in vals]) == data
        assert [round(x * 100) for x in f.joints_deg()] == vals
    elif kind == "STATE":
        assert p.encode_state(seq, [v / 100 for v in vals[:6]], vals[6]) == data
        assert f.flags() == vals[6]
    elif kind == "ACK":
        assert p.encode_ack(seq, vals[0], vals[1]) == data
        assert f.ack() == (vals[0], vals[1])
    elif kind == "STOP":
        assert p.encode_stop(seq) == data


def test_parser_resyncs_after_noise_and_split_reads() -> None:
    frames = [d for _, k, _, d, _ in golden() if k != "BAD"]
    bads = [d for _, k, _, d, _ in golden() if k == "BAD"]
    stream = b"\x00\xa5\xff" + frames[0] + bads[0] + frames[1] + b"junk" + frames[2] + bads[1]
    stream += frames[3]
    parser = p.FrameParser()
    got = []
    for i in range(0, len(stream), 3):  # three bytes at a time, as a UART delivers them
        got.extend(parser.feed(stream[i : i + 3]))
    assert [f.seq for f in got] == [1, 258, 65535, 7]
    assert parser.errors.get("noise", 0) >= 1 and parser.errors.get("bad_crc", 0) >= 1


def test_out_of_range_angles_cannot_be_encoded() -> None:
    with pytest.raises(ValueError):
        p.encode_command(1, [181, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError):
        p.encode_command(1, [0, 0, 0])
