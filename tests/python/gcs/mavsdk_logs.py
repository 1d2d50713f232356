"""MAVSDK-Python classic (gRPC) LogFiles plugin, as MAVSDK's logfile_download example uses it:
take off and land (one flight, one flight log), list the logs over MAVLink (LOG_REQUEST_LIST),
download the newest (LOG_REQUEST_DATA / LOG_DATA) and check it is byte for byte the file in the
log directory; then erase them all (LOG_ERASE) and see the list empty.

usage: mavsdk_logs.py UDP_PORT GRPC_PORT LOG_DIR OUT_DIR
"""
import asyncio
import glob
import os
import sys
import time

from mavsdk_grpc.log_files import LogFilesError

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port, log_dir, out_dir = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]


async def listed(drone):
    """The log entries; MAVSDK says NO_LOGFILES for an empty list (LOG_ENTRY num_logs 0)."""
    try:
        return await drone.log_files.get_entries()
    except LogFilesError as e:
        if e._result.result == e._result.result.NO_LOGFILES:
            return []
        raise


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    await drone.action.arm()
    await drone.action.takeoff()
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 2.0:
            break
    await drone.action.land()
    await mavsdk_disarmed(drone)
    print("flew and landed", flush=True)

    # The flight's log closes a few simulated seconds after disarming; then it is listed.
    deadline = time.time() + 30
    entries = []
    while time.time() < deadline:
        entries = await listed(drone)
        if entries:
            break
        await asyncio.sleep(0.5)
    if not entries:
        fail("no log listed within 30 s of landing")
    for e in entries:
        print(f"entry {e.id}: {e.date} {e.size_bytes} bytes", flush=True)
    newest = entries[-1]
    path = os.path.join(out_dir, "downloaded.mcap")
    t0 = time.time()
    last = None
    async for progress in drone.log_files.download_log_file(newest, path):
        last = progress.progress
        if progress.progress >= 1.0:
            break
    took = time.time() - t0
    got = open(path, "rb").read()
    if len(got) != newest.size_bytes:
        fail(f"downloaded {len(got)} bytes, LOG_ENTRY said {newest.size_bytes} (progress {last})")
    same = [f for f in glob.glob(os.path.join(log_dir, "*.mcap")) if open(f, "rb").read() == got]
    if not same:
        fail(f"the {len(got)} bytes downloaded match no file in {log_dir}")
    print(f"downloaded {len(got)} bytes in {took:.2f} s ({len(got) / took / 1e6:.2f} MB/s), "
          f"identical to {os.path.basename(same[0])}", flush=True)

    await drone.log_files.erase_all_log_files()
    deadline = time.time() + 10
    while time.time() < deadline:
        if not await listed(drone):
            break
        await asyncio.sleep(0.5)
    else:
        fail("logs still listed after LOG_ERASE")
    if os.path.exists(same[0]):
        fail(f"{same[0]} still on disk after LOG_ERASE")
    print("erased", flush=True)
    print("OK")


run_mavsdk(main, 150)
