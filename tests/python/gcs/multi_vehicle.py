"""Two vehicles of `sitl --instances 2` at once: a QGC-style listener on the shared port sees
both system ids, and two MAVSDK (classic gRPC) Systems, one per vehicle's own port, each fly a
mission of their own at the same time and land.

usage: multi_vehicle.py SHARED_PORT API_PORT GRPC_PORT_0 GRPC_PORT_1
  (vehicle i sends to SHARED_PORT and to API_PORT + i)
"""
import asyncio
import math
import sys
import time

from mavsdk_grpc.mission import MissionPlan
from pymavlink import mavutil

from common import fail, mavsdk_connected, mavsdk_disarmed, mavsdk_waypoint, run_mavsdk

shared, api, grpc0, grpc1 = (int(a) for a in sys.argv[1:5])

# QGroundControl's discovery: one socket on the shared port, every system id that beats.
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{shared}", source_system=255, source_component=190)
seen = set()
deadline = time.time() + 20
while time.time() < deadline and seen != {1, 2}:
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
    if hb is not None and hb.get_srcComponent() == 1 and hb.type != mavutil.mavlink.MAV_TYPE_GCS:
        seen.add(hb.get_srcSystem())
if seen != {1, 2}:
    fail(f"on the shared port {shared}: HEARTBEATs from systems {sorted(seen)}, wanted [1, 2]")
print("shared port: systems 1 and 2 beat", flush=True)
m.close()


async def fly(i, drone, legs):
    """Vehicle i's own square, relative to its own home; returns what it reports."""
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    async for home in drone.telemetry.home():
        break
    k = 1.0 / 111_320.0
    kl = k / math.cos(math.radians(home.latitude_deg))
    items = [mavsdk_waypoint(home.latitude_deg + n * k, home.longitude_deg + e * kl, 4.0 + i)
             for n, e in legs]
    await drone.mission.set_return_to_launch_after_mission(True)
    await drone.mission.upload_mission(MissionPlan(items))
    await drone.action.arm()
    await drone.mission.start_mission()
    # Seen in the air: the other vehicle flies at the same time.
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 2.0:
            break
    print(f"vehicle {i}: airborne", flush=True)
    last = None
    async for mp in drone.mission.mission_progress():
        last = (mp.current, mp.total)
        if mp.current == mp.total:
            break
    await mavsdk_disarmed(drone)
    dl = await drone.mission.download_mission()
    if len(dl.mission_items) != len(items):
        fail(f"vehicle {i}: downloaded {len(dl.mission_items)} items, uploaded {len(items)}")
    print(f"vehicle {i}: mission {last} flown, returned, landed, disarmed", flush=True)
    return home


async def main():
    d0 = await mavsdk_connected(api, grpc0)
    d1 = await mavsdk_connected(api + 1, grpc1)
    h0, h1 = await asyncio.gather(
        fly(0, d0, [(8, 0), (8, 8), (0, 8)]),
        fly(1, d1, [(0, -6), (-6, -6)]),
    )
    # Two vehicles, two homes (instance 1 starts 3 m north of instance 0).
    dn = (h1.latitude_deg - h0.latitude_deg) * 111_320.0
    if not 2.5 < dn < 3.5:
        fail(f"the homes are {dn:.2f} m apart north, wanted 3 m")
    print(f"homes {dn:.2f} m apart", flush=True)
    print("OK")


run_mavsdk(main, 240)
