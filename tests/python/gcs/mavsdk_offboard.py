"""MAVSDK-Python classic (gRPC) Offboard plugin, as MAVSDK's own offboard examples use it:
take off in OFFBOARD from the ground on a position setpoint, then position with yaw, velocity NED,
velocity in the body frame with a yaw rate, position and velocity together, and a global position
above home; each checked against what the vehicle reports (position within 0.3 m, velocity within
0.2 m/s, each 2 s after it was reached or set,
heading within 5 deg). Then stop offboard (Hold), land and disarm.

usage: mavsdk_offboard.py UDP_PORT GRPC_PORT
"""
import asyncio
import math
import sys
import time

from mavsdk_grpc.offboard import (OffboardError, PositionGlobalYaw, PositionNedYaw,
                                  VelocityBodyYawspeed, VelocityNedYaw)

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port = int(sys.argv[1]), int(sys.argv[2])
latest = {}


async def watch(drone):
    async def pv():
        async for x in drone.telemetry.position_velocity_ned():
            latest["pv"] = x

    async def heading():
        async for x in drone.telemetry.heading():
            latest["heading"] = x.heading_deg

    async def mode():
        async for x in drone.telemetry.flight_mode():
            latest["mode"] = str(x)

    async def position():
        async for x in drone.telemetry.position():
            latest["position"] = x

    for f in (pv, heading, mode, position):
        asyncio.ensure_future(f())


def pos_err(n, e, d):
    p = latest["pv"].position
    return math.dist((p.north_m, p.east_m, p.down_m), (n, e, d))


def vel_err(n, e, d):
    v = latest["pv"].velocity
    return math.dist((v.north_m_s, v.east_m_s, v.down_m_s), (n, e, d))


def heading_err(deg):
    return abs((latest["heading"] - deg + 180.0) % 360.0 - 180.0)


async def until(what, timeout, cond):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if "pv" in latest and "heading" in latest and cond():
            return
        await asyncio.sleep(0.05)
    fail(f"{what} not within {timeout} s (last {latest.get('pv')}, heading {latest.get('heading')})")


async def holds(what, seconds, cond):
    """`cond` holds at every sample for `seconds` (wall)."""
    end = time.time() + seconds
    worst = None
    while time.time() < end:
        ok, value = cond()
        worst = value if worst is None else max(worst, value)
        if not ok:
            fail(f"{what}: {value:.3f} (last {latest.get('pv')})")
        await asyncio.sleep(0.05)
    print(f"{what}: worst {worst:.3f}", flush=True)


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    await watch(drone)
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    print("healthy", flush=True)
    async for home in drone.telemetry.home():
        break
    # COM_OF_LOSS_T counts simulated time: at --speed 4 its 1 s is 0.25 s of wall time, which
    # a client on a loaded machine (CI, two cores) can miss between two of MAVSDK's 20 Hz
    # setpoints; this script checks the setpoints are flown, not the loss timing (the
    # pymavlink companion test does that), so the loss waits 4 s (1 s of wall time).
    await drone.param.set_param_float("COM_OF_LOSS_T", 4.0)

    # Starting without a setpoint is refused, as PX4 refuses it.
    try:
        await drone.offboard.start()
        fail("offboard started without a setpoint")
    except OffboardError as e:
        print("start without setpoints refused:", e._result.result, flush=True)

    await drone.action.arm()
    await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    print("offboard started", flush=True)

    await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
    await until("climb to 5 m", 40, lambda: pos_err(0, 0, -5) < 0.3)
    await asyncio.sleep(2.0)
    await holds("hover at 5 m, position error m", 2.0, lambda: (pos_err(0, 0, -5) < 0.3, pos_err(0, 0, -5)))

    await drone.offboard.set_position_ned(PositionNedYaw(5.0, 3.0, -5.0, 90.0))
    await until("position 5 N 3 E, yaw 90", 40, lambda: pos_err(5, 3, -5) < 0.3 and heading_err(90) < 5)
    await asyncio.sleep(2.0)
    await holds("position 5 N 3 E, error m", 2.0, lambda: (pos_err(5, 3, -5) < 0.3, pos_err(5, 3, -5)))

    await drone.offboard.set_velocity_ned(VelocityNedYaw(-1.0, 0.0, 0.0, 90.0))
    await asyncio.sleep(2.0)
    await holds("velocity 1 m/s south, error m/s", 2.0, lambda: (vel_err(-1, 0, 0) < 0.2, vel_err(-1, 0, 0)))

    # Heading 90 (east): body right is south; a yaw rate of 20 deg/s turns it.
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.5, -0.5, 0.0))
    await asyncio.sleep(2.0)
    await holds("body velocity 0.5 m/s right and up, error m/s", 2.0,
                lambda: (vel_err(-0.5, 0, -0.5) < 0.2, vel_err(-0.5, 0, -0.5)))
    h0 = latest["heading"]
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 20.0))
    await until("turned 45 deg at 20 deg/s", 60, lambda: heading_err(h0 + 45) < 5)
    print("yaw rate turns the vehicle", flush=True)

    await drone.offboard.set_position_velocity_ned(PositionNedYaw(2.0, -2.0, -6.0, 0.0),
                                                   VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await until("position and velocity", 40, lambda: pos_err(2, -2, -6) < 0.3 and heading_err(0) < 5)

    k = 1.0 / 111_320.0
    lat = home.latitude_deg + 4.0 * k
    lon = home.longitude_deg
    await drone.offboard.set_position_global(
        PositionGlobalYaw(lat, lon, 4.0, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME))
    await until("global position 4 m north of home, 4 m up", 40,
                lambda: abs(latest["position"].latitude_deg - lat) < 0.3 * k
                and abs(latest["position"].relative_altitude_m - 4.0) < 0.3)
    print("global setpoint reached", flush=True)

    await drone.offboard.stop()
    await until("Hold after offboard stop", 10, lambda: latest.get("mode") == "HOLD")
    await drone.action.land()
    await mavsdk_disarmed(drone)
    print("landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 200)
