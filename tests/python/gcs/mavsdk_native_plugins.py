"""MAVSDK-Python 4.x native binding (`import mavsdk`): the plugins beyond action, mission and
offboard, each through its own API call and checked against what the vehicle did:
* Info: the flight software version is PX4-shaped (major 1);
* Param: read MPC_XY_CRUISE, set it and read it back; an unknown name is refused at once
  (PARAM_ERROR DOES_NOT_EXIST, no retries), an out-of-range value likewise (VALUE_OUT_OF_RANGE);
* Geofence: upload an inclusion polygon round home and an exclusion circle, download them back
  the same (a circle of radius 0, which the vehicle stores as PX4 does, this binding refuses
  itself with INVALID_ARGUMENT before sending anything);
* Telemetry: set_rate_imu(50), then the IMU's specific force on the ground is one g up;
* Ftp: list the read-only root (the log and data directories);
* LogFiles: closed flight logs are listed with their sizes; the one being written is not (on a
  fresh data directory there is none closed: NO_LOGFILES, while FTP's /logs shows the open one);
* Failure: with SYS_FAILURE_EN 1, inject GPS off: the global position goes bad in the vehicle's
  health; GPS ok brings it back;
* ComponentMetadata: the autopilot's parameter metadata (COMPONENT_METADATA, then MAVLink FTP)
  lists every parameter with its default, unit and range;
* Calibration: a gyro calibration on the ground reports progress and ends in SUCCESS (PX4's
  `[cal]` STATUSTEXT protocol, which this plugin parses).
(Tune is not here: this binding's TuneDescription cannot be sent, its C struct takes one int
for the list of song elements.)

usage: mavsdk_native_plugins.py UDP_PORT
"""
import json
import math
import sys
import threading
import time

from common import fail, native_autopilot, until
from mavsdk.plugins.calibration import Calibration, CalibrationResult
from mavsdk.plugins.component_metadata import ComponentMetadata, ComponentMetadataError, MetadataType
from mavsdk.plugins.failure import Failure, FailureType, FailureUnit
from mavsdk.plugins.ftp import Ftp
from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point, Polygon
from mavsdk.plugins.info import Info
from mavsdk.plugins.log_files import LogFiles, LogFilesError, LogFilesResult
from mavsdk.plugins.param import Param, ParamError, ParamResult
from mavsdk.plugins.telemetry import Telemetry

port = int(sys.argv[1])

mavsdk, system = native_autopilot(port)
telemetry = Telemetry(system)
until("health ok", 60, lambda: telemetry.health().is_global_position_ok and telemetry.health().is_home_position_ok)
print("healthy", flush=True)

# Info.
v = Info(system).get_version()
if v.flight_sw_major != 1:
    fail(f"flight software version: {vars(v)}")
print(f"info: flight software {v.flight_sw_major}.{v.flight_sw_minor}.{v.flight_sw_patch}", flush=True)

# Param.
param = Param(system)
cruise = param.get_param_float("MPC_XY_CRUISE")
if abs(cruise - 5.0) > 1e-6:
    fail(f"MPC_XY_CRUISE reads {cruise}")
param.set_param_float("MPC_XY_CRUISE", 6.5)
if abs(param.get_param_float("MPC_XY_CRUISE") - 6.5) > 1e-6:
    fail("MPC_XY_CRUISE not set")
for name, value, why in [("NO_SUCH_PARAM", 1.0, ParamResult.DOES_NOT_EXIST),
                         ("MPC_XY_CRUISE", 1000.0, ParamResult.VALUE_OUT_OF_RANGE)]:
    t0 = time.time()
    try:
        param.set_param_float(name, value)
        fail(f"{name} = {value} was set")
    except ParamError as e:
        if e.args[0] != why or time.time() - t0 > 1.0:
            fail(f"{name} = {value}: {e.args[0]} after {time.time() - t0:.2f} s, not {why} at once")
if abs(param.get_param_float("MPC_XY_CRUISE") - 6.5) > 1e-6:
    fail("a refused value changed MPC_XY_CRUISE")
print("param: MPC_XY_CRUISE 5 -> 6.5; an unknown name and an out-of-range value refused at once", flush=True)

# Geofence: a 100 m square round home (inclusion) and a 5 m circle 20 m north (exclusion).
home = until("home", 10, lambda: (lambda h: h if h.latitude_deg != 0 and not math.isnan(h.latitude_deg) else None)(telemetry.home()))
k = 1.0 / 111_320.0
kl = k / math.cos(math.radians(home.latitude_deg))
corners = [(-50, -50), (50, -50), (50, 50), (-50, 50)]
polygon = Polygon(points=[Point(home.latitude_deg + n * k, home.longitude_deg + e * kl) for n, e in corners],
                  fence_type=FenceType.INCLUSION)
