"""MAVSDK-Python classic (gRPC) ManualControl, as MAVSDK's manual_control example uses it:
sticks streamed at 20 Hz, take off, start position control (POSCTL); centred sticks hold the
position (within 0.5 m for 2 s), the pitch stick flies forward and the roll stick right at the
speed their deflection asks (within 0.3 m/s), the throttle climbs; then the sticks stop and
manual-control loss returns the vehicle home (NAV_RCL_ACT 2), where it lands.

usage: mavsdk_manual.py UDP_PORT GRPC_PORT
"""
import asyncio
import math
import sys
import time

from common import MavsdkPilot, fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port = int(sys.argv[1]), int(sys.argv[2])


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    t = drone.telemetry
    pilot = MavsdkPilot(drone, {"pv": t.position_velocity_ned, "mode": t.flight_mode, "heading": t.heading})
    latest, until, pos, vel = pilot.latest, pilot.until, pilot.pos, pilot.vel
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    # COM_RC_LOSS_T counts simulated time: at 4x its 0.5 s are 125 ms of wall time, 2.5 periods
    # of a 20 Hz Python stream; 4 s (1 s of wall time) keep a loaded machine from losing it (at
    # 2 s a clean-clone run beside a compile lost it and the vehicle held instead of flying).
    await drone.param.set_param_float("COM_RC_LOSS_T", 4.0)
    await drone.action.arm()
    await drone.action.takeoff()
    await until("take-off", 40, lambda: -pos()[2] > 2.0)
    await asyncio.sleep(1.0)
    await drone.manual_control.start_position_control()
    await until("POSCTL", 5, lambda: latest.get("mode") == "POSCTL")
    print("position control", flush=True)

    here = pos()
    end = time.time() + 2.0
    worst = 0.0
    while time.time() < end:
        worst = max(worst, math.dist(pos(), here))
        if worst > 0.5:
            fail(f"centred sticks: drifted {worst:.2f} m")
        await asyncio.sleep(0.05)
    print(f"centred sticks hold: worst {worst:.2f} m", flush=True)

    # Half pitch forward: (0.5 - 0.1) / 0.9 of 10 m/s along the heading.
    want = (0.5 - 0.1) / 0.9 * 10.0
    h = math.radians(latest["heading"].heading_deg)
    pilot.sticks = (0.5, 0.0, 0.5, 0.0)
    await asyncio.sleep(1.5)
    await until("forward at the stick's speed", 20,
                lambda: math.dist(vel()[:2], (want * math.cos(h), want * math.sin(h))) < 0.3)
    print(f"pitch stick: {vel()[0]:.2f} N {vel()[1]:.2f} E m/s for {want:.2f} m/s forward", flush=True)
    # Quarter roll right, throttle up.
    want = (0.25 - 0.1) / 0.9 * 10.0
    pilot.sticks = (0.0, 0.25, 0.8, 0.0)
    climb = (0.6 - 0.1) / 0.9 * 3.0
    right = (-math.sin(h) * want, math.cos(h) * want)
    await until("right and up at the sticks' speeds", 20,
                lambda: math.dist(vel()[:2], right) < 0.3 and abs(-vel()[2] - climb) < 0.3)
    print(f"roll and throttle: {vel()} m/s", flush=True)
    pilot.sticks = (0.0, 0.0, 0.5, 0.0)
    await until("stopped", 20, lambda: math.hypot(*vel()) < 0.2)

    # The sticks stop: after COM_RC_LOSS_T the vehicle returns (NAV_RCL_ACT 2) and lands.
    pilot.on = False
    await until("Return on manual-control loss", 10, lambda: latest.get("mode") == "RETURN_TO_LAUNCH")
    print("manual control lost: returning", flush=True)
    await mavsdk_disarmed(drone)
    print("landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 200)
