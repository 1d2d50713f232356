"""MAVSDK-Python 4.x native binding (`import mavsdk`, ctypes over the C library; not the gRPC
API): connect, health, takeoff and land, a 4-waypoint mission flown to the end with RTL after it,
download and compare.

usage: mavsdk_native.py UDP_PORT
"""
import math
import sys
import time

from common import fail, native_autopilot, until
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.telemetry import Telemetry

port = int(sys.argv[1])




mavsdk, system = native_autopilot(port)
print("autopilot", system.get_system_id(), system.autopilot_type(), flush=True)
action, mission, telemetry = Action(system), Mission(system), Telemetry(system)


def healthy():
    h = telemetry.health()
    return h.is_global_position_ok and h.is_home_position_ok and h.is_armable


until("health ok", 60, healthy)
print("healthy", flush=True)

t0 = time.time()
action.arm()
action.takeoff()
until("takeoff to 2 m", 40, lambda: telemetry.position().relative_altitude_m > 2.0)
print(f"took off ({time.time() - t0:.1f} s)", flush=True)
action.land()
until("landed and disarmed", 60, lambda: not telemetry.armed(), period=0.1)
print(f"landed and disarmed ({time.time() - t0:.1f} s)", flush=True)

home = until("home position", 10, lambda: (lambda h: h if not math.isnan(h.latitude_deg) and h.latitude_deg != 0 else None)(telemetry.home()))
k = 1.0 / 111_320.0
kl = k / math.cos(math.radians(home.latitude_deg))
offsets = [(8, 0), (8, 8), (0, 8), (0, 0)]


def item(n, e):
    return MissionItem(
        latitude_deg=home.latitude_deg + n * k, longitude_deg=home.longitude_deg + e * kl,
        relative_altitude_m=5.0, speed_m_s=3.0, is_fly_through=True,
        gimbal_pitch_deg=float("nan"), gimbal_yaw_deg=float("nan"),
        camera_action=MissionItem.CameraAction.NONE, loiter_time_s=float("nan"),
        camera_photo_interval_s=float("nan"), acceptance_radius_m=1.0, yaw_deg=float("nan"),
        camera_photo_distance_m=float("nan"), vehicle_action=MissionItem.VehicleAction.NONE)


items = [item(n, e) for n, e in offsets]
mission.set_return_to_launch_after_mission(True)
mission.upload_mission(MissionPlan(items))
print("uploaded", len(items), flush=True)
dl = mission.download_mission()
got = dl.mission_items
if len(got) != len(items):
    fail(f"downloaded {len(got)} items, uploaded {len(items)}")
for a, b in zip(items, got):
    if abs(a.latitude_deg - b.latitude_deg) > 1e-6 or abs(a.longitude_deg - b.longitude_deg) > 1e-6 \
            or abs(a.relative_altitude_m - b.relative_altitude_m) > 1e-3:
        fail(f"downloaded item differs: {vars(a)} vs {vars(b)}")
print("download matches", flush=True)

# As a careful script does: arm only once the vehicle says it is armable again (the estimator
# re-checks its sensors after the landing).
until("armable again", 30, healthy)
t0 = time.time()
action.arm()
mission.start_mission()
last = [None]


def done():
    p = mission.mission_progress()
    last[0] = (p.current, p.total)
    return p.total > 0 and p.current == p.total


until(f"mission progress to the end (last {last[0]})", 90, done, period=0.1)
print(f"mission progress reached {last[0]} ({time.time() - t0:.1f} s); finished={mission.is_mission_finished()}", flush=True)
until("RTL, landed and disarmed", 90, lambda: not telemetry.armed(), period=0.1)
pos = telemetry.position()
d = math.hypot((pos.latitude_deg - home.latitude_deg) / k, (pos.longitude_deg - home.longitude_deg) / kl)
if d > 3.0:
    fail(f"landed {d:.1f} m from home after RTL")
print(f"returned, landed {d:.1f} m from home, disarmed ({time.time() - t0:.1f} s)", flush=True)
mavsdk.destroy()
print("OK")
