"""`--gcs-allow 255`: a station of system 255 is served, one of system 200 is ignored entirely
(no parameter, no arm, no mission upload), though it hears the vehicle.

usage: gcs_allow.py PORT_ALLOWED PORT_OTHER
"""
import sys

from pymavlink import mavutil

from common import command, connect, drain, fail, recv, wait_armable

ml = mavutil.mavlink
pa, pc = int(sys.argv[1]), int(sys.argv[2])
a = connect(pa)
c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{pc}", source_system=200, source_component=190)
if c.wait_heartbeat(timeout=15) is None:
    fail("system 200 hears no HEARTBEAT")

c.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
if recv(c, "PARAM_VALUE", 2, lambda p: p.param_id == "MPC_XY_CRUISE") is not None:
    fail("system 200 read a parameter")
c.mav.command_long_send(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
if recv(c, "COMMAND_ACK", 2, lambda x: x.command == ml.MAV_CMD_COMPONENT_ARM_DISARM) is not None:
    fail("system 200's arm command was answered")
c.mav.mission_count_send(1, 1, 1)
if recv(c, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 2) is not None:
    fail("system 200's mission upload was answered")
print("system 200 ignored", flush=True)

# A was not read while C was tried: empty its socket first, then ask (twice if need be: UDP).
drain(a)
for attempt in range(3):
    a.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    if recv(a, "PARAM_VALUE", 3, lambda p: p.param_id == "MPC_XY_CRUISE") is not None:
        break
else:
    fail("system 255 could not read a parameter")
wait_armable(a)
if command(a, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=10) != ml.MAV_RESULT_ACCEPTED:
    fail("system 255 could not arm")
if command(a, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, timeout=10) != ml.MAV_RESULT_ACCEPTED:
    fail("system 255 could not disarm")
print("system 255 served", flush=True)
print("OK", flush=True)
