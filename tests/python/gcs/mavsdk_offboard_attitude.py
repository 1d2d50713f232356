"""MAVSDK-Python classic (gRPC): the IMU and odometry streams at the rates asked for, then
Offboard attitude and body-rate control, as MAVSDK's
offboard_attitude example flies it: climb on thrust alone, roll 20 deg, pitch -15 deg facing
east, yaw at 30 deg/s on body rates; each checked against the vehicle's reported attitude and
rates (within 3 deg, 0.1 rad/s); then level, stop offboard (Hold), land and disarm.

usage: mavsdk_offboard_attitude.py UDP_PORT GRPC_PORT HOVER_THRUST
HOVER_THRUST: the vehicle's weight over its rotors' maximum thrust (0..1).
"""
import asyncio
import math
import sys
import time

from mavsdk_grpc.offboard import Attitude, AttitudeRate

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port, hover = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
latest = {}


async def watch(drone):
    async def euler():
        async for x in drone.telemetry.attitude_euler():
            latest["euler"] = x

    async def rates():
        async for x in drone.telemetry.attitude_angular_velocity_body():
            latest["rates"] = x

    async def position():
        async for x in drone.telemetry.position():
            latest["position"] = x

    async def mode():
        async for x in drone.telemetry.flight_mode():
            latest["mode"] = str(x)

    for f in (euler, rates, position, mode):
        asyncio.ensure_future(f())


def angle_err(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


async def until(what, timeout, cond):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if "euler" in latest and "rates" in latest and "position" in latest and cond():
            return
        await asyncio.sleep(0.02)
    fail(f"{what} not within {timeout} s (euler {latest.get('euler')}, rates {latest.get('rates')})")


async def holds(what, seconds, err, limit):
    end = time.time() + seconds
    worst = 0.0
    while time.time() < end:
        e = err()
        worst = max(worst, e)
        if e > limit:
            fail(f"{what}: {e:.3f} > {limit} (euler {latest.get('euler')}, rates {latest.get('rates')})")
        await asyncio.sleep(0.02)
    print(f"{what}: worst {worst:.3f} (limit {limit})", flush=True)


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    await watch(drone)
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    print(f"healthy; hover thrust {hover:.3f}", flush=True)

    # The IMU and odometry streams MAVSDK's telemetry plugin asks for, at its rates.
    await drone.telemetry.set_rate_imu(200.0)
    async for imu in drone.telemetry.imu():
        break
    if abs(imu.acceleration_frd.down_m_s2 + 9.81) > 0.5 or imu.magnetic_field_frd.down_gauss == 0:
        fail(f"IMU at rest: {imu}")
    await drone.telemetry.set_rate_odometry(50.0)
    async for odo in drone.telemetry.odometry():
        break
    # (MAVSDK's Odometry.MavFrame knows no MAV_FRAME_LOCAL_NED, PX4's frame too: it reads UNDEF.)
    if abs(odo.position_body.z_m) > 0.5 or abs(odo.q.w) < 0.99:
        fail(f"odometry on the ground: {odo}")
    print("IMU and odometry streams", flush=True)

    await drone.action.arm()
    await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, min(1.0, hover * 1.25)))
    await until("climb on thrust to 4 m", 40, lambda: latest["position"].relative_altitude_m > 4.0)
    print("climbed on thrust alone", flush=True)

    e = lambda: latest["euler"]
    await drone.offboard.set_attitude(Attitude(20.0, 0.0, 0.0, hover / math.cos(math.radians(20))))
    await asyncio.sleep(0.5)
    await holds("roll 20 deg, error deg", 0.5, lambda: max(angle_err(e().roll_deg, 20), angle_err(e().pitch_deg, 0)), 3.0)

    await drone.offboard.set_attitude(Attitude(0.0, -15.0, 90.0, hover / math.cos(math.radians(15))))
    await asyncio.sleep(1.0)
    await holds("pitch -15 deg facing east, error deg", 0.5,
                lambda: max(angle_err(e().pitch_deg, -15), angle_err(e().yaw_deg, 90), angle_err(e().roll_deg, 0)), 3.0)

    await drone.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, hover))
    await asyncio.sleep(0.5)
    w = math.radians(30)
    await holds("yaw rate 30 deg/s, error rad/s", 0.5, lambda: abs(latest["rates"].yaw_rad_s - w), 0.1)

    await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
    await asyncio.sleep(0.5)
    await drone.offboard.stop()
    await until("Hold after offboard stop", 10, lambda: latest.get("mode") == "HOLD")
    await drone.action.land()
    await mavsdk_disarmed(drone)
    print("landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 200)
