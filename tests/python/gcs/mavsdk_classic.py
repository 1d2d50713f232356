"""MAVSDK-Python, classic gRPC API (mavsdk-grpc with its bundled mavsdk_server): health,
takeoff and land, a parameter, a 5-waypoint mission with RTL after it, progress to the end,
download and compare, a geofence.

usage: mavsdk_classic.py UDP_PORT GRPC_PORT
"""
import math
import sys
import time

from mavsdk_grpc.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk_grpc.mission import MissionPlan

from common import fail, mavsdk_connected, mavsdk_disarmed, mavsdk_waypoint, run_mavsdk

port, grpc_port = int(sys.argv[1]), int(sys.argv[2])


def item(lat, lon):
    return mavsdk_waypoint(lat, lon, 5.0)


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    print("healthy", flush=True)

    await drone.param.set_param_float("MIS_TAKEOFF_ALT", 3.0)
    if abs(await drone.param.get_param_float("MIS_TAKEOFF_ALT") - 3.0) > 1e-6:
        fail("parameter did not read back")
    # An integer parameter through the int API (PX4's INT32, bytewise), as MAVSDK's examples
    # set SYS_FAILURE_EN or NAV_DLL_ACT.
    await drone.param.set_param_int("NAV_DLL_ACT", 2)
    if await drone.param.get_param_int("NAV_DLL_ACT") != 2:
        fail("integer parameter did not read back")
    await drone.param.set_param_int("NAV_DLL_ACT", 0)
    print("float and int parameters set and read back", flush=True)

    await drone.action.arm()
    await drone.action.takeoff()
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 2.7:
            break
    await drone.action.land()
    await mavsdk_disarmed(drone)
    print("takeoff and land done", flush=True)

    async for home in drone.telemetry.home():
        break
    k = 1.0 / 111_320.0
    kl = k / math.cos(math.radians(home.latitude_deg))
    offsets = [(10, 0), (10, 10), (0, 10), (-5, 5), (0, 0)]
    items = [item(home.latitude_deg + n * k, home.longitude_deg + e * kl) for n, e in offsets]
    await drone.mission.set_return_to_launch_after_mission(True)
    await drone.mission.upload_mission(MissionPlan(items))
    # Arm once the vehicle reports armable again after the landing (as a careful script does).
    async for h in drone.telemetry.health():
        if h.is_armable:
            break
    await drone.action.arm()
    await drone.mission.start_mission()
    last = None
    async for mp in drone.mission.mission_progress():
        last = (mp.current, mp.total)
        if mp.current == mp.total:
            break
    print("mission progress reached", last, flush=True)
    await mavsdk_disarmed(drone)
    print("returned, landed, disarmed", flush=True)

    dl = await drone.mission.download_mission()
    if len(dl.mission_items) != len(items):
        fail(f"downloaded {len(dl.mission_items)} items, uploaded {len(items)}")
    for a, b in zip(items, dl.mission_items):
        if abs(a.latitude_deg - b.latitude_deg) > 1e-6 or abs(a.longitude_deg - b.longitude_deg) > 1e-6 \
                or abs(a.relative_altitude_m - b.relative_altitude_m) > 1e-3:
            fail(f"downloaded item differs: {a} vs {b}")
    print("download matches", flush=True)

    pts = [Point(home.latitude_deg + n * k, home.longitude_deg + e * kl) for n, e in [(-50, -50), (50, -50), (50, 50), (-50, 50)]]
    await drone.geofence.upload_geofence(GeofenceData([Polygon(pts, FenceType.INCLUSION)], []))
    print("geofence uploaded", flush=True)
    print("OK")


run_mavsdk(main, 150)
