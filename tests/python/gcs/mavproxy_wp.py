"""MAVProxy scripted without a GUI (commands on stdin, as a user types them): `wp load` a QGC
WPL 110 file, `wp list` it back, `wp save` it, and compare the two files item by item. MAVProxy
is always ended (exit command, then kill after a deadline).

usage: mavproxy_wp.py PORT WORKDIR WPLFILE
"""
import math
import os
import sys
import time

port, work, wpl = int(sys.argv[1]), os.path.abspath(sys.argv[2]), os.path.abspath(sys.argv[3])
mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
saved = os.path.join(work, "mavproxy-saved.waypoints")


sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from console import Console  # noqa: E402  (tests/python)


def fail(msg):
    print(f"FAIL: {msg}", flush=True)
    stop()
    sys.exit(1)


console = Console(
    [sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{port}", "--no-state",
     "--default-modules=wp,cmdlong,mode"],
    cwd=work)
proc = console.proc
send = console.send


def stop():
    if console.stop():
        print("MAVProxy killed after 10 s", flush=True)


def expect(pattern, timeout):
    line = console.expect(lambda line: pattern in line, timeout)
    if line is None:
        fail(f"MAVProxy did not print {pattern!r} within {timeout} s")
    return line


def items(path):
    out = []
    with open(path) as f:
        if not f.readline().startswith("QGC WPL 110"):
            fail(f"{path} is not QGC WPL 110")
        for line in f:
            if line.strip():
                out.append(line.split())
    return out


expect("Detected vehicle 1:1", 20)
want = items(wpl)
send(f"wp load {wpl}")
expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 15)
time.sleep(0.5)
send("wp list")
expect(f"Requesting {len(want)} waypoints", 10)
# MAVProxy prints one line per item once it has them all.
for _ in range(len(want)):
    expect(" p1=", 10)
send(f"wp save {saved}")
expect(f"Saved {len(want)} waypoints", 10)
stop()
print("MAVProxy exit code", proc.returncode, flush=True)

got = items(saved)
if len(got) != len(want):
    fail(f"saved {len(got)} items, loaded {len(want)}")
# Float global frames come back as their _INT twins (GLOBAL 0 -> 5, GLOBAL_RELATIVE_ALT 3 -> 6,
# TERRAIN_ALT 10 -> 11); MAV_FRAME_MISSION (2) stays 2.
same_frame = {"0": "5", "3": "6", "5": "5", "6": "6", "2": "2", "10": "11", "11": "11"}
for i, (a, b) in enumerate(zip(want, got)):
    seq_a, cur_a, frame_a, cmd_a = a[0], a[1], a[2], a[3]
    if int(b[0]) != int(seq_a) or int(b[3]) != int(cmd_a):
        fail(f"item {i}: seq/command differ: {a} vs {b}")
    if same_frame.get(frame_a, frame_a) != same_frame.get(b[2], b[2]):
        fail(f"item {i}: frame {frame_a} came back as {b[2]}")
    for j, tol in [(4, 1e-4), (5, 1e-4), (6, 1e-4), (7, 1e-4), (8, 2e-6), (9, 2e-6), (10, 1e-3)]:
        x, y = float(a[j]), float(b[j])
        if math.isnan(x) and math.isnan(y):
            continue
        if math.isnan(x) != math.isnan(y) or abs(x - y) > tol:
            fail(f"item {i}: field {j} {a[j]} came back as {b[j]}")
print(f"compared {len(got)} items: identical", flush=True)
print("OK")