circle = Circle(point=Point(home.latitude_deg + 20 * k, home.longitude_deg), radius=5.0, fence_type=FenceType.EXCLUSION)
fence = Geofence(system)
fence.upload_geofence(GeofenceData(polygons=[polygon], circles=[circle]))
back = fence.download_geofence()
if len(back.polygons) != 1 or len(back.polygons[0].points) != 4 or len(back.circles) != 1 or abs(back.circles[0].radius - 5.0) > 1e-3:
    fail(f"geofence downloaded: {len(back.polygons)} polygons, {len(back.circles)} circles")
print("geofence: polygon and circle uploaded and downloaded", flush=True)

# Telemetry: the IMU stream at a requested rate.
telemetry.set_rate_imu(50.0)
imu = until("an IMU sample", 5, lambda: (lambda s: s if not math.isnan(s.acceleration_frd.down_m_s2) else None)(telemetry.imu()))
a = imu.acceleration_frd
if abs(a.down_m_s2 + 9.81) > 0.5 or math.hypot(a.forward_m_s2, a.right_m_s2) > 0.5:
    fail(f"IMU on the ground: {vars(a)}")
print(f"telemetry: imu at 50 Hz, specific force {a.down_m_s2:.2f} m/s^2 down", flush=True)

# Ftp and LogFiles.
listing = Ftp(system).list_directory("/")
names = [e.name for e in listing.entries]
print(f"ftp: / holds {names}", flush=True)
if not names:
    fail("ftp: / is empty")
open_logs = [e.name for e in Ftp(system).list_directory("/logs").entries if e.name.endswith(".mcap")]
try:
    entries = LogFiles(system).get_entries()
    if not entries or any(e.size_bytes <= 0 for e in entries):
        fail(f"log files: {[vars(e) for e in entries]}")
    print(f"log files: {len(entries)} listed, {entries[0].size_bytes} bytes in the first", flush=True)
except LogFilesError as e:
    if e.args[0] != LogFilesResult.NO_LOGFILES:
        raise
    if len(open_logs) != 1:
        fail(f"no closed log listed, and FTP's /logs holds {open_logs}")
    print(f"log files: none closed yet; the open one, {open_logs[0]}, is on FTP", flush=True)

# Failure injection, gated by SYS_FAILURE_EN.
param.set_param_int("SYS_FAILURE_EN", 1)
failure = Failure(system)
failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
until("the global position bad after GPS off", 30, lambda: not telemetry.health().is_global_position_ok)
print("failure: GPS off, the global position is bad", flush=True)
failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
until("the global position back after GPS ok", 60, lambda: telemetry.health().is_global_position_ok)
print("failure: GPS ok, the global position is back", flush=True)

# Component metadata: the parameter table as PX4's parameters.json.
cm = ComponentMetadata(system)
cm.request_autopilot_component()


def parameter_metadata():
    try:
        return cm.get_metadata(1, MetadataType.PARAMETER).json_metadata
    except ComponentMetadataError:
        return None


doc = json.loads(until("the parameter metadata", 30, parameter_metadata, period=0.2))
by_name = {p["name"]: p for p in doc["parameters"]}
cruise = by_name.get("MPC_XY_CRUISE")
if doc.get("version") != 1 or cruise is None or cruise.get("units") != "m/s" or cruise.get("default") != 5.0 \
        or not cruise.get("min", 0) < cruise.get("max", 0):
    fail(f"parameter metadata: version {doc.get('version')}, MPC_XY_CRUISE {cruise}")
all_params = param.get_all_params()
count = len(all_params.float_params) + len(all_params.int_params)
if len(by_name) != count:
    fail(f"parameter metadata lists {len(by_name)} parameters, the vehicle sends {count}")
print(f"component metadata: {len(by_name)} parameters, MPC_XY_CRUISE {cruise['default']} {cruise['units']} "
      f"in {cruise['min']}..{cruise['max']}", flush=True)

# Calibration: the gyro, on the ground, through the [cal] protocol.
progress = []
ended = threading.Event()
outcome = []


def on_calibration(result, data, _):
    if result == CalibrationResult.NEXT:
        progress.append(data.progress if data.has_progress else data.status_text)
    else:
        outcome.append(result)
        ended.set()


Calibration(system).calibrate_gyro_async(on_calibration)
if not ended.wait(30):
    fail(f"gyro calibration did not end in 30 s (progress {progress})")
if outcome[0] != CalibrationResult.SUCCESS or not progress:
    fail(f"gyro calibration: {outcome[0]!r} after progress {progress}")
print(f"calibration: gyro {outcome[0].name} after {len(progress)} progress reports", flush=True)
mavsdk.destroy()
print("OK")
