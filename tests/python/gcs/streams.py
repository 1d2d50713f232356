"""The streams a ground station asks for beyond the defaults (tests/tests/gcs.rs): VIBRATION,
ACTUATOR_OUTPUT_STATUS and WIND_COV by SET_MESSAGE_INTERVAL, read through a hover in wind.

usage: streams.py PORT WIND_NORTH WIND_EAST

Asks for the three at 10 Hz, arms, takes off to MIS_TAKEOFF_ALT and hovers: the motors are active and
near the hover command, the vibration is the accelerometer's noise with nothing clipped, and
the estimator's wind comes within 1.5 m/s of the simulated one (WIND_NORTH, WIND_EAST: where
the air moves to, m/s). Lands; prints "OK".
"""
import math
import os
import sys
import time

# MAVLink 2's dialect (ACTUATOR_OUTPUT_STATUS is id 375), before pymavlink is imported.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from common import command, connect, fail, recv, wait_armable, wait_disarmed  # noqa: E402

ml = mavutil.mavlink
port, wind_n, wind_e = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
m = connect(port)
wait_armable(m)
for msg_id in (ml.MAVLINK_MSG_ID_VIBRATION, ml.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, ml.MAVLINK_MSG_ID_WIND_COV):
    if command(m, ml.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000) != ml.MAV_RESULT_ACCEPTED:
        fail(f"SET_MESSAGE_INTERVAL {msg_id} refused")
if recv(m, "VIBRATION", 3) is None or recv(m, "WIND_COV", 3) is None:
    fail("no VIBRATION or WIND_COV on the ground")
out = recv(m, "ACTUATOR_OUTPUT_STATUS", 3)
if out is None or out.active != 0:
    fail(f"disarmed, no output is active: {out}")
if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
if command(m, ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) != ml.MAV_RESULT_ACCEPTED:
    fail("take-off refused")
# Hover: the last 10 s of 25 s of simulated time (HEARTBEAT-paced reads at any --speed).
t0, seen = None, {"VIBRATION": [], "ACTUATOR_OUTPUT_STATUS": [], "WIND_COV": []}
deadline = time.time() + 60
while time.time() < deadline:
    msg = m.recv_match(type=list(seen) + ["SYSTEM_TIME"], blocking=True, timeout=1)
    if msg is None:
        continue
    if msg.get_type() == "SYSTEM_TIME":
        t0 = t0 if t0 is not None else msg.time_boot_ms
        if msg.time_boot_ms - t0 > 25_000:
            break
        continue
    if t0 is not None and getattr(msg, "time_usec", 0) / 1000 - t0 > 15_000:
        seen[msg.get_type()].append(msg)
for k, v in seen.items():
    if len(v) < 20:
        fail(f"{len(v)} {k} in 10 s of hover at 10 Hz")
for o in seen["ACTUATOR_OUTPUT_STATUS"]:
    if o.active != 0b1111 or not all(0.2 < a < 0.95 for a in o.actuator[:4]) or any(o.actuator[4:]):
        fail(f"armed, hovering: four active outputs near hover: {o.active:#x} {list(o.actuator[:5])}")
v = seen["VIBRATION"][-1]
if not (0.0 < max(v.vibration_x, v.vibration_y, v.vibration_z) < 2.0) or v.clipping_0:
    fail(f"vibration of a rigid frame: {v}")
w = seen["WIND_COV"][-1]
err = math.hypot(w.wind_x - wind_n, w.wind_y - wind_e)
if err > 1.5 or not (0.0 < w.horiz_accuracy < 2.0):
    fail(f"wind estimate ({w.wind_x:.2f}, {w.wind_y:.2f}) +- {w.horiz_accuracy:.2f} vs ({wind_n}, {wind_e}): {err:.2f} m/s off")
print(f"hover: motors {[round(a, 2) for a in seen['ACTUATOR_OUTPUT_STATUS'][-1].actuator[:4]]}, "
      f"vibration ({v.vibration_x:.3f}, {v.vibration_y:.3f}, {v.vibration_z:.3f}) m/s^2, "
      f"wind ({w.wind_x:.2f}, {w.wind_y:.2f}) +- {w.horiz_accuracy:.2f} m/s ({err:.2f} off)", flush=True)
command(m, ml.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
wait_disarmed(m, 60)
print("OK", flush=True)
