"""MAVLink 2 signing as a pymavlink user sets it up (MAVProxy's `signing setup PASSPHRASE` sends
the same SETUP_SIGNING, with the key SHA-256 of the passphrase), and what it then keeps out.

Station A sets MAV_SIGN_CFG 1 (PX4's order), sends SETUP_SIGNING from this machine while the
vehicle is disarmed, and signs from then on. Station B (another link) sends unsigned, then
signed with a wrong key: neither can read a parameter, arm or upload a mission. A, signed,
uploads a mission, arms, flies it and sees it land; everything the vehicle sends A is signed.

usage: signing.py PORT_A PORT_B
"""
import hashlib
import math
import struct
import sys
import time

from pymavlink import mavutil

from common import command, connect, drain, fail, recv, wait_armable, wait_disarmed

ml = mavutil.mavlink
pa, pb = int(sys.argv[1]), int(sys.argv[2])
a = connect(pa)
b = connect(pb)
key = hashlib.sha256(b"sitl signing test passphrase").digest()
print("key", key.hex(), flush=True)

# MAV_SIGN_CFG 1 (an INT32 parameter: its bytes in the float field, as PX4 has it), then the key.
one = struct.unpack("<f", struct.pack("<i", 1))[0]
a.mav.param_set_send(1, 1, b"MAV_SIGN_CFG", one, ml.MAV_PARAM_TYPE_INT32)
v = recv(a, "PARAM_VALUE", 5, lambda p: p.param_id == "MAV_SIGN_CFG")
if v is None or struct.unpack("<i", struct.pack("<f", v.param_value))[0] != 1:
    fail(f"MAV_SIGN_CFG not set: {v}")
initial = int((time.time() - 1420070400) * 1e5)
a.mav.setup_signing_send(1, 1, key, initial)
a.setup_signing(key, sign_outgoing=True)
text = recv(a, "STATUSTEXT", 10, lambda t: "Signing key set" in t.text)
if text is None:
    fail("no 'Signing key set' STATUSTEXT")
print("key set:", text.text, flush=True)
hb = recv(a, "HEARTBEAT", 10, lambda h: h.get_srcSystem() == 1)
if hb is None or not hb.get_signed():
    fail(f"the vehicle's HEARTBEAT is not signed: {hb}")
print("vehicle signs", flush=True)


def refused(m, who):
    """Parameters, arming and a mission upload get no answer at all."""
    m.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    if recv(m, "PARAM_VALUE", 2, lambda p: p.param_id == "MPC_XY_CRUISE") is not None:
        fail(f"{who}: a parameter was read")
    m.mav.command_long_send(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", 2, lambda x: x.command == ml.MAV_CMD_COMPONENT_ARM_DISARM)
    if ack is not None:
        fail(f"{who}: the arm command was answered: {ack}")
    m.mav.mission_count_send(1, 1, 2)
    if recv(m, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 2) is not None:
        fail(f"{who}: a mission upload was answered")
    hb = recv(m, "HEARTBEAT", 3, lambda h: h.get_srcSystem() == 1)
    if hb is None or hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED:
        fail(f"{who}: the vehicle is armed or silent: {hb}")
    print(f"{who}: refused", flush=True)


refused(b, "unsigned station")
b.setup_signing(hashlib.sha256(b"wrong passphrase").digest(), sign_outgoing=True,
                allow_unsigned_callback=lambda mav, msg_id: True)
refused(b, "station with a wrong key")

# A, signed, flies a mission: a triangle at 6 m, legs not from home. A was not read while B
# was tried: empty its socket first (an answer arriving into a full buffer is dropped).
drain(a)
wait_armable(a)
# HOME_POSITION on request (a loaded machine may take a while after the idle wait above).
a.mav.command_long_send(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0, ml.MAVLINK_MSG_ID_HOME_POSITION,
                        0, 0, 0, 0, 0, 0)
home = recv(a, "HOME_POSITION", 10)
if home is None:
    fail("no HOME_POSITION for the signed station")
lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
pts = [(6, 4), (12, 10), (4, 12)]
# Item fields, sent with the connection's own (MAVLink 2, signing) encoder: the module-level
# message classes would pack MAVLink 1, which cannot be signed.
items = []
for i, (n, e) in enumerate(pts):
    lat = lat0 + n / 111_320.0
    lon = lon0 + e / (111_320.0 * math.cos(math.radians(lat0)))
    items.append((i, ml.MAV_CMD_NAV_WAYPOINT, 1.0, int(lat * 1e7), int(lon * 1e7), 6.0))
last = items[-1]
items.append((len(items), ml.MAV_CMD_NAV_LAND, 0.0, last[3], last[4], 0.0))
a.mav.mission_count_send(1, 1, len(items), ml.MAV_MISSION_TYPE_MISSION)
deadline = time.time() + 10
while True:
    if time.time() > deadline:
        fail("signed upload did not finish in 10 s")
    msg = recv(a, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 1)
    if msg is None:
        continue
    if msg.get_type() == "MISSION_ACK":
        if msg.type != ml.MAV_MISSION_ACCEPTED:
            fail(f"signed upload rejected: {msg}")
        break
    seq, cmd, accept, x, y, z = items[msg.seq]
    a.mav.mission_item_int_send(1, 1, seq, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
                                0, accept, 0, float("nan"), x, y, z, ml.MAV_MISSION_TYPE_MISSION)
print("signed upload accepted", flush=True)
if command(a, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=10) != ml.MAV_RESULT_ACCEPTED:
    fail("signed arm refused")
# Armed, the key cannot be changed, not even by the signed station.
a.mav.setup_signing_send(1, 1, hashlib.sha256(b"another").digest(), int((time.time() - 1420070400) * 1e5))
t = recv(a, "STATUSTEXT", 5, lambda t: "Signing setup refused" in t.text)
if t is None or "armed" not in t.text:
    fail(f"SETUP_SIGNING while armed not refused: {t}")
print("setup refused while armed", flush=True)
if command(a, ml.MAV_CMD_MISSION_START, 0, 0, timeout=10) != ml.MAV_RESULT_ACCEPTED:
    fail("signed mission start refused")
reached = set()
deadline = time.time() + 120
while time.time() < deadline and len(reached) < len(items):
    r = recv(a, "MISSION_ITEM_REACHED", 2)
    if r is not None:
        reached.add(r.seq)
if len(reached) < len(items):
    fail(f"reached only {sorted(reached)}")
wait_disarmed(a, 30)
stats = a.mav.signing
if stats.badsig_count:
    fail(f"{stats.badsig_count} frames from the vehicle had a bad signature")
print(f"mission flown signed: reached {sorted(reached)}, {stats.goodsig_count} signed frames "
      f"from the vehicle, none bad", flush=True)
print("OK", flush=True)
