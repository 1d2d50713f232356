"""Runs one of the README's ground-station recipes against the README's own `sitl` command, both
as written, in the current directory (tests/tests/readme.rs runs this in a network namespace of
its own, so that the default ports 14550 and 14540 are free).

usage: ground_station.py KIND --sitl 'SITL COMMAND' [ARGS]

KIND:
  qgc                 a socket bound to udp 14550, as QGroundControl's: the vehicle's HEARTBEAT
  pymavlink FILE      the README's pymavlink snippet (a file): m.flightmode reads PX4 names
  mavsdk-classic FILE the README's MAVSDK-Python classic snippet: connects, sees Hold
  mavsdk-native FILE  the README's MAVSDK native snippet: finds a PX4 autopilot in Hold
  mavproxy 'MAVPROXY COMMAND' CONSOLE_COMMAND...
                      MAVProxy started as written, fed the console commands in order; the
                      mission (./FILE) must be flown, landed and disarmed
  links               every --gcs link of the sitl command answers with HEARTBEATs
  silent [CODE]       the sitl command (a flight) runs to its end, exit code CODE (0), while
                      nothing arrives on 14550 and 14540

Every wait has a deadline. Prints a "checked: ..." line per check and "OK" last on success;
"FAIL: why" and the sitl log otherwise.
"""
import argparse
import ast
import asyncio
import inspect
import os
import re
import signal
import socket
import subprocess
import sys
import time

from pymavlink import mavutil

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from console import Console  # noqa: E402  (tests/python)

ml = mavutil.mavlink
sitl_proc = None
SITL_LOG = "sitl.log"


def log_tail(n=60):
    try:
        with open(SITL_LOG) as f:
            return "".join(f.readlines()[-n:])
    except OSError:
        return "(no sitl log)"


def fail(msg):
    print(f"FAIL: {msg}", flush=True)
    stop_sitl()
    print("--- sitl (last lines) ---\n" + log_tail(), flush=True)
    sys.exit(1)


def start_sitl(cmd):
    global sitl_proc
    print(f"sitl$ {cmd}", flush=True)
    # exec: the signal reaches sitl itself, not a shell.
    sitl_proc = subprocess.Popen(["sh", "-c", "exec " + cmd], stdin=subprocess.DEVNULL,
                                 stdout=open("sitl.out", "w"), stderr=open(SITL_LOG, "w"))


def stop_sitl():
    """Ctrl-C, as a user stops it; returns its exit code (killed after 15 s: None)."""
    if sitl_proc is None or sitl_proc.poll() is not None:
        return None if sitl_proc is None else sitl_proc.returncode
    sitl_proc.send_signal(signal.SIGINT)
    try:
        return sitl_proc.wait(15)
    except subprocess.TimeoutExpired:
        sitl_proc.kill()
        sitl_proc.wait()
        print("sitl killed: it did not stop within 15 s of Ctrl-C", flush=True)
        return None


def finish():
    """Stops sitl and checks it ended as the README says an interrupted run ends."""
    code = stop_sitl()
    text = log_tail(400)
    if "outcome            crashed" in text:
        fail("the vehicle crashed")
    if code != 4 or "outcome            aborted (interrupted)" not in text:
        fail(f"sitl stopped with Ctrl-C should exit 4, outcome aborted (interrupted); exit code {code}")
    print("checked: sitl stopped by Ctrl-C: exit code 4, outcome aborted (interrupted)", flush=True)
    print("OK", flush=True)


def decode(data, parser):
    try:
        return parser.parse_buffer(data) or []
    except Exception:
        return []


def heartbeat_from(sock, timeout, what, poke=None):
    """First vehicle HEARTBEAT on sock; poke() is called every 0.5 s until
    then (a udpin link answers whoever has talked to it)."""
    parser = ml.MAVLink(None)
    parser.robust_parsing = True
    deadline = time.time() + timeout
    sock.settimeout(0.5)
    while time.time() < deadline:
        if poke is not None:
            poke()
        try:
            data = sock.recv(4096)
        except socket.timeout:
            continue
        for m in decode(data, parser):
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                return m
    fail(f"no HEARTBEAT from system 1 on {what} within {timeout} s")


def check_px4_heartbeat(m, what):
    first = m.get_msgbuf()[0]
    if first != 0xFD:
        fail(f"{what}: HEARTBEAT is not MAVLink 2 (first byte {first:#x})")
    want = dict(sysid=1, compid=1, type=ml.MAV_TYPE_QUADROTOR, autopilot=ml.MAV_AUTOPILOT_PX4,
                custom_mode=0x03040000)
    got = dict(sysid=m.get_srcSystem(), compid=m.get_srcComponent(), type=m.type, autopilot=m.autopilot,
               custom_mode=m.custom_mode)
    if got != want:
        fail(f"{what}: HEARTBEAT {got}, expected {want} (PX4 quadrotor in AUTO.LOITER)")
    if m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED:
        fail(f"{what}: the vehicle is armed")
    print(f"checked: {what}: MAVLink 2 HEARTBEAT from 1/1, PX4 quadrotor, AUTO.LOITER, disarmed", flush=True)


