"""The NatNet parser against packets the simulator builds from the protocol description."""

from __future__ import annotations

import pytest

from server.operators import bridges
from server.operators.bridges import natnet_protocol as nn
from tests.bridges.natnet_sim import (
    CLOCK_HZ,
    SimBody,
    frame_of_data,
    model_definitions,
    server_info,
)

BODIES = [SimBody(1, "Hip", (0.1, 0.9, 0.2), (0.0, 0.0, 0.0, 1.0)),
          SimBody(3, "LHand", (0.2, 1.4, 0.6), (0.0, 0.2588190451, 0.0, 0.9659258263),
                  tracked=False)]


def test_every_exported_name_exists():
    for name in bridges.__all__:
        assert hasattr(bridges, name), name


@pytest.mark.parametrize("version", [(3, 0, 0, 0), (4, 0, 0, 0), (4, 1, 0, 0), (4, 2, 0, 0)])
def test_frame_and_model_definitions_parse_in_every_version(version):
    message_id, payload = nn.split_packet(frame_of_data(4711, BODIES, version, 1000, 41000,
                                                        models_changed=True))
    assert message_id == nn.NAT_FRAMEOFDATA
    frame = nn.parse_frame(payload, version)
    assert frame.frame_number == 4711
    assert [rb.id for rb in frame.rigid_bodies] == [1, 3]
    assert [rb.tracked for rb in frame.rigid_bodies] == [True, False]
    assert frame.rigid_bodies[1].quat_xyzw == pytest.approx(BODIES[1].quat_xyzw, abs=1e-7)
    assert frame.rigid_bodies[0].position == pytest.approx(BODIES[0].position, abs=1e-7)
    # The suffix after skeletons, labeled markers, force plates and devices was reached.
    assert (frame.mid_exposure_ticks, frame.transmit_ticks) == (1000, 41000)
    assert frame.timestamp_s == pytest.approx(4711 / 120)
    assert frame.models_changed
    message_id, payload = nn.split_packet(model_definitions(BODIES, version))
    assert message_id == nn.NAT_MODELDEF
    assert nn.parse_model_definitions(payload, version) == {1: "Hip", 3: "LHand"}


def test_server_info_and_requests():
    message_id, payload = nn.split_packet(server_info((4, 1, 0, 0)))
    info = nn.parse_server_info(payload)
    assert message_id == nn.NAT_SERVERINFO
    assert (info.app_name, info.natnet_version, info.clock_hz) == ("Motive", (4, 1, 0, 0),
                                                                   CLOCK_HZ)
    assert not info.multicast
    connect = nn.connect_request()
    # message id 0, then the sSender payload: 256-byte name, app version, NatNet version.
    assert connect[:4] == (0).to_bytes(2, "little") + (264).to_bytes(2, "little")
    assert connect[-4:] == bytes((4, 1, 0, 0))
    assert nn.keep_alive_request() == bytes((10, 0, 0, 0))
    assert nn.model_definitions_request() == bytes((4, 0, 0, 0))


def test_bad_packets_raise_a_format_error():
    good = frame_of_data(1, BODIES)
    with pytest.raises(nn.NatNetFormatError):
        nn.split_packet(good[:-3])  # the header's size disagrees with the datagram
    _, payload = nn.split_packet(good)
    with pytest.raises(nn.NatNetFormatError):
        nn.parse_frame(payload[:30], (4, 1, 0, 0))  # cut inside the rigid bodies
    with pytest.raises(nn.NatNetFormatError):
        nn.parse_frame(payload, (2, 9, 0, 0))
    # Cut after the rigid bodies: the bodies stay, the timestamps are unknown.
    frame = nn.parse_frame(payload[:-20], (4, 1, 0, 0))
    assert len(frame.rigid_bodies) == 2 and frame.transmit_ticks == 0
