"""MAVSDK-Python classic (gRPC) ManualControl in altitude control (ALTCTL), as MAVSDK's
manual_control example starts it, in wind from the west: sticks streamed at 20 Hz, take off,
start_altitude_control(); centred sticks hold the altitude (within 0.5 m) with the vehicle
level (within 3 deg), and nothing holds the position, so it drifts east with the wind; the roll
stick at half tilts it half of MPC_MAN_TILT_MAX (17.5 deg, within 3 deg), the pitch stick
forward pitches the nose down likewise; the throttle climbs at the speed it asks. Then
start_position_control() stops the drift (POSCTL), the sticks stop and manual-control loss
returns the vehicle home (NAV_RCL_ACT 2), where it lands.

usage: mavsdk_altitude.py UDP_PORT GRPC_PORT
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
    pilot = MavsdkPilot(drone, {"pv": t.position_velocity_ned, "mode": t.flight_mode, "att": t.attitude_euler})
    latest, until, pos, vel = pilot.latest, pilot.until, pilot.pos, pilot.vel

    def tilt():
        a = latest["att"]
        return a.roll_deg, a.pitch_deg

    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    # COM_RC_LOSS_T counts simulated time (see mavsdk_manual.py): 4 s keep a loaded machine
    # from losing a 20 Hz Python stream at 4x.
    await drone.param.set_param_float("COM_RC_LOSS_T", 4.0)
    await drone.action.arm()
    await drone.action.takeoff()
    await until("take-off", 40, lambda: -pos()[2] > 2.0)
    await asyncio.sleep(1.0)
    await drone.manual_control.start_altitude_control()
    await until("ALTCTL", 5, lambda: latest.get("mode") == "ALTCTL")
    print("altitude control", flush=True)

    # Centred sticks: the altitude held, the vehicle level (after the tilt it held against the
    # wind in Hold has gone: 1 s), the wind (from the west) carries it east.
    await asyncio.sleep(1.0)
    here = pos()
    end = time.time() + 3.0
    worst_alt, worst_tilt = 0.0, 0.0
    while time.time() < end:
        worst_alt = max(worst_alt, abs(pos()[2] - here[2]))
        worst_tilt = max(worst_tilt, max(abs(t) for t in tilt()))
        if worst_alt > 0.5:
            fail(f"centred sticks: the altitude moved {worst_alt:.2f} m")
        if worst_tilt > 3.0:
            fail(f"centred sticks: tilted {tilt()} deg")
        await asyncio.sleep(0.05)
    drift = (pos()[0] - here[0], pos()[1] - here[1])
    if drift[1] < 1.0 or abs(drift[0]) > 0.5 * drift[1]:
        fail(f"centred sticks in wind from the west: drifted {drift} m (north, east), not east")
    print(f"centred sticks: altitude within {worst_alt:.2f} m, tilt within {worst_tilt:.1f} deg, "
          f"drifted {drift[0]:.1f} N {drift[1]:.1f} E m with the wind", flush=True)

    # Half roll right: half the tilt limit.
    pilot.sticks = (0.0, 0.5, 0.5, 0.0)
    await until("roll at half stick", 10, lambda: abs(tilt()[0] - 17.5) < 3.0)
    await asyncio.sleep(0.5)
    if abs(tilt()[0] - 17.5) > 3.0 or abs(pos()[2] - here[2]) > 1.0:
        fail(f"half roll: {tilt()} deg, altitude {pos()[2]:.2f} m (held {here[2]:.2f})")
    print(f"roll stick at half: roll {tilt()[0]:.1f} deg", flush=True)
    # Half pitch forward: nose down by half the limit.
    pilot.sticks = (0.5, 0.0, 0.5, 0.0)
    await until("pitch at half stick", 10, lambda: abs(tilt()[1] + 17.5) < 3.0 and abs(tilt()[0]) < 3.0)
    print(f"pitch stick at half: pitch {tilt()[1]:.1f} deg", flush=True)
    # Throttle up: (0.6 - 0.1) / 0.9 of MPC_Z_VEL_MAX_UP (3 m/s).
    climb = (0.6 - 0.1) / 0.9 * 3.0
    pilot.sticks = (0.0, 0.0, 0.8, 0.0)
    await until("climb at the throttle's speed", 15, lambda: abs(-vel()[2] - climb) < 0.3)
    print(f"throttle: climbing {-vel()[2]:.2f} m/s for {climb:.2f}", flush=True)
    pilot.sticks = (0.0, 0.0, 0.5, 0.0)

    # Position control stops the drift.
    await drone.manual_control.start_position_control()
    await until("POSCTL", 5, lambda: latest.get("mode") == "POSCTL")
    await until("stopped in POSCTL", 30, lambda: math.hypot(*vel()) < 0.3)
    print("position control: stopped", flush=True)

    pilot.on = False
    await until("Return on manual-control loss", 10, lambda: latest.get("mode") == "RETURN_TO_LAUNCH")
    print("manual control lost: returning", flush=True)
    await mavsdk_disarmed(drone)
    print("landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 200)