def qgc():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("0.0.0.0", 14550))  # what QGroundControl binds
    m = heartbeat_from(s, 20, "udp port 14550")
    check_px4_heartbeat(m, "udp port 14550")
    s.close()


def run_snippet(path, timeout):
    """Runs a README snippet as written (top-level await allowed, as in python -m asyncio) and
    returns its variables."""
    src = open(path).read()
    print("snippet>\n" + src, flush=True)
    code = compile(src, "README.md snippet", "exec", flags=ast.PyCF_ALLOW_TOP_LEVEL_AWAIT)
    ns = {"__name__": "__readme__"}

    def alarm(*_):
        raise TimeoutError(f"the snippet did not finish within {timeout} s")

    signal.signal(signal.SIGALRM, alarm)
    signal.alarm(timeout)
    try:
        r = eval(code, ns)
        if inspect.iscoroutine(r):
            asyncio.get_event_loop().run_until_complete(r)
    except Exception as e:
        fail(f"the snippet raised {type(e).__name__}: {e}")
    finally:
        signal.alarm(0)
    return ns


def pymavlink_snippet(path):
    ns = run_snippet(path, 30)
    m = ns.get("m")
    if m is None:
        fail("the snippet defines no connection m")
    if m.flightmode != "LOITER":
        fail(f"m.flightmode is {m.flightmode!r}, expected 'LOITER' (PX4's AUTO.LOITER) on the ground")
    if m.field("HEARTBEAT", "autopilot", None) != ml.MAV_AUTOPILOT_PX4:
        fail("the HEARTBEAT pymavlink read is not PX4's")
    print(f"checked: m.flightmode = {m.flightmode!r} (PX4 mode names)", flush=True)


def mavsdk_classic_snippet(path):
    loop = asyncio.new_event_loop()
    asyncio.set_event_loop(loop)
    # 90 s: the offboard snippet waits for the estimator, then flies for a few seconds.
    ns = run_snippet(path, 90)
    drone = ns.get("drone")
    if drone is None:
        fail("the snippet defines no System drone")
    from mavsdk_grpc.telemetry import FlightMode

    async def check():
        async for s in drone.core.connection_state():
            if s.is_connected:
                break
        async for mode in drone.telemetry.flight_mode():
            return mode

    try:
        mode = loop.run_until_complete(asyncio.wait_for(check(), 30))
    except asyncio.TimeoutError:
        fail("MAVSDK (classic) did not connect and report a flight mode within 30 s")
    if mode != FlightMode.HOLD:
        fail(f"MAVSDK (classic) flight mode {mode}, expected HOLD")
    print(f"checked: MAVSDK classic connected, flight mode {mode}", flush=True)
    drone._stop_mavsdk_server()


def mavsdk_native_snippet(path):
    ns = run_snippet(path, 40)
    system = ns.get("system")
    if system is None:
        fail("the snippet found no autopilot (system is None)")
    from mavsdk import Autopilot
    from mavsdk.plugins.telemetry import FlightMode, Telemetry
    if not system.is_connected():
        fail("system is not connected")
    if system.autopilot_type() != Autopilot.PX4:
        fail(f"autopilot type {system.autopilot_type()}, expected PX4")
    telemetry = Telemetry(system)
    deadline = time.time() + 10
    while telemetry.flight_mode() != FlightMode.HOLD:
        if time.time() > deadline:
            fail(f"MAVSDK (native) flight mode {telemetry.flight_mode()}, expected HOLD")
        time.sleep(0.1)
    print("checked: MAVSDK native found a PX4 autopilot, connected, flight mode HOLD", flush=True)
    del telemetry


