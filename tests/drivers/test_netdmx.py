"""Art-Net ArtDmx and sACN E1.31 packets, byte for byte, and received by olad.

Specs: Art-Net 4 (Artistic Licence), "ArtDmx" packet definition (OpCode
0x5000 little endian, ProtVer 14, Sequence, Physical, SubUni, Net, Length big
endian); ANSI E1.31-2016 §4 (packet layout, table 4-1), §6.2.6 (options,
Stream_Terminated), §9.3.1 (multicast addressing).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers import DecodeError, netdmx
from tests.conftest import REPO, require_program
from tests.drivers.peers import Olad, public_dir, wait_for


def test_artdmx_header_byte_for_byte():
    pkt = netdmx.encode_artdmx(1, bytes([0, 0]))
    # "Art-Net\0" | OpCode 0x5000 LE | ProtVer 0,14 | Sequence | Physical | SubUni | Net | LengthHi,Lo | data
    assert pkt.hex() == "4172742d4e657400" "0050" "000e" "00" "00" "01" "00" "0002" "0000"
    big = netdmx.encode_artdmx(netdmx.port_address(1, 2, 3), bytes(range(5)), sequence=7, physical=2)
    assert big[12:16] == bytes([7, 2, 0x23, 0x01]) and big[16:18] == b"\x00\x06"  # odd 5 padded to even 6
    assert netdmx.decode_artdmx(big) == netdmx.ArtDmx(0x123, 7, 2, bytes(range(5)) + b"\x00")


def test_e131_layout_byte_for_byte():
    cid = bytes(range(16))
    pkt = netdmx.encode_e131(1, bytes(512), cid=cid, source_name="rehearse", priority=100, sequence=5)
    assert len(pkt) == 638
    assert pkt[0:4] == bytes([0x00, 0x10, 0x00, 0x00])  # preamble, postamble size
    assert pkt[4:16] == b"ASC-E1.17\x00\x00\x00"
    assert pkt[16:18] == bytes([0x72, 0x6E])  # flags 0x7, length 622
    assert pkt[18:22] == bytes([0, 0, 0, 4]) and pkt[22:38] == cid  # VECTOR_ROOT_E131_DATA
    assert pkt[38:40] == bytes([0x72, 0x58]) and pkt[40:44] == bytes([0, 0, 0, 2])  # framing: 600, data packet
    assert pkt[44:52] == b"rehearse" and pkt[52:108] == bytes(56)
    assert pkt[108] == 100 and pkt[109:111] == b"\x00\x00" and pkt[111] == 5 and pkt[112] == 0
    assert pkt[113:115] == b"\x00\x01"  # universe 1
    assert pkt[115:117] == bytes([0x72, 0x0B]) and pkt[117] == 0x02 and pkt[118] == 0xA1  # DMP: 523
    assert pkt[119:125] == bytes([0, 0, 0, 1, 0x02, 0x01]) and pkt[125] == 0  # first 0, inc 1, count 513, SC
    assert netdmx.sacn_multicast_group(1) == "239.255.0.1" and netdmx.sacn_multicast_group(300) == "239.255.1.44"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=700))
def test_decoders_give_decode_error_only(buf):
    for dec in (netdmx.decode_artdmx, netdmx.decode_e131):
        try:
            dec(buf)
        except DecodeError:
            pass


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 63999), st.binary(max_size=512), st.integers(0, 255), st.integers(0, 200))
def test_e131_round_trip(universe, data, seq, prio):
    cid = uuid.uuid4().bytes
    p = netdmx.decode_e131(netdmx.encode_e131(universe, data, cid=cid, sequence=seq, priority=prio))
    assert (p.universe, p.data, p.sequence, p.priority, p.cid) == (universe, data, seq, prio, cid)


def test_senders_refresh_and_sacn_terminates_only_on_close():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    port = rx.getsockname()[1]
    s = netdmx.SacnSender("127.0.0.1", universe=7, port=port, rate_hz=40, bind="127.0.0.1").start()
    s.set_channels([1, 2, 3])
    time.sleep(0.5)
    s.close()
    pkts = []
    rx.settimeout(0.2)
    try:
        while True:
            pkts.append(netdmx.decode_e131(rx.recv(1000)))
    except TimeoutError:
        pass
    rx.close()
    assert len(pkts) >= 15  # held and repeated at ~40 Hz with no new data
    assert all(not p.terminated for p in pkts[:-3]) and all(p.terminated for p in pkts[-3:])
    assert pkts[-1].data[:3] == bytes([1, 2, 3])
    seqs = [p.sequence for p in pkts]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False))


@pytest.mark.peer
def test_artnet_received_by_olad_on_loopback():
    require_program("olad")
    with public_dir() as tmp, Olad(tmp, {"artnet": {"ip": "127.0.0.1", "use_loopback": "true"}}) as ola:
        art_in = [p for p in ola.ports() if not p["is_output"]][0]
        ola.patch(3, [art_in["id"]])
        look = bytes((5 * i + 2) % 256 for i in range(512))
        with netdmx.ArtNetSender("127.0.0.1", universe=3) as art:
            art.set_channels(look)
            got = wait_for(lambda: (d := ola.get_dmx(3)) == list(look) and d, 5, "olad to show the look")
            art.set_channels([0] * 10, first=1)  # a change is picked up too
            wait_for(lambda: ola.get_dmx(3)[:11] == [0] * 10 + [look[10]], 5, "the change")
    assert got == list(look)


SACN_SENDER = """
import sys, time
sys.path.insert(0, {repo!r})
from rehearse.drivers.netdmx import SacnSender
s = SacnSender("127.0.0.1", universe=2, bind="127.0.0.1").start()
s.set_channels(bytes((11 * i + 3) % 256 for i in range(512)))
time.sleep({seconds})
s.close()
"""


@pytest.mark.peer
def test_sacn_received_by_olad_in_a_private_netns():
    """E1.31 in OLA needs a non-loopback interface: a veth pair inside a netns we create."""
    require_program("olad")
    require_program("ip")
    require_program("curl")
    if os.geteuid() != 0:
        pytest.skip("creating a network namespace needs root")
    ns = f"rehearse{os.getpid()}"

    def ip(*args):
        subprocess.run(["ip", "netns", "exec", ns, "ip", *args], check=True, timeout=5)

    subprocess.run(["ip", "netns", "add", ns], check=True, timeout=5)
    try:
        ip("link", "set", "lo", "up")
        ip("link", "add", "rhv0", "type", "veth", "peer", "name", "rhv1")
        ip("addr", "add", "127.0.0.2/32", "dev", "rhv0")
        ip("link", "set", "rhv0", "up")
        ip("link", "set", "rhv1", "up")
        with public_dir() as tmp, Olad(tmp, {"e131": {"ip": "127.0.0.2"}}, netns=ns) as ola:
            e_in = wait_for(lambda: [p for p in ola.ports() if not p["is_output"]], 5, "the E1.31 input port")[0]
            ola.patch(2, [e_in["id"]])
            sender = subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, "-c", SACN_SENDER.format(repo=str(REPO), seconds=4)]
            )
            try:
                look = [(11 * i + 3) % 256 for i in range(512)]
                wait_for(lambda: ola.get_dmx(2) == look, 6, "olad to show the sACN look", step_s=0.2)
            finally:
                sender.wait(10)
            assert sender.returncode == 0
    finally:
        subprocess.run(["ip", "netns", "del", ns], timeout=5)
