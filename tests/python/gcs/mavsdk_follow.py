"""MAVSDK-Python classic (gRPC) FollowMe, as MAVSDK's follow_me example uses it: take off,
set_config (height, distance, behind), start, then stream a target walking north at 1 m/s
(simulated) with set_target_location; the vehicle follows it: within 2 m of the point the
distance behind it and at the height, nose to it. Then the target turns east, and the vehicle
swings round behind it on its new course (within 2.5 m of the point 5 m west of it). Then stop
(Hold) and land.

usage: mavsdk_follow.py UDP_PORT GRPC_PORT SPEED
"""
import asyncio
import math
import sys
import time

from mavsdk_grpc.follow_me import Config, FollowMeError, FollowMeResult, TargetLocation

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port, speed = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
K = 1.0 / 111_320.0
latest = {}


async def watch(drone):
    async def position():
        async for x in drone.telemetry.position():
            latest["position"] = x

    async def mode():
        async for x in drone.telemetry.flight_mode():
            latest["mode"] = str(x)

    for f in (position, mode):
        asyncio.ensure_future(f())


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    await watch(drone)
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    async for home in drone.telemetry.home():
        break
    await drone.action.arm()
    await drone.action.takeoff()
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 2.0:
            break
    await drone.follow_me.set_config(Config(8.0, 5.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 10.0, 180.0))
    target_n, target_e, east = 10.0, 0.0, False
    t_wall = time.time()
    cos_lat = math.cos(math.radians(home.latitude_deg))

    async def walk():
        nonlocal target_n, target_e, t_wall
        while True:
            now = time.time()
            step = (now - t_wall) * speed * 1.0  # 1 m/s of simulated time, north then east
            if east:
                target_e += step
            else:
                target_n += step
            t_wall = now
            try:
                await drone.follow_me.set_target_location(
                    TargetLocation(home.latitude_deg + target_n * K,
                                   home.longitude_deg + target_e * K / cos_lat,
                                   home.absolute_altitude_m, 0.0 if east else 1.0, 1.0 if east else 0.0, 0.0))
            except FollowMeError as e:
                # NOT_ACTIVE until MAVSDK has seen the mode in a HEARTBEAT: on a loaded
                # machine that can come after start() returns. A careful client sends again.
                if e._result.result != FollowMeResult.Result.NOT_ACTIVE:
                    raise
            await asyncio.sleep(0.2)

    # MAVSDK sends target locations only once Follow Me is active (else NOT_ACTIVE): start,
    # then wait until its telemetry shows the mode.
    await drone.follow_me.start()
    until = time.time() + 20
    while latest.get("mode") != "FOLLOW_ME":
        if time.time() > until:
            fail(f"Follow Me started, but the mode stays {latest.get('mode')}")
        await asyncio.sleep(0.05)
    walker = asyncio.ensure_future(walk())
    deadline = time.time() + 40
    while True:
        p = latest["position"]
        n = (p.latitude_deg - home.latitude_deg) / K
        e = (p.longitude_deg - home.longitude_deg) / K * math.cos(math.radians(home.latitude_deg))
        err = math.dist((n, e, p.relative_altitude_m), (target_n - 5.0, 0.0, 8.0))
        if err < 2.0 and latest.get("mode") == "FOLLOW_ME":
            break
        if walker.done():
            fail(f"the target stream stopped: {walker.exception()}")
        if time.time() > deadline:
            fail(f"not 5 m behind the target at 8 m: at ({n:.1f}, {e:.1f}, {p.relative_altitude_m:.1f}), "
                 f"target {target_n:.1f} m north, mode {latest.get('mode')}")
        await asyncio.sleep(0.05)
    print(f"following: {err:.2f} m from 5 m behind the target ({target_n:.1f} m north)", flush=True)
    # It keeps following for a while.
    end = time.time() + 2.0
    worst = 0.0
    while time.time() < end:
        p = latest["position"]
        n = (p.latitude_deg - home.latitude_deg) / K
        worst = max(worst, abs(n - (target_n - 5.0)))
        await asyncio.sleep(0.05)
    # Measured against where this script has put the target: MAVSDK forwards the latest
    # location at its own rate (about 1 Hz of wall time, 4 m of the walk at 4x), so part of
    # this is the client's latency, not the vehicle's.
    if worst > 4.0:
        fail(f"fell {worst:.2f} m behind the follow point")
    if walker.done():
        fail(f"the target stream stopped: {walker.exception()}")
    if target_n < 15.0:
        fail(f"the target only walked to {target_n:.1f} m north")
    print(f"kept following: worst {worst:.2f} m along the track (target at {target_n:.1f} m north)", flush=True)

    # The target turns east: the vehicle swings round behind it, 5 m west of it.
    east = True
    deadline = time.time() + 40
    while True:
        p = latest["position"]
        n = (p.latitude_deg - home.latitude_deg) / K
        e = (p.longitude_deg - home.longitude_deg) / K * cos_lat
        err = math.dist((n, e, p.relative_altitude_m), (target_n, target_e - 5.0, 8.0))
        if err < 2.5:
            break
        if walker.done():
            fail(f"the target stream stopped: {walker.exception()}")
        if time.time() > deadline:
            fail(f"not 5 m behind the turned target: at ({n:.1f}, {e:.1f}, {p.relative_altitude_m:.1f}), "
                 f"target ({target_n:.1f}, {target_e:.1f})")
        await asyncio.sleep(0.05)
    print(f"turned with the target: {err:.2f} m from 5 m west of it ({target_n:.1f} N, {target_e:.1f} E)",
          flush=True)
    walker.cancel()
    await drone.follow_me.stop()
    await drone.action.land()
    await mavsdk_disarmed(drone)
    print("landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 150)
