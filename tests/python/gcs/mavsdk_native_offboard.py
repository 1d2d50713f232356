"""MAVSDK-Python 4.x native binding (`import mavsdk`): Offboard and ManualControl through the
same API calls as the gRPC examples: position setpoints from the ground (take-off in OFFBOARD),
a velocity setpoint, then POSCTL on centred sticks, then land.

usage: mavsdk_native_offboard.py UDP_PORT
"""
import math
import sys
import threading
import time

from common import fail, native_autopilot, until
from mavsdk.plugins.action import Action
from mavsdk.plugins.manual_control import ManualControl
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry

port = int(sys.argv[1])




mavsdk, system = native_autopilot(port)
action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
manual = ManualControl(system)
until("health ok", 60, lambda: (lambda h: h.is_global_position_ok and h.is_armable)(telemetry.health()))
# COM_RC_LOSS_T counts simulated time: 2 s (500 ms of wall time at 4x) for a Python thread's sticks.
Param(system).set_param_float("COM_RC_LOSS_T", 2.0)


def pos():
    p = telemetry.position_velocity_ned().position
    return (p.north_m, p.east_m, p.down_m)


def vel():
    v = telemetry.position_velocity_ned().velocity
    return (v.north_m_s, v.east_m_s, v.down_m_s)


action.arm()
offboard.set_position_ned(PositionNedYaw(north_m=0.0, east_m=0.0, down_m=0.0, yaw_deg=0.0))
offboard.start()
offboard.set_position_ned(PositionNedYaw(north_m=2.0, east_m=-1.0, down_m=-4.0, yaw_deg=0.0))
until("offboard take-off to (2, -1, -4)", 40, lambda: math.dist(pos(), (2, -1, -4)) < 0.3)
print("offboard position reached", pos(), flush=True)
offboard.set_velocity_ned(VelocityNedYaw(north_m_s=0.0, east_m_s=1.0, down_m_s=0.0, yaw_deg=0.0))
time.sleep(1.0)
until("velocity 1 m/s east", 20, lambda: math.dist(vel(), (0, 1, 0)) < 0.2)
print("offboard velocity", vel(), flush=True)
offboard.set_velocity_ned(VelocityNedYaw(north_m_s=0.0, east_m_s=0.0, down_m_s=0.0, yaw_deg=0.0))
until("stopped", 20, lambda: math.hypot(*vel()) < 0.2)

# Sticks at 20 Hz from a thread, as a joystick would send them, then position control.
sticks_on = threading.Event()
sticks_on.set()


def sticks():
    while sticks_on.is_set():
        manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
        time.sleep(0.05)


threading.Thread(target=sticks, daemon=True).start()
time.sleep(0.3)
manual.start_position_control()
until("POSCTL", 5, lambda: telemetry.flight_mode() == FlightMode.POSCTL)
here = pos()
time.sleep(1.5)
if math.dist(pos(), here) > 0.5:
    fail(f"centred sticks drifted from {here} to {pos()}")
print("position control holds", flush=True)
action.land()
until("landed and disarmed", 60, lambda: not telemetry.armed(), period=0.1)
sticks_on.clear()
print("landed and disarmed", flush=True)
mavsdk.destroy()
print("OK")
