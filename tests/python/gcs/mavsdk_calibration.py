"""MAVSDK-Python classic (gRPC) Calibration plugin, as MAVSDK's calibration example uses it:
the gyro and the level horizon run to 100 % through PX4's `[cal]` STATUSTEXT protocol and end
done; the accelerometer and the magnetometer, which need the vehicle turned through its
orientations, end FAILED (the reason follows in a STATUSTEXT, checked by the Rust test); armed,
a calibration is refused.

usage: mavsdk_calibration.py UDP_PORT GRPC_PORT
"""
import asyncio
import sys

from mavsdk_grpc.calibration import CalibrationError

from common import fail, mavsdk_connected, run_mavsdk

port, grpc_port = int(sys.argv[1]), int(sys.argv[2])


async def runs_to_done(name, stream):
    progress = []
    async for p in stream:
        if p.has_progress:
            progress.append(p.progress)
    if not progress or max(progress) < 1.0 - 1e-6 or progress != sorted(progress):
        fail(f"{name}: progress {progress}")
    print(f"{name}: done, progress {[round(x, 1) for x in progress]}", flush=True)


async def fails(name, stream):
    try:
        async for _ in stream:
            pass
    except CalibrationError as e:
        if str(e._result.result) != "FAILED":
            fail(f"{name}: {e._result.result}, not FAILED: {e}")
        print(f"{name}: failed: {e._result.result}", flush=True)
        return
    fail(f"{name}: finished, but a simulated vehicle cannot be turned")


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    async for h in drone.telemetry.health():
        if h.is_armable:
            break
    await runs_to_done("gyro", drone.calibration.calibrate_gyro())
    await runs_to_done("level horizon", drone.calibration.calibrate_level_horizon())
    await fails("accelerometer", drone.calibration.calibrate_accelerometer())
    await fails("magnetometer", drone.calibration.calibrate_magnetometer())
    await drone.action.arm()
    try:
        async for _ in drone.calibration.calibrate_gyro():
            pass
        fail("a gyro calibration ran armed")
    except CalibrationError as e:
        print("armed: refused:", e._result.result, flush=True)
    await drone.action.disarm()
    print("OK")


run_mavsdk(main, 120)
