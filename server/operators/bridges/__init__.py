"""Device bridges: processes on the capture PC that read a real device's stream and publish wire
format v1 over zenoh, as the reference publisher does (`extremcontrol bridge KIND`).

`optitrack` reads Motive's rigid bodies over unicast NatNet; `steamvr-udp` the UDP text packets
of the paper's SteamVR streamer. The device formats are parsed by pure modules
(`natnet_protocol`, `steamvr_protocol`, `messages`); the sockets live in `optitrack` and
`steamvr_udp`, zenoh and the status line in `run`.
"""

from server.operators.bridges.common import BridgeCfg, BridgeError, DeviceSample
from server.operators.bridges.messages import FrameSequencer, optitrack_bodies, steamvr_bodies
from server.operators.bridges.optitrack import NatNetReader, OptiTrackCfg
from server.operators.bridges.run import WirePublisher, run_bridge
from server.operators.bridges.stats import BridgeStats
from server.operators.bridges.steamvr_protocol import SteamVRPacket, parse_packet
from server.operators.bridges.steamvr_udp import SteamVRUdpCfg, SteamVRUdpReader

__all__ = ["BridgeCfg", "BridgeError", "BridgeStats", "DeviceSample", "FrameSequencer",
           "NatNetReader", "OptiTrackCfg", "SteamVRPacket", "SteamVRUdpCfg", "SteamVRUdpReader",
           "WirePublisher", "optitrack_bodies", "parse_packet", "run_bridge", "steamvr_bodies"]
