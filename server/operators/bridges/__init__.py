"""Device bridges: processes on the capture PC that read a real device's stream and publish wire
format v1 over zenoh, as the reference publisher does (`extremcontrol bridge KIND`).

`optitrack` reads Motive's rigid bodies over unicast NatNet; `steamvr-udp` the UDP text packets
of the paper's SteamVR streamer. The device formats are parsed by pure modules
(`natnet_protocol`, `steamvr_protocol`, `messages`); the sockets live in `optitrack` and
`steamvr_udp`, zenoh and the status line in `run`.

`openvr` (SteamVR on this PC, through pyopenvr) and `pico` (a PICO headset through the
XRoboToolkit PC Service SDK) poll an optional SDK instead: each SDK's calls are in one adapter
(`OpenVRDevices`, `PicoDevices`, which import the SDK only when they connect), the poses become
bodies in pure modules (`openvr_poses`, `pico_poses`), the roles file and the assignment of
devices to roles are `roles`, and the fixed-rate poll is `polling`.
"""

from server.operators.bridges.common import BridgeCfg, BridgeError, DeviceSample
from server.operators.bridges.messages import FrameSequencer, optitrack_bodies, steamvr_bodies
from server.operators.bridges.openvr_poses import DevicePose, openvr_bodies
from server.operators.bridges.openvr_reader import OpenVRCfg, OpenVRDevices, OpenVRReader
from server.operators.bridges.optitrack import NatNetReader, OptiTrackCfg
from server.operators.bridges.pico_poses import PicoState, pico_bodies
from server.operators.bridges.pico_reader import PicoCfg, PicoDevices, PicoReader
from server.operators.bridges.polling import PollClock, PolledCfg, PolledReader
from server.operators.bridges.roles import ROLES, assign_roles, load_roles
from server.operators.bridges.run import WirePublisher, run_bridge
from server.operators.bridges.stats import BridgeStats
from server.operators.bridges.steamvr_protocol import SteamVRPacket, parse_packet
from server.operators.bridges.steamvr_udp import SteamVRUdpCfg, SteamVRUdpReader

__all__ = ["ROLES", "BridgeCfg", "BridgeError", "BridgeStats", "DevicePose", "DeviceSample",
           "FrameSequencer", "NatNetReader", "OpenVRCfg", "OpenVRDevices", "OpenVRReader",
           "OptiTrackCfg", "PicoCfg", "PicoDevices", "PicoReader", "PicoState", "PollClock",
           "PolledCfg", "PolledReader", "SteamVRPacket", "SteamVRUdpCfg", "SteamVRUdpReader",
           "WirePublisher", "assign_roles", "load_roles", "openvr_bodies", "optitrack_bodies",
           "parse_packet", "pico_bodies", "run_bridge", "steamvr_bodies"]