def mavproxy(cmd, console):
    """MAVProxy as written (its console on a pipe, as typed), then the README's console commands.
    `wp load X` must be accepted, `arm throttle` is repeated until the vehicle may arm (a user
    retries too), and after the last command the mission must be flown: every item reached, the
    landing and the disarm, in MAVProxy's output and in the autopilot's."""
    if not os.path.exists("FILE"):
        fail("no ./FILE mission for `wp load FILE`")
    with open("FILE") as f:
        items = sum(1 for line in f.readlines()[1:] if line.strip())
    print(f"mavproxy$ {cmd}", flush=True)
    mavproxy_console = Console(["sh", "-c", "exec " + cmd])
    seen = mavproxy_console.seen
    quit_mavproxy = mavproxy_console.stop
    send = mavproxy_console.send

    def expect(pattern, timeout):
        line = mavproxy_console.expect(lambda line: re.search(pattern, line), timeout)
        if line is None:
            quit_mavproxy()
            fail(f"MAVProxy did not print /{pattern}/ within {timeout} s")
        return line

    expect(r"Detected vehicle 1:1", 30)
    for c in console:
        word = c.split()[0]
        if word == "wp" and c.split()[1:2] == ["load"]:
            send(c)
            expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 20)
        elif c == "arm throttle":
            deadline = time.time() + 60
            while True:
                send(c)
                line = expect(r"COMPONENT_ARM_DISARM: (ACCEPTED|DENIED|TEMPORARILY_REJECTED|FAILED)", 10)
                if "ACCEPTED" in line:
                    break
                if time.time() > deadline:
                    fail("arming was refused for 60 s")
                time.sleep(2)
        elif word in ("long", "mode"):
            send(c)
            expect(r"Mode MISSION", 10)
        else:
            fail(f"the MAVProxy console command {c!r} is not one this test knows what to expect of")
    # MAVProxy's own view: the flight ends disarmed.
    expect(r"^DISARMED", 180)
    quit_mavproxy()
    out = log_tail(400)
    for i in range(items):
        if f"mission item {i} reached" not in out:
            fail(f"the autopilot did not reach mission item {i} of {items} loaded from FILE")
    for want in ("Mission finished: landed", "Disarmed (landed)"):
        if want not in out:
            fail(f"the autopilot did not say {want!r}")
    if any("ERROR in command" in line for line in seen):
        fail("MAVProxy reported an error in a command")
    print(f"checked: MAVProxy: {items} mission items flown, landed and disarmed", flush=True)


def links(cmd):
    """Every --gcs link of the command answers: udpout (listen there), udpin (say something
    first), tcpin (connect)."""
    specs = re.findall(r"--gcs\s+(udpout|udpin|tcpin):([\d.]+):(\d+)", cmd)
    if not specs:
        fail("the sitl command has no --gcs links")
    for kind, host, port in specs:
        what = f"{kind}:{host}:{port}"
        port = int(port)
        deadline = time.time() + 20
        if kind == "udpout":
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, port))
            m = heartbeat_from(s, 20, what)
        elif kind == "udpin":
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            gcs = ml.MAVLink(None, srcSystem=255, srcComponent=190)
            gcs.WIRE_PROTOCOL_VERSION = "2.0"
            hb = gcs.heartbeat_encode(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs)
            m = heartbeat_from(s, 20, what, poke=lambda: s.sendto(hb, (host, port)))
        else:
            while True:
                try:
                    s = socket.create_connection((host, port), timeout=2)
                    break
                except OSError:
                    if time.time() > deadline:
                        fail(f"could not connect to {what}")
                    time.sleep(0.2)
            m = heartbeat_from(s, 20, what)
        check_px4_heartbeat(m, what)
        s.close()


def silent(cmd, code):
    """Runs the command to its end (it must exit with `code`); nothing may arrive on the default
    ports meanwhile."""
    socks = []
    for port in (14550, 14540):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        s.setblocking(False)
        socks.append((port, s))
    print(f"$ {cmd}", flush=True)
    try:
        r = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        fail("the flight did not end within 120 s")
    print(r.stderr[-3000:], flush=True)
    if r.returncode != code:
        fail(f"exit code {r.returncode}, expected {code}")
    for port, s in socks:
        try:
            data = s.recv(4096)
            fail(f"{len(data)} bytes arrived on udp port {port}")
        except BlockingIOError:
            print(f"checked: nothing arrived on udp port {port}", flush=True)
    print("OK", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("kind")
    ap.add_argument("rest", nargs="*")
    ap.add_argument("--sitl", required=True)
    a = ap.parse_args()
    if a.kind == "silent":
        return silent(a.sitl, int(a.rest[0]) if a.rest else 0)
    start_sitl(a.sitl)
    time.sleep(0.2)
    if sitl_proc.poll() is not None:
        fail(f"sitl exited at once (exit code {sitl_proc.returncode})")
    if a.kind == "qgc":
        qgc()
    elif a.kind == "pymavlink":
        pymavlink_snippet(a.rest[0])
    elif a.kind == "mavsdk-classic":
        mavsdk_classic_snippet(a.rest[0])
    elif a.kind == "mavsdk-native":
        mavsdk_native_snippet(a.rest[0])
    elif a.kind == "mavproxy":
        mavproxy(a.rest[0], a.rest[1:])
    elif a.kind == "links":
        links(a.sitl)
    else:
        fail(f"unknown kind {a.kind}")
    finish()


if __name__ == "__main__":
    main()
