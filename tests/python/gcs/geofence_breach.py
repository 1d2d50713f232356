"""Mission feasibility at upload and a geofence breach in flight (tests/tests/gcs.rs).

usage: geofence_breach.py PORT

A 20 m square (take-off, four corners at 5 m, RTL) is uploaded with no fence and accepted.
Then GF_MAX_HOR_DIST 12 and GF_ACTION 3 (return) are set: the same square uploaded again is
refused at its first corner, named in the STATUSTEXT ("outside the geofence"), and the stored
mission stays the one accepted before (downloaded and compared). A first waypoint beyond
MIS_DIST_1WP is refused too. Flown, the stored square leaves the fence on its first leg: the
vehicle returns home and lands. Prints "OK" at the end.
"""
import math
import struct
import sys
import time

from pymavlink import mavutil

from common import command, connect, drain, fail, home_position, recv, upload_items, wait_armable, wait_disarmed

ml = mavutil.mavlink
port = int(sys.argv[1])
m = connect(port)
wait_armable(m)
home = home_position(m)
lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
REL = ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION = ml.MAV_MISSION_TYPE_MISSION


def geo(n, e):
    return (lat0 + n / 111_320.0, lon0 + e / (111_320.0 * math.cos(math.radians(lat0))))


def square(side):
    items = [(ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan), lat0, lon0, 5.0)]
    for n, e in [(side, 0), (side, side), (0, side), (0, 0)]:
        items.append((ml.MAV_CMD_NAV_WAYPOINT, (0, 2.0, 0, math.nan), *geo(n, e), 5.0))
    items.append((ml.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0, 0, 0, 0), 0.0, 0.0, 0.0))
    return items


def upload(items):
    """The MISSION_ACK type and the STATUSTEXTs said meanwhile."""
    return upload_items(m, [(REL, *i) for i in items], MISSION, "mission")


def download():
    drain(m)
    m.mav.mission_request_list_send(1, 1, MISSION)
    c = recv(m, "MISSION_COUNT", 3)
    if c is None:
        fail("no MISSION_COUNT")
    out = []
    for i in range(c.count):
        m.mav.mission_request_int_send(1, 1, i, MISSION)
        it = recv(m, "MISSION_ITEM_INT", 3, lambda x, i=i: x.seq == i)
        if it is None:
            fail(f"no MISSION_ITEM_INT {i}")
        out.append((it.command, it.x, it.y))
    m.mav.mission_ack_send(1, 1, ml.MAV_MISSION_ACCEPTED, MISSION)
    return out


def set_param(name, value, int32=False):
    drain(m)
    wire = struct.unpack("<f", struct.pack("<i", value))[0] if int32 else float(value)
    kind = ml.MAV_PARAM_TYPE_INT32 if int32 else ml.MAV_PARAM_TYPE_REAL32
    m.mav.param_set_send(1, 1, name.encode(), wire, kind)
    p = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == name)
    if p is None:
        fail(f"{name} not echoed")


r, said = upload(square(20.0))
if r != ml.MAV_MISSION_ACCEPTED:
    fail(f"the square without a fence was refused: {r} {said}")
stored = download()
print("accepted without a fence:", len(stored), "items", flush=True)

set_param("GF_MAX_HOR_DIST", 12.0)
set_param("GF_ACTION", 3, int32=True)
r, said = upload(square(20.0))
if r == ml.MAV_MISSION_ACCEPTED:
    fail("the square beyond GF_MAX_HOR_DIST 12 m was accepted")
why = [t for t in said if "geofence" in t]
if not why or "item 1" not in why[0] or "GF_MAX_HOR_DIST" not in why[0]:
    fail(f"the refusal (MISSION_ACK {r}) did not name item 1 and the fence: {said}")
print("refused:", why[0], flush=True)
if download() != stored:
    fail("the refused upload changed the stored mission")
print("the stored mission is the one accepted before", flush=True)

set_param("MIS_DIST_1WP", 5.0)
r, said = upload([(ml.MAV_CMD_NAV_WAYPOINT, (0, 2.0, 0, math.nan), *geo(6.0, 0.0), 5.0)])
far = [t for t in said if "MIS_DIST_1WP" in t]
if r == ml.MAV_MISSION_ACCEPTED or not far:
    fail(f"a first waypoint 6 m from home with MIS_DIST_1WP 5 m: {r} {said}")
print("refused:", far[0], flush=True)
set_param("MIS_DIST_1WP", 900.0)

if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
if command(m, ml.MAV_CMD_MISSION_START, 0, 0) != ml.MAV_RESULT_ACCEPTED:
    fail("MISSION_START refused")
breached = recv(m, "STATUSTEXT", 120, lambda t: "Geofence breached" in t.text)
if breached is None:
    fail("no geofence breach flying the stored square")
print("in flight:", breached.text, flush=True)
wait_disarmed(m, 180)
print("OK")
