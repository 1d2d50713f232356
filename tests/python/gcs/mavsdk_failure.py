"""MAVSDK-Python classic (gRPC) Failure plugin, as MAVSDK's failure_injection example uses it:
refused while SYS_FAILURE_EN is 0; with it set (through the int parameter API), GPS off injected
in a hover reaches the simulator over the simulator link and the estimator (GPS unhealthy, no
fix), GPS ok brings it back; a stuck magnetometer is found by the sensor check (SYS_STATUS
health); a failure the simulator does not make is refused; then land.

usage: mavsdk_failure.py UDP_PORT GRPC_PORT
"""
import asyncio
import sys
import time

from mavsdk_grpc.failure import FailureError, FailureType, FailureUnit

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port = int(sys.argv[1]), int(sys.argv[2])
latest = {}


async def watch(drone):
    async def health():
        async for h in drone.telemetry.health():
            latest["health"] = h

    async def gps():
        async for g in drone.telemetry.gps_info():
            latest["gps"] = g

    for f in (health, gps):
        asyncio.ensure_future(f())


async def until(what, timeout, cond):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if "health" in latest and "gps" in latest and cond():
            return
        await asyncio.sleep(0.05)
    fail(f"{what} not within {timeout} s (health {latest.get('health')}, gps {latest.get('gps')})")


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    await watch(drone)
    await until("healthy", 60, lambda: latest["health"].is_global_position_ok and latest["health"].is_armable)

    try:
        await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        fail("failure injected with SYS_FAILURE_EN 0")
    except FailureError as e:
        print("refused while SYS_FAILURE_EN is 0:", e._result.result, flush=True)
    await drone.param.set_param_int("SYS_FAILURE_EN", 1)

    await drone.action.arm()
    await drone.action.takeoff()
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 2.0:
            break

    await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
    await until("GPS unhealthy, no fix", 20,
                lambda: not latest["health"].is_global_position_ok and str(latest["gps"].fix_type) == "NO_FIX")
    print("GPS off reached the estimator:", latest["gps"], flush=True)
    await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
    await until("GPS back", 20,
                lambda: latest["health"].is_global_position_ok and str(latest["gps"].fix_type) == "FIX_3D")
    print("GPS ok again", flush=True)

    # A stuck magnetometer: the autopilot's sensor check finds it and says so in SYS_STATUS.
    await drone.failure.inject(FailureUnit.SENSOR_MAG, FailureType.STUCK, 0)
    await until("magnetometer unhealthy", 20, lambda: not latest["health"].is_magnetometer_calibration_ok)
    print("stuck magnetometer reached the sensor check:", latest["health"], flush=True)
    await drone.failure.inject(FailureUnit.SENSOR_MAG, FailureType.OK, 0)

    # A failure the simulator does not make (a multicopter has no airspeed sensor): refused.
    try:
        await drone.failure.inject(FailureUnit.SENSOR_AIRSPEED, FailureType.OFF, 0)
        fail("an airspeed failure was accepted")
    except FailureError as e:
        print("airspeed failure refused:", e._result.result, flush=True)

    await drone.action.land()
    await mavsdk_disarmed(drone)
    print("landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 150)
