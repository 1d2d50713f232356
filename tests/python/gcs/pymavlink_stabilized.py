"""pymavlink as a pilot on a virtual joystick (MANUAL_CONTROL at 20 Hz): STABILIZED (DO_SET_MODE
main mode 7) is refused without sticks and taken with them; armed, the throttle below centre
idles on the ground and above it takes off (the throttle is the thrust: the vehicle climbs);
the roll stick at half tilts it half of MPC_MAN_TILT_MAX (17.5 deg); ACRO (main mode 5) turns
the roll stick into a roll rate (0.3 of a stick through PX4's super-expo, MC_ACRO_EXPO 0.69 and
MC_ACRO_SUPEXPO 0.7, is 0.042 of MC_ACRO_R_MAX: 31 deg/s, not linear 216), and back in STABILIZED
the centred sticks level the vehicle again; steering against its drift, the pilot flies the throttle down to the
ground and the vehicle lands and disarms on its own (COM_DISARM_LAND).

usage: pymavlink_stabilized.py UDP_PORT
"""
import math
import sys
import threading
import time

from pymavlink import mavutil

from common import command, connect, drain, fail, recv, wait_armable, wait_disarmed

ml = mavutil.mavlink
port = int(sys.argv[1])
m = connect(port)
wait_armable(m)
print("armable", flush=True)

lock = threading.Lock()
sticks = {"x": 0, "y": 0, "z": 0, "r": 0, "on": False}
state = {}


def stream():
    while True:
        with lock:
            s = dict(sticks)
        if s["on"]:
            m.mav.manual_control_send(1, s["x"], s["y"], s["z"], s["r"], 0)
        time.sleep(0.05)


def set_sticks(**kw):
    with lock:
        sticks.update(kw)


def set_mode(main):
    return command(m, ml.MAV_CMD_DO_SET_MODE, ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, 0)


def read_until(what, timeout, cond):
    """Reads ATTITUDE and LOCAL_POSITION_NED into `state` until cond(state) holds."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            if msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
                state["mode"] = (msg.custom_mode >> 16) & 0xFF
                state["armed"] = bool(msg.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)
        else:
            state[msg.get_type()] = msg
        if "ATTITUDE" in state and "LOCAL_POSITION_NED" in state and cond(state):
            return
    fail(f"{what} not within {timeout} s: {state}")


def up():
    return -state["LOCAL_POSITION_NED"].z


def climb():
    return -state["LOCAL_POSITION_NED"].vz


def roll_deg():
    return math.degrees(state["ATTITUDE"].roll)


# COM_RC_LOSS_T counts simulated time (see mavsdk_manual.py).
drain(m)
m.mav.param_set_send(1, 1, b"COM_RC_LOSS_T", 4.0, ml.MAV_PARAM_TYPE_REAL32)
if recv(m, "PARAM_VALUE", 3, lambda v: v.param_id == "COM_RC_LOSS_T" and abs(v.param_value - 4.0) < 1e-6) is None:
    fail("COM_RC_LOSS_T not set")

if set_mode(7) != ml.MAV_RESULT_DENIED:
    fail("STABILIZED taken without manual control input")
threading.Thread(target=stream, daemon=True).start()
set_sticks(on=True)
time.sleep(0.5)
if set_mode(7) != ml.MAV_RESULT_ACCEPTED:
    fail("STABILIZED refused with the sticks streaming")
read_until("STABILIZED in the HEARTBEAT", 5, lambda s: s.get("mode") == 7)
print("stabilized", flush=True)

if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
set_sticks(z=300)
time.sleep(1.0)
read_until("a fresh position", 3, lambda s: True)
if up() > 0.2:
    fail(f"throttle at 0.3 left the ground: {up():.2f} m")
print("throttle below centre: on the ground", flush=True)

# The throttle is the thrust: above the hover thrust the vehicle climbs, faster and faster.
set_sticks(z=700)
read_until("lift-off", 20, lambda s: up() > 1.0 and climb() > 0.5)
print(f"throttle 0.7: climbing {climb():.2f} m/s at {up():.1f} m", flush=True)


def pilot(target_climb):
    """A pilot's throttle for a climb rate (m/s up): a proportional hand on the throttle."""
    z = 500 + 300 * (target_climb - climb())
    set_sticks(z=int(max(150, min(850, z))))


