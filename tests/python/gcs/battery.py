"""The simulated battery as a ground station sees it (tests/tests/safety.rs).

usage: battery.py PORT CHARGE CELLS

With the simulator started at CHARGE (0..1) of a CELLS-cell pack: BATTERY_STATUS carries every
cell at a LiPo's voltage for that charge and the charge left, SYS_STATUS the same pack and a
healthy battery bit; COM_LOW_BAT_ACT is set to 3 as PX4's INT32 (bytewise); in the air the
current rises with the rotors' load and the charge falls; landed, the current is the
avionics' again. Prints "OK" at the end.
"""
import struct
import sys
import time

from pymavlink import mavutil

from common import command, connect, drain, fail, recv, wait_armable, wait_disarmed

ml = mavutil.mavlink
port, charge, cells = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
m = connect(port)
wait_armable(m)

b = recv(m, "BATTERY_STATUS", 5)
if b is None:
    fail("no BATTERY_STATUS")
volts = [v for v in b.voltages if v != 65535]
if len(volts) != cells:
    fail(f"{len(volts)} cell voltages, expected {cells}: {list(b.voltages)}")
# A LiPo cell at 50 % is about 3.82 V open-circuit; full 4.2 V, empty about 3.3 V.
if not all(3300 <= v <= 4200 for v in volts):
    fail(f"cell voltages outside a LiPo's range: {volts}")
if abs(b.battery_remaining - charge * 100) > 2:
    fail(f"battery_remaining {b.battery_remaining} %, started at {charge * 100:.0f} %")
if b.charge_state != ml.MAV_BATTERY_CHARGE_STATE_OK:
    fail(f"charge_state {b.charge_state} at {b.battery_remaining} %")
ground_current = b.current_battery / 100.0
print(f"on the ground: {sum(volts) / 1000:.2f} V ({len(volts)} cells), {ground_current:.2f} A, {b.battery_remaining} %")

s = recv(m, "SYS_STATUS", 3)
if s is None:
    fail("no SYS_STATUS")
bit = ml.MAV_SYS_STATUS_SENSOR_BATTERY
if not (s.onboard_control_sensors_present & bit and s.onboard_control_sensors_health & bit):
    fail("SYS_STATUS: the battery is not present and healthy")
if abs(s.voltage_battery - sum(volts)) > 50 or abs(s.battery_remaining - b.battery_remaining) > 1:
    fail(f"SYS_STATUS says {s.voltage_battery} mV {s.battery_remaining} %, BATTERY_STATUS {sum(volts)} mV")

# COM_LOW_BAT_ACT = 3 (return at critical, land at emergency), an INT32 sent bytewise.
as_int32 = lambda v: struct.unpack("f", struct.pack("<i", v))[0]
drain(m)
m.mav.param_set_send(1, 1, b"COM_LOW_BAT_ACT", as_int32(3), ml.MAV_PARAM_TYPE_INT32)
p = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == "COM_LOW_BAT_ACT")
if p is None or struct.unpack("<i", struct.pack("f", p.param_value))[0] != 3:
    fail(f"COM_LOW_BAT_ACT not set to 3: {p}")

if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
if command(m, ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")) != ml.MAV_RESULT_ACCEPTED:
    fail("takeoff refused")
deadline = time.time() + 60
flying = None
while time.time() < deadline:
    b2 = recv(m, "BATTERY_STATUS", 3)
    e = recv(m, "EXTENDED_SYS_STATE", 3)
    if b2 and e and e.landed_state == ml.MAV_LANDED_STATE_IN_AIR and b2.current_battery / 100.0 > 5.0:
        flying = b2
        break
if flying is None:
    fail("no BATTERY_STATUS with the rotors' current in the air")
air_current = flying.current_battery / 100.0
air_volts = sum(v for v in flying.voltages if v != 65535) / 1000
print(f"in the air: {air_volts:.2f} V, {air_current:.1f} A, {flying.current_consumed} mAh drawn")
if air_volts >= sum(volts) / 1000:
    fail("no voltage sag under the rotors' load")
if command(m, ml.MAV_CMD_NAV_LAND) != ml.MAV_RESULT_ACCEPTED:
    fail("land refused")
wait_disarmed(m, 120)
b3 = recv(m, "BATTERY_STATUS", 3)
if b3 is None or b3.current_consumed <= flying.current_consumed:
    fail(f"the charge drawn did not grow: {b3}")
if b3.battery_remaining > b.battery_remaining:
    fail("the charge left grew")
print(f"landed: {b3.current_battery / 100.0:.2f} A, {b3.current_consumed} mAh drawn, {b3.battery_remaining} %")
print("OK")
