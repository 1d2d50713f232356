"""pymavlink as scripts use it: mode by name, WPL upload with mavwp over the float MISSION_ITEM
protocol, download and compare item by item, parameters, arm, AUTO.MISSION, every
MISSION_ITEM_REACHED once, land.

usage: pymavlink_mission.py PORT WORKDIR
"""
import math
import os
import struct
import sys
import time

from pymavlink import mavutil, mavwp

from common import command, connect, fail, home_position, recv, wait_armable, wait_disarmed

port, work = int(sys.argv[1]), sys.argv[2]
ml = mavutil.mavlink
m = connect(port)
if m.flightmode not in ("LOITER", "HOLD", "AUTO"):
    fail(f"flight mode by name: {m.flightmode!r}")
print("mode", m.flightmode, flush=True)
wait_armable(m)

home = home_position(m)
lat0, lon0, alt0 = home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3

# A QGC WPL 110 file: line 0 is home (not uploaded to a PX4 vehicle), then a square at 5 m.
square = [(8, 0), (8, 8), (0, 8), (0, 0)]
path = os.path.join(work, "square.waypoints")
with open(path, "w") as f:
    f.write("QGC WPL 110\n")
    f.write(f"0\t1\t0\t16\t0\t0\t0\t0\t{lat0:.8f}\t{lon0:.8f}\t{alt0:.3f}\t1\n")
    for i, (n, e) in enumerate(square, start=1):
        lat = lat0 + n / 111_320.0
        lon = lon0 + e / (111_320.0 * math.cos(math.radians(lat0)))
        f.write(f"{i}\t0\t3\t16\t0\t1\t0\tnan\t{lat:.8f}\t{lon:.8f}\t5.000\t1\n")
loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
if loader.load(path) != len(square) + 1:
    fail("mavwp did not read the file")
items = []
for i in range(1, loader.count()):
    w = loader.wp(i)
    w.seq = i - 1
    items.append(w)

# Upload (float MISSION_ITEM answers, whatever request type the vehicle sends).
m.mav.mission_count_send(1, 1, len(items))
deadline = time.time() + 10
while True:
    msg = m.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=1)
    if time.time() > deadline:
        fail("upload did not finish in 10 s")
    if msg is None:
        continue
    if msg.get_type() == "MISSION_ACK":
        if msg.type != ml.MAV_MISSION_ACCEPTED:
            fail(f"upload rejected: {msg}")
        break
    m.mav.send(items[msg.seq])
print("uploaded", len(items), flush=True)

# Download with float requests, compare item by item.
m.mav.mission_request_list_send(1, 1)
count = recv(m, "MISSION_COUNT", 3)
if count is None or count.count != len(items):
    fail(f"MISSION_COUNT {count}")
for i, sent in enumerate(items):
    m.mav.mission_request_send(1, 1, i)
    got = recv(m, "MISSION_ITEM", 3, lambda x, i=i: x.seq == i)
    if got is None:
        fail(f"no MISSION_ITEM {i}")
    # MISSION_ITEM carries float32 coordinates: compare with what was on the wire.
    f32 = lambda v: struct.unpack("f", struct.pack("f", v))[0]
    same = (got.command == sent.command and got.frame == sent.frame
            and got.x == f32(sent.x) and got.y == f32(sent.y) and abs(got.z - sent.z) < 1e-3
            and abs(got.param2 - sent.param2) < 1e-6)
    if not same:
        fail(f"item {i} differs: sent {sent} got {got}")
m.mav.mission_ack_send(1, 1, ml.MAV_MISSION_ACCEPTED)
print("downloaded and compared", len(items), flush=True)

# Parameters: list all, set one, read it back by name.
m.mav.param_request_list_send(1, 1)
params = {}
total = None
deadline = time.time() + 5
while time.time() < deadline and (total is None or len(params) < total):
    p = recv(m, "PARAM_VALUE", 1)
    if p is not None:
        params[p.param_id] = p.param_value
        total = p.param_count
if total is None or len(params) != total or "MPC_XY_CRUISE" not in params:
    fail(f"parameter list incomplete: {len(params)} of {total}")
m.mav.param_set_send(1, 1, b"NAV_ACC_RAD", 1.5, ml.MAV_PARAM_TYPE_REAL32)
echo = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == "NAV_ACC_RAD")
if echo is None or abs(echo.param_value - 1.5) > 1e-6:
    fail(f"PARAM_SET not echoed: {echo}")
m.mav.param_request_read_send(1, 1, b"NAV_ACC_RAD", -1)
back = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == "NAV_ACC_RAD")
if back is None or abs(back.param_value - 1.5) > 1e-6:
    fail(f"read back {back}")
print("params", total, flush=True)

# Fly it: arm, MISSION_START, each waypoint reached once, then land.
if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
if command(m, ml.MAV_CMD_MISSION_START, 0, 0) != ml.MAV_RESULT_ACCEPTED:
    fail("MISSION_START refused")
reached = []
modes = set()
deadline = time.time() + 60
while time.time() < deadline:
    msg = m.recv_match(type=["MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT"], blocking=True, timeout=1)
    if msg is None:
        continue
    if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
        modes.add(m.flightmode)
    if msg.get_type() == "MISSION_ITEM_REACHED":
        reached.append(msg.seq)
    if msg.get_type() == "MISSION_CURRENT" and msg.mission_state == ml.MISSION_STATE_COMPLETE:
        break
else:
    fail(f"mission not complete in 60 s; reached {reached}")
if reached != list(range(len(items))):
    fail(f"MISSION_ITEM_REACHED sequence {reached}, expected each of 0..{len(items) - 1} once")
if "MISSION" not in modes:
    fail(f"never saw the MISSION mode by name; saw {modes}")
if command(m, ml.MAV_CMD_NAV_LAND) != ml.MAV_RESULT_ACCEPTED:
    fail("LAND refused")
wait_disarmed(m, 60)
print("reached", reached, "modes", sorted(modes), "landed and disarmed", flush=True)
print("OK")
