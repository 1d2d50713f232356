"""pymavlink as a companion computer: ESTIMATOR_STATUS on request, then stream SET_POSITION_TARGET_LOCAL_NED at 20 Hz, switch to
OFFBOARD (DO_SET_MODE main mode 6), arm, take off on the stream, fly an acceleration setpoint,
send one setpoint in a frame the message does not take (a STATUSTEXT names it), then stop the
stream: the vehicle must say the stream is lost and hold where it is (COM_OBL_RC_ACT 0 without
sticks). Then, with centred sticks streaming (MANUAL_CONTROL), OFFBOARD again and the setpoints
stopped a second time: COM_OBL_RC_ACT 0 hands the vehicle to the sticks in POSCTL, which holds
it. Then land with NAV_LAND and disarm.

usage: pymavlink_offboard.py UDP_PORT
"""
import math
import sys
import threading
import time

from pymavlink import mavutil

from common import command, connect, drain, fail, recv, statustext, wait_armable, wait_disarmed

ml = mavutil.mavlink
port = int(sys.argv[1])
m = connect(port)
wait_armable(m)
print("armable", flush=True)

# The estimator's status, as QGC's EKF indicator and PX4 tools read it.
if command(m, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_ESTIMATOR_STATUS) != ml.MAV_RESULT_ACCEPTED:
    fail("REQUEST_MESSAGE ESTIMATOR_STATUS refused")
est = recv(m, "ESTIMATOR_STATUS", 3)
want = ml.ESTIMATOR_ATTITUDE | ml.ESTIMATOR_POS_HORIZ_ABS | ml.ESTIMATOR_POS_VERT_ABS
if est is None or est.flags & want != want or not 0 <= est.pos_horiz_ratio < 1 or est.pos_horiz_accuracy <= 0:
    fail(f"ESTIMATOR_STATUS on the ground: {est}")
print("estimator status:", est.flags, round(est.pos_horiz_ratio, 3), round(est.pos_horiz_accuracy, 3), flush=True)

POSITION_ONLY = 0b0000_1101_1111_1000  # x, y, z and yaw
ACCEL_ONLY = 0b0000_1100_0011_1111  # afx, afy, afz and yaw
target = {"mask": POSITION_ONLY, "p": (0.0, 0.0, 0.0), "a": (0.0, 0.0, 0.0), "frame": ml.MAV_FRAME_LOCAL_NED}
streaming = threading.Event()
streaming.set()
lock = threading.Lock()


sticks = threading.Event()


def stream():
    while True:
        if streaming.is_set():
            with lock:
                t = dict(target)
            m.mav.set_position_target_local_ned_send(
                0, 1, 1, t["frame"], t["mask"], *t["p"], 0, 0, 0, *t["a"], 0.0, 0.0)
        if sticks.is_set():
            m.mav.manual_control_send(1, 0, 0, 500, 0, 0)  # centred: x, y, z (throttle), r
        time.sleep(0.05)


# COM_OF_LOSS_T counts simulated time: at --speed 4 its 1 s is 0.25 s of wall time, which a
# loaded machine's scheduler can hold this 20 Hz thread for (the vehicle then holds, and the
# acceleration setpoint below is never flown). 4 s of simulated time is 1 s of wall time.
drain(m)
m.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 4.0, ml.MAV_PARAM_TYPE_REAL32)
if recv(m, "PARAM_VALUE", 3, lambda v: v.param_id == "COM_OF_LOSS_T" and abs(v.param_value - 4.0) < 1e-6) is None:
    fail("COM_OF_LOSS_T not set")
threading.Thread(target=stream, daemon=True).start()
time.sleep(0.3)


def local(timeout=2):
    p = recv(m, "LOCAL_POSITION_NED", timeout)
    if p is None:
        fail("no LOCAL_POSITION_NED")
    return p


def until_at(n, e, d, tol, timeout):
    deadline = time.time() + timeout
    while time.time() < deadline:
        p = local()
        if math.dist((p.x, p.y, p.z), (n, e, d)) < tol:
            return p
    fail(f"not within {tol} m of {(n, e, d)} in {timeout} s: {p}")


def holds(here, what, for_s=2.0, tol=0.5):
    """The vehicle stays within `tol` m of `here` for `for_s` seconds."""
    end = time.time() + for_s
    while time.time() < end:
        p = local()
        if math.dist((p.x, p.y, p.z), (here.x, here.y, here.z)) > tol:
            fail(f"{what} drifted from {here} to {p}")


