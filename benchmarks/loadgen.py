"""A cheap load generator and a cheap measuring subscriber for the throughput benchmarks.

Both speak MQTT 3.1.1 over a raw socket (no paho, no pydantic on the hot path), each in a
process of its own, so what they cost is small and measured (their CPU is reported), and the
service under test is what runs out of cores first.

    LOADGEN_PASSWORD=… python benchmarks/loadgen.py publish HOST PORT USER SITE --gloves 40
    LOADGEN_PASSWORD=… python benchmarks/loadgen.py measure HOST PORT USER FILTER... --seconds 12

(passwords come from the environment: `LOADGEN_PASSWORD`, and `LOADGEN_PREDICTOR_PASSWORD` for
`--predictions`; on a command line one that starts with `-` would read as an option.)

`publish` sends every glove's sample at 50 Hz (real takes of the test fixture, pre-encoded:
per message only seq and t_sense_ns are written in), optionally a prediction per sample
(`--predictions`, as a predictor would) and a flood on one glove; it prints one JSON line.
`measure` subscribes at QoS 0 and, per topic kind, takes the age of every message (now − its
`t_sense_ns`; for the twin's state, of each hand's real sample the first time it is shown)
and prints one JSON line of percentiles.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]
SEQ, STAMP = 987654321, 1234567890123456789
# A prediction's trajectory (v2): points 20–100 ms after the sample, as the predictor serves.
POINT_OFFSETS_NS = tuple(h * 1_000_000 for h in (20, 40, 60, 80, 100))


def cpu_s(pid: int | None = None) -> float:
    """User + system CPU seconds of a process (this one by default)."""
    if pid is None:
        t = os.times()
        return t.user + t.system
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n % 128, n // 128
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _str(b: bytes) -> bytes:
    return len(b).to_bytes(2, "big") + b


def connect(host: str, port: int, user: str, password: str) -> socket.socket:
    """A clean MQTT 3.1.1 session (keepalive off) with an accepted CONNACK."""
    body = _str(b"MQTT") + bytes([4, 0xC2]) + (0).to_bytes(2, "big")
    body += _str(f"load-{os.getpid()}-{secrets.token_hex(4)}".encode())
    body += _str(user.encode()) + _str(password.encode())
    s = socket.create_connection((host, port), timeout=10)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    s.sendall(b"\x10" + _varint(len(body)) + body)
    ack = b""
    while len(ack) < 4 and (chunk := s.recv(4 - len(ack))):
        ack += chunk
    if len(ack) != 4 or ack[0] != 0x20 or ack[3] != 0:
        raise ConnectionError(f"CONNACK {ack!r}")
    s.settimeout(None)
    return s


def publish_packet(topic: bytes, payload: bytes) -> bytes:
    body = _str(topic) + payload
    return b"\x30" + _varint(len(body)) + body


class Templates:
    """Pre-encoded sample (and prediction) JSON per take row: seq and stamps filled in."""

    def __init__(self) -> None:
        from shared.recordings import load_recordings
        from shared.schemas import GloveSample, HandAngles, Prediction, TrajectoryPoint

        takes = load_recordings([ROOT / "tests" / "fixtures" / "asl_small"], "dynamic")
        rows = [row for take in takes for row in take.angles]
        self.samples: list[tuple[bytes, bytes]] = []
        self.predictions: list[tuple[bytes, bytes]] = []
        for row in rows:
            hand = HandAngles.from_array(row)
            s = GloveSample(glove="GLOVE", seq=SEQ, t_sense_ns=STAMP, hand=hand, source="replay")
            head, tail = s.model_dump_json().split('"GLOVE"')
            self.samples.append((head.encode() + b'"', b'"' + tail.encode()))
            points = tuple(
                TrajectoryPoint(t_target_ns=STAMP + dt, hand=hand) for dt in POINT_OFFSETS_NS
            )
            p = Prediction(
                glove="GLOVE",
                seq=SEQ,
                t_sense_ns=STAMP,
                horizon_ms=20.0,
                t_target_ns=points[0].t_target_ns,
                hand=hand,
                points=points,
                predictor="loadgen",
                real=hand,  # as the predictor sends it (the twin's sample_input=fallback)
            )
            head, tail = p.model_dump_json().split('"GLOVE"')
            self.predictions.append((head.encode() + b'"', b'"' + tail.encode()))

    @staticmethod
    def fill(
        parts: tuple[bytes, bytes],
        glove: bytes,
        seq: int,
        stamp: int,
        offsets: tuple[int, ...] = (),
    ) -> bytes:
        """The template with its glove, seq and sense stamp; `offsets`: the prediction's
        point stamps (`POINT_OFFSETS_NS` after the sense stamp)."""
        head, tail = parts
        s, t = str(seq).encode(), str(stamp).encode()
        out = tail.replace(str(SEQ).encode(), s, 1).replace(str(STAMP).encode(), t)
        for dt in offsets:
            out = out.replace(str(STAMP + dt).encode(), str(stamp + dt).encode())
        return head + glove + out


def run_publish(args: argparse.Namespace) -> None:
    tpl = Templates()
    sock = connect(args.host, args.port, args.user, os.environ["LOADGEN_PASSWORD"])
    # Predictions come from the predictor's user (the broker's ACL): a connection of their own.
    psock = (
        connect(args.host, args.port, "predictor", os.environ["LOADGEN_PREDICTOR_PASSWORD"])
        if args.predictions
        else None
    )
    gloves = [f"{args.prefix}{i:03d}" for i in range(args.gloves)]
    site = args.site.encode()
    sample_topics = [b"greentwin/" + site + b"/glove/" + g.encode() + b"/sample" for g in gloves]
    pred_topics = [b"greentwin/" + site + b"/glove/" + g.encode() + b"/predicted" for g in gloves]
    if args.announce:  # retained glove/{g}/online, as glove_ingest does (for predictor shards)
        from shared.schemas import GloveOnline

        for g in gloves:
            on = GloveOnline(glove=g, state="online", t_ns=time.time_ns()).model_dump_json()
            topic = b"greentwin/" + site + b"/glove/" + g.encode() + b"/online"
            body = _str(topic) + on.encode()
            sock.sendall(b"\x31" + _varint(len(body)) + body)  # QoS 0, retained
        time.sleep(args.settle)
    n_rows = len(tpl.samples)
    shift = n_rows // max(1, len(gloves))
    period = 1.0 / args.rate
    flood_topic = sample_topics[0] if args.flood else b""
    cpu0, t0 = cpu_s(), time.monotonic()
    sent = late_ticks = tick = 0
    flood_seq = 10**9
    worst_late = 0.0
    while True:
        due = t0 + tick * period
        now = time.monotonic()
        if now - t0 >= args.seconds:
            break
        if due > now:
            time.sleep(due - now)
        elif now - due > period:
            late_ticks += 1
        worst_late = max(worst_late, time.monotonic() - due)
        stamp = time.time_ns()
        buf = bytearray()
        pbuf = bytearray()
        for i, g in enumerate(gloves):
            parts = tpl.samples[(tick + i * shift) % n_rows]
            gb = g.encode()
            buf += publish_packet(sample_topics[i], tpl.fill(parts, gb, tick, stamp))
            if psock is not None:
                pp = tpl.predictions[(tick + i * shift) % n_rows]
                pbuf += publish_packet(
                    pred_topics[i], tpl.fill(pp, gb, tick, stamp, POINT_OFFSETS_NS)
                )
        for _ in range(int(args.flood * period)):
            parts = tpl.samples[flood_seq % n_rows]
            payload = tpl.fill(parts, gloves[0].encode(), flood_seq, stamp)
            buf += publish_packet(flood_topic, payload)
            flood_seq += 1
        sock.sendall(buf)
        if psock is not None:
            psock.sendall(pbuf)
        sent += len(gloves)
        tick += 1
    elapsed = time.monotonic() - t0
    for s_ in (sock, psock):
        if s_ is not None:
            s_.sendall(b"\xe0\x00")
            s_.close()
    print(
        json.dumps(
            {
                "sent": sent,
                "elapsed_s": elapsed,
                "hz_per_glove": sent / elapsed / max(1, len(gloves)),
                "late_ticks": late_ticks,
                "worst_late_ms": worst_late * 1e3,
                "cpu_pct": 100 * (cpu_s() - cpu0) / elapsed,
            }
        ),
        flush=True,
    )


_STAMP = re.compile(rb'"t_sense_ns":(\d+)')
_HAND = re.compile(rb'"glove":"([^"]+)".*?"real_t_sense_ns":(null|\d+)')


def kind_of(topic: bytes) -> str:
    return topic.rsplit(b"/", 1)[-1].decode(errors="replace")


def run_measure(args: argparse.Namespace) -> None:
    import numpy as np

    sock = connect(args.host, args.port, args.user, os.environ["LOADGEN_PASSWORD"])
    body = (1).to_bytes(2, "big") + b"".join(_str(f.encode()) + b"\x00" for f in args.filters)
    sock.sendall(b"\x82" + _varint(len(body)) + body)
    ages: dict[str, list[float]] = {}
    counts: dict[str, int] = {}
    per_glove_seq: dict[bytes, int] = {}
    shown: dict[bytes, bytes] = {}  # glove → real_t_sense_ns last seen in a twin state
    gaps = 0
    buf = b""
    end = time.monotonic() + args.seconds
    sock.settimeout(0.5)
    cpu0 = cpu_s()
    warm_until = time.time_ns() + int(args.warmup * 1e9)
    print("ready", flush=True)
    while time.monotonic() < end:
        try:
            chunk = sock.recv(1 << 20)
        except TimeoutError:
            continue
        if not chunk:
            break
        now = time.time_ns()
        buf += chunk
        pos = 0
        while True:
            if len(buf) - pos < 2:
                break
            mult, length, i = 1, 0, pos + 1
            while i < len(buf):
                b = buf[i]
                length += (b & 0x7F) * mult
                mult *= 128
                i += 1
                if not b & 0x80:
                    break
            else:
                break
            if i + length > len(buf):
                break
            kind = buf[pos] >> 4
            packet = buf[i : i + length]
            pos = i + length
            if kind != 3:
                continue
            tlen = int.from_bytes(packet[:2], "big")
            topic = packet[2 : 2 + tlen]
            payload = packet[2 + tlen :]
            k = kind_of(topic)
            if now < warm_until:
                continue
            counts[k] = counts.get(k, 0) + 1
            if k == "state":
                # The twin's state: each hand's newest real sample, the first time it shows.
                for glove, stamp in _HAND.findall(payload):
                    if stamp != b"null" and shown.get(glove) != stamp:
                        shown[glove] = stamp
                        ages.setdefault(k, []).append((now - int(stamp)) / 1e6)
                continue
            stamps = _STAMP.findall(payload)
            if not stamps:
                continue
            newest = max(int(x) for x in stamps)
            ages.setdefault(k, []).append((now - newest) / 1e6)
            if k == "sample" and args.gaps:
                m = re.search(rb'"seq":(\d+)', payload)
                if m:
                    seq = int(m.group(1))
                    last = per_glove_seq.get(topic)
                    if last is not None and seq > last + 1:
                        gaps += seq - last - 1
                    per_glove_seq[topic] = seq
        buf = buf[pos:]
    window = (time.time_ns() - warm_until) / 1e9
    out: dict[str, object] = {
        "cpu_pct": 100 * (cpu_s() - cpu0) / args.seconds,
        "gaps": gaps,
        "window_s": window,
    }
    for k, n in counts.items():
        out[k] = {"n": n}
    for k, xs in ages.items():
        a = np.array(xs)
        out[k] = {
            "n": counts[k],
            "ages": len(xs),
            "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()),
        }
    print(json.dumps(out), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("publish", "measure"):
        p = sub.add_parser(name)
        p.add_argument("host")
        p.add_argument("port", type=int)
        p.add_argument("user")
    pub = sub.choices["publish"]
    pub.add_argument("site")
    pub.add_argument("--gloves", type=int, default=10)
    pub.add_argument("--prefix", default="g")
    pub.add_argument("--rate", type=float, default=50.0)
    pub.add_argument("--seconds", type=float, default=10.0)
    pub.add_argument("--predictions", action="store_true", help="and one prediction per sample")
    pub.add_argument("--flood", type=float, default=0.0, help="extra samples/s on glove 0")
    pub.add_argument("--announce", action="store_true", help="retained glove/{g}/online first")
    pub.add_argument("--settle", type=float, default=1.0, help="seconds after announcing")
    mea = sub.choices["measure"]
    mea.add_argument("filters", nargs="+")
    mea.add_argument("--seconds", type=float, default=12.0)
    mea.add_argument("--warmup", type=float, default=0.0, help="ignore what arrives before")
    mea.add_argument("--gaps", action="store_true", help="count seq gaps of samples")
    args = ap.parse_args()
    (run_publish if args.cmd == "publish" else run_measure)(args)


if __name__ == "__main__":
    main()
