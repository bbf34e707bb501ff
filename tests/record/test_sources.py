"""rehearse.record.sources: what a `rehearse record --source URL` names, read before any port opens."""

from __future__ import annotations

import pytest

from rehearse.errors import RehearseError
from rehearse.record.sources import parse_mocap_source
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"


def test_an_osc_source_over_tcp_with_a_preset_and_its_scale() -> None:
    src = parse_mocap_source("osc.tcp://127.0.0.1:9000?preset=kinectv2&scale=0.01")
    assert (src.kind, src.transport, src.host, src.port) == ("osc", "tcp", "127.0.0.1", 9000)
    assert src.preset is not None and src.clip is None
    assert src.stream["scale"] == 0.01  # ?scale= overrides the preset's units in what the take log says


def test_a_binary_bvh_broadcast_is_renumbered_by_arrival_and_names_its_reference() -> None:
    src = parse_mocap_source("bvh.udp://0.0.0.0:7002?reference=neuron.bvh")
    assert (src.kind, src.transport, src.port) == ("bvh", "udp", 7002)
    assert src.stream == {"preset": "axis_neuron", "space": "channels", "numbered": "arrival"}
    assert src.reference == "neuron.bvh"
    text = parse_mocap_source("bvh://127.0.0.1:7001")
    assert text.transport == "tcp" and "numbered" not in text.stream


def test_a_sim_source_reads_its_clip_and_streams_it_over_the_transport_asked_for() -> None:
    src = parse_mocap_source(f"sim://{CLIP}?transport=bvh.udp")
    assert (src.kind, src.transport, src.port) == ("bvh", "udp", 0)  # port 0: any free one
    assert src.clip is not None and src.clip.frame_count > 0
    assert src.reference == ""  # the clip is the rig: no reference BVH is looked up
    assert parse_mocap_source(f"sim://{CLIP}").kind == "osc"


@pytest.mark.parametrize(("url", "said"), [
    ("osc://127.0.0.1:9000?reference=x.bvh", "unknown option 'reference' (known: preset, scale)"),
    ("osc://127.0.0.1:9000?scale=big", "scale=big: expected a number"),
    ("sim://no/such.bvh", "no such BVH file no/such.bvh"),
    (f"sim://{CLIP}?transport=carrier-pigeon", "transport is udp, tcp, bvh or bvh.udp"),
    ("http://127.0.0.1:9000", "expected osc://HOST:PORT"),
])
def test_a_wrong_source_is_one_line_naming_what_is_wrong(url: str, said: str) -> None:
    with pytest.raises(RehearseError, match="--source|no such") as err:
        parse_mocap_source(url)
    assert said in str(err.value) and "\n" not in str(err.value)