def settled(what, value, settle_s, window_s):
    """The median of `value()` over `window_s` seconds (wall) once `settle_s` have passed, the
    pilot holding the height meanwhile, and how many samples it took: the response flown, not
    the first sample that passes through a band on its way."""
    samples = []
    t_settle = time.time() + settle_s
    t_end = t_settle + window_s
    while time.time() < t_end:
        read_until(what, 2, lambda s: True)
        pilot(0.0)
        if time.time() > t_settle:
            samples.append(value())
    samples.sort()
    return (samples[len(samples) // 2] if samples else float("nan")), len(samples)


# Level off near 4 m, then half roll right: half the tilt limit.
deadline = time.time() + 20
while time.time() < deadline and up() < 4.0:
    read_until("climbing", 2, lambda s: True)
    pilot(0.5)
set_sticks(y=500)
roll, n = settled("flying", roll_deg, 0.3, 0.25)
if not abs(roll - 17.5) < 3.0:
    fail(f"roll at half stick: median {roll:.1f} deg of {n} samples for 17.5")
print(f"roll stick at half: roll {roll:.1f} deg (median of {n}) for 17.5", flush=True)
set_sticks(y=0)

# ACRO: the roll stick is a roll rate.
if set_mode(5) != ml.MAV_RESULT_ACCEPTED:
    fail("ACRO refused")
ACRO_WANT = 720.0 * (0.31 * 0.3 + 0.69 * 0.3**3) * 0.3 / (1.0 - 0.7 * 0.3)
set_sticks(y=300)
rate, n = settled("flying acro", lambda: math.degrees(state["ATTITUDE"].rollspeed), 0.1, 0.25)
if not abs(rate - ACRO_WANT) < 8.0:
    fail(f"acro roll rate: median {rate:.1f} deg/s of {n} samples for {ACRO_WANT:.0f}")
print(f"acro: roll rate {rate:.0f} deg/s (median of {n}) for {ACRO_WANT:.0f}", flush=True)
set_sticks(y=0)
if set_mode(7) != ml.MAV_RESULT_ACCEPTED:
    fail("STABILIZED refused after ACRO")
t_end = time.time() + 10
while time.time() < t_end:
    read_until("levelling", 2, lambda s: True)
    pilot(0.0)
    a = state["ATTITUDE"]
    if abs(math.degrees(a.roll)) < 3.0 and abs(math.degrees(a.pitch)) < 3.0:
        break
else:
    fail(f"not level again in STABILIZED: {state['ATTITUDE']}")
print(f"stabilized again: level at {up():.1f} m", flush=True)

# Nothing holds the position in STABILIZED: the pilot steers against the drift the roll started
# (and the wind's, if any) before landing: a touch-down faster than 2 m/s sideways is a crash.
drift = {"n": 0.0, "e": 0.0, "t": None}


def steer():
    """A pilot's hand on the roll and pitch sticks against the drift (proportional-integral
    on the ground speed, in the heading's frame)."""
    p, a = state["LOCAL_POSITION_NED"], state["ATTITUDE"]
    now = time.time()
    dt = 0.0 if drift["t"] is None else min(0.2, now - drift["t"])
    drift["t"] = now
    drift["n"] += p.vx * dt
    drift["e"] += p.vy * dt
    vn, ve = 150 * p.vx + 60 * drift["n"], 150 * p.vy + 60 * drift["e"]
    c, s_ = math.cos(a.yaw), math.sin(a.yaw)
    fwd, right = c * vn + s_ * ve, -s_ * vn + c * ve
    set_sticks(x=int(max(-350, min(350, -fwd))), y=int(max(-350, min(350, -right))))


t_end = time.time() + 30
while time.time() < t_end:
    read_until("stopping the drift", 2, lambda s: True)
    pilot(0.0)
    steer()
    p = state["LOCAL_POSITION_NED"]
    if math.hypot(p.vx, p.vy) < 0.5:
        break
else:
    fail(f"still drifting: {state['LOCAL_POSITION_NED']}")

# Down to the ground on the throttle; the vehicle lands and disarms itself.
t_end = time.time() + 40
while time.time() < t_end and up() > 0.15:
    read_until("descending", 2, lambda s: True)
    pilot(-0.6)
    steer()
set_sticks(x=0, y=0, z=0)
wait_disarmed(m, 20)
print("landed and disarmed", flush=True)
print("OK")
