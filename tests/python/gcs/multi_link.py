"""Several ground stations at once, on different kinds of link, each answered on its own:
udpout (the vehicle sends to us), udpin (we write first, the vehicle answers whoever talks),
tcpin (MAVLink over a TCP stream).

usage: multi_link.py UDPOUT_PORT UDPIN_PORT TCP_PORT
"""
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from common import fail, recv

p_out, p_in, p_tcp = (int(a) for a in sys.argv[1:4])
ml = mavutil.mavlink
links = {
    "udpout": mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_out}", source_system=201),
    "udpin": mavutil.mavlink_connection(f"udpout:127.0.0.1:{p_in}", source_system=202),
    "tcpin": None,
}
# The vehicle only learns a udpin peer when it writes: say hello.
deadline = time.time() + 15
while time.time() < deadline:
    links["udpin"].mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    if links["udpin"].recv_match(type="HEARTBEAT", blocking=True, timeout=0.5):
        break
else:
    fail("no HEARTBEAT on the udpin link")
while time.time() < deadline and links["tcpin"] is None:
    try:
        links["tcpin"] = mavutil.mavlink_connection(f"tcp:127.0.0.1:{p_tcp}", source_system=203, retries=1)
    except Exception:
        time.sleep(0.2)
if links["tcpin"] is None:
    fail("cannot connect to the tcpin link")
for name, m in links.items():
    if m.wait_heartbeat(timeout=10) is None:
        fail(f"no HEARTBEAT on {name}")
    print(name, "heartbeat, mode", m.flightmode, flush=True)

# Each link asks for a different parameter; each answer comes back on the asking link only.
names = {"udpout": b"MIS_TAKEOFF_ALT", "udpin": b"MPC_XY_CRUISE", "tcpin": b"NAV_ACC_RAD"}
for name, m in links.items():
    m.mav.param_request_read_send(1, 1, names[name], -1)
for name, m in links.items():
    want = names[name].decode()
    got = []
    end = time.time() + 3
    while time.time() < end:
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if p is not None:
            got.append(p.param_id)
    if want not in got:
        fail(f"{name}: no PARAM_VALUE {want}; got {got}")
    others = [g for g in got if g != want]
    if others:
        fail(f"{name}: answers meant for other links arrived here: {others}")
    print(name, "answered", want, flush=True)

# A command on the TCP link is ACKed there.
m = links["tcpin"]
m.mav.command_long_send(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0, ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
ack = recv(m, "COMMAND_ACK", 3, lambda a: a.command == ml.MAV_CMD_REQUEST_MESSAGE)
ver = recv(m, "AUTOPILOT_VERSION", 3)
if ack is None or ack.result != ml.MAV_RESULT_ACCEPTED or ver is None:
    fail(f"REQUEST_MESSAGE on tcp: ack {ack}, version {ver}")
if not ver.capabilities & ml.MAV_PROTOCOL_CAPABILITY_MISSION_INT:
    fail("AUTOPILOT_VERSION lacks MISSION_INT")
print("tcp command acked, capabilities", hex(ver.capabilities), flush=True)
print("OK")
