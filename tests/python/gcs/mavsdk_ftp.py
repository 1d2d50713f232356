"""MAVSDK-Python classic (gRPC) Ftp plugin, as MAVSDK's ftp_list_dir and ftp_download_file
examples use it: list the root and /logs after a short flight, download the flight log with
ReadFile and with burst reads, each byte for byte the file in the log directory, compare CRCs
(are_files_identical), and see writing refused on the read-only tree.

usage: mavsdk_ftp.py UDP_PORT GRPC_PORT LOG_DIR OUT_DIR
"""
import asyncio
import os
import sys
import time

from mavsdk_grpc.ftp import FtpError

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port, log_dir, out_dir = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]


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

    root = (await drone.ftp.list_directory("/")).entries
    print("/:", root, flush=True)
    if not any(e.name == "logs" for e in root):
        fail(f"no logs directory at the root: {root}")
    # The flight's log closes 5 simulated seconds after disarming (FTP serves the open one too,
    # as PX4's does, but a growing file cannot be compared byte for byte).
    deadline = time.time() + 30
    files = []
    while time.time() < deadline:
        files = [(f.name, f.size_bytes) for f in (await drone.ftp.list_directory("/logs")).entries
                 if f.name.endswith(".mcap")]
        local = sorted(n for n in os.listdir(log_dir) if n.endswith(".mcap"))
        # Closed once the next file (the ground time after it) has opened.
        if files and len(local) >= 2:
            break
        await asyncio.sleep(0.5)
    if not files:
        fail("no flight log listed in /logs")
    print("/logs:", files, flush=True)
    name = sorted(local)[0]
    want = open(os.path.join(log_dir, name), "rb").read()
    for burst in (False, True):
        where = os.path.join(out_dir, "burst" if burst else "read")
        os.makedirs(where, exist_ok=True)
        t0 = time.time()
        # To the generator's own end: MAVSDK closes the file after the last progress report.
        async for progress in drone.ftp.download(f"/logs/{name}", where, burst):
            pass
        took = time.time() - t0
        got = open(os.path.join(where, name), "rb").read()
        if got != want:
            fail(f"{'burst' if burst else 'read'} download of {name}: {len(got)} bytes, not the file's {len(want)}")
        print(f"{'burst' if burst else 'read'} download: {len(got)} bytes in {took:.2f} s, identical", flush=True)
    if not await drone.ftp.are_files_identical(os.path.join(out_dir, "read", name), f"/logs/{name}"):
        fail("CRC32 of the download and of the remote file differ")
    print("CRC32 identical", flush=True)
    try:
        await drone.ftp.remove_file(f"/logs/{name}")
        fail("a remove was accepted on the read-only tree")
    except FtpError as e:
        print("remove refused:", e._result.result, flush=True)
    if not os.path.exists(os.path.join(log_dir, name)):
        fail("the log was removed")
    print("OK")


run_mavsdk(main, 150)