r = command(m, ml.MAV_CMD_DO_SET_MODE, ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
if r != ml.MAV_RESULT_ACCEPTED:
    fail(f"DO_SET_MODE OFFBOARD: result {r}")
hb = recv(m, "HEARTBEAT", 3, lambda h: h.get_srcSystem() == 1 and (h.custom_mode >> 16) & 0xFF == 6)
if hb is None:
    fail("HEARTBEAT does not show OFFBOARD (main mode 6)")
if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
with lock:
    target["p"] = (0.0, 0.0, -4.0)
until_at(0, 0, -4, 0.3, 60)
print("took off in OFFBOARD to 4 m", flush=True)

# Acceleration alone: 0.5 m/s^2 north for a while, then the opposite to stop.
with lock:
    target.update(mask=ACCEL_ONLY, a=(0.5, 0.0, 0.0))
deadline = time.time() + 30
while True:
    v = recv(m, "LOCAL_POSITION_NED", 2)
    if v is not None and v.vx > 1.0:
        break
    if time.time() > deadline:
        fail(f"acceleration setpoint: no speed north within 30 s ({v})")
print("acceleration setpoint speeds the vehicle up north", flush=True)
p = local()
with lock:
    target.update(mask=POSITION_ONLY, p=(p.x + 2.0, 0.0, -4.0), a=(0.0, 0.0, 0.0))
until_at(p.x + 2.0, 0, -4, 0.3, 60)

# A frame SET_POSITION_TARGET_LOCAL_NED does not take: refused with the frame named.
m.mav.set_position_target_local_ned_send(0, 1, 1, ml.MAV_FRAME_GLOBAL_INT, POSITION_ONLY, 0, 0, -9, 0, 0, 0, 0, 0, 0, 0, 0)
t = recv(m, "STATUSTEXT", 5, lambda s: s.text.startswith("Offboard: frame"))
if t is None or "MAV_FRAME_GLOBAL_INT refused" not in t.text:
    fail(f"no STATUSTEXT naming the refused frame: {t}")
print("refused:", t.text, flush=True)

# The stream stops: lost after COM_OF_LOSS_T, then Hold where it is.
here = local()
streaming.clear()
t = recv(m, "STATUSTEXT", 10, lambda s: "Offboard setpoints lost" in s.text)
if t is None:
    fail("no STATUSTEXT for the lost stream")
print("lost:", t.text, flush=True)
hb = recv(m, "HEARTBEAT", 3, lambda h: h.get_srcSystem() == 1 and h.custom_mode == 0x03040000)
if hb is None:
    fail("not in Hold after the stream was lost")
holds(here, "Hold")
print("holds where the stream was lost", flush=True)

# Sticks streaming, OFFBOARD again, the setpoints stopped again: handed to the sticks (POSCTL).
with lock:
    target.update(p=(here.x, here.y, here.z))
sticks.set()
streaming.set()
time.sleep(0.5)
r = command(m, ml.MAV_CMD_DO_SET_MODE, ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
if r != ml.MAV_RESULT_ACCEPTED:
    fail(f"DO_SET_MODE OFFBOARD again: result {r}")
if recv(m, "HEARTBEAT", 3, lambda h: h.get_srcSystem() == 1 and (h.custom_mode >> 16) & 0xFF == 6) is None:
    fail("HEARTBEAT does not show OFFBOARD again")
streaming.clear()
t = statustext(m, 10, lambda text: "Offboard setpoints lost" in text)
if t is None or "Position mode on the sticks" not in t:
    fail(f"no STATUSTEXT for the stream lost with sticks there: {t}")
print("lost with sticks:", t, flush=True)
hb = recv(m, "HEARTBEAT", 3, lambda h: h.get_srcSystem() == 1 and h.custom_mode == 0x00030000)
if hb is None:
    fail("not in POSCTL after the stream was lost with sticks streaming")
holds(local(), "POSCTL on centred sticks")
print("POSCTL on centred sticks holds", flush=True)

if command(m, ml.MAV_CMD_NAV_LAND) != ml.MAV_RESULT_ACCEPTED:
    fail("NAV_LAND refused")
wait_disarmed(m, 90)
print("landed and disarmed")
print("OK")
