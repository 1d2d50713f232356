"""MAVProxy's own signing, scripted without a GUI as a user types it: `param set MAV_SIGN_CFG 1`,
`signing setup PASSPHRASE`, then `arm throttle` and `disarm`, signed; a pymavlink station on the
vehicle's other link, unsigned, is refused the arm command meanwhile.

usage: mavproxy_signing.py PORT_MAVPROXY PORT_OTHER WORKDIR
"""
import os
import sys
import time

from pymavlink import mavutil

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from console import Console  # noqa: E402  (tests/python)

from common import connect, recv  # noqa: E402

port, other, work = int(sys.argv[1]), int(sys.argv[2]), os.path.abspath(sys.argv[3])
ml = mavutil.mavlink
mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
console = Console(
    [sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{port}", "--no-state",
     "--default-modules=param,signing,cmdlong,arm,mode"],
    cwd=work)


def fail(msg):
    print(f"FAIL: {msg}", flush=True)
    if console.stop():
        print("MAVProxy killed after 10 s", flush=True)
    sys.exit(1)


def expect(pattern, timeout):
    line = console.expect(lambda line: pattern in line, timeout)
    if line is None:
        fail(f"MAVProxy did not print {pattern!r} within {timeout} s")
    return line


expect("Detected vehicle 1:1", 20)
expect("parameters", 30)  # "Received N parameters": MAVProxy knows MAV_SIGN_CFG's type now
console.send("param set MAV_SIGN_CFG 1")
time.sleep(1)
console.send("signing setup sitl-passphrase")
expect("Signing key set: frames signed", 10)
print("MAVProxy set the key", flush=True)

b = connect(other)
b.mav.command_long_send(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
if recv(b, "COMMAND_ACK", 3, lambda a: a.command == ml.MAV_CMD_COMPONENT_ARM_DISARM) is not None:
    fail("the unsigned station's arm command was answered")
print("unsigned station refused", flush=True)

deadline = time.time() + 60
while True:
    console.send("arm throttle")
    line = console.expect(lambda l: "COMPONENT_ARM_DISARM" in l, 5)
    if line is not None and "ACCEPTED" in line:
        break
    if time.time() > deadline:
        fail(f"MAVProxy's signed arm not accepted: {line}")
    time.sleep(2)  # not ready to arm yet (the estimator settles first)
print("MAVProxy armed, signed", flush=True)
console.send("disarm")
expect("COMPONENT_ARM_DISARM: ACCEPTED", 10)
if console.stop():
    print("MAVProxy killed after 10 s", flush=True)
print("OK", flush=True)
