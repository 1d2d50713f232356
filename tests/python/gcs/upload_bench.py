"""Benchmark: upload a 500-item mission from MAVSDK-Python (classic gRPC API) on the local link
and print the wall time (target < 2 s). Starts its own sitl.

usage: .venv/bin/python tests/python/gcs/upload_bench.py [N_ITEMS]
"""
import asyncio, math, os, signal, socket, subprocess, sys, tempfile, time

from mavsdk_grpc.mission import MissionPlan

from common import free_port, mavsdk_connected, mavsdk_waypoint

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "../../.."))
N = int(sys.argv[1]) if len(sys.argv) > 1 else 500


async def main(port, grpc_port):
    drone = await mavsdk_connected(port, grpc_port)
    async for home in drone.telemetry.home():
        break
    k = 1.0 / 111_320.0
    kl = k / math.cos(math.radians(home.latitude_deg))
    items = [mavsdk_waypoint(home.latitude_deg + (i % 25) * 2 * k, home.longitude_deg + (i // 25) * 2 * kl, 10.0)
             for i in range(N)]
    t0 = time.perf_counter()
    await drone.mission.upload_mission(MissionPlan(items))
    dt = time.perf_counter() - t0
    print(f"uploaded {N} MissionItems in {dt:.3f} s wall", flush=True)
    return dt


port, grpc_port = free_port(), free_port(socket.SOCK_STREAM)
d = tempfile.mkdtemp(prefix="upload-bench-")
sitl = subprocess.Popen([os.path.join(ROOT, "target/release/sitl"), "--gcs", f"udpout:127.0.0.1:{port}", "--speed", "8",
                         "--data-dir", f"{d}/data", "--work-dir", f"{d}/work", "--summary-json", f"{d}/s.json"],
                        stdout=subprocess.DEVNULL, stderr=open(f"{d}/sitl.log", "w"))
try:
    dt = asyncio.run(asyncio.wait_for(main(port, grpc_port), 120))
finally:
    sitl.send_signal(signal.SIGINT)
    try:
        sitl.wait(10)
    except subprocess.TimeoutExpired:
        sitl.kill()
print("OK" if dt < 2.0 else f"SLOW: {dt:.3f} s >= 2 s target")
