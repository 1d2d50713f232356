"""MAVSDK-Python classic (gRPC) Action.do_orbit, as MAVSDK's do_orbit example flies it: take
off, orbit a centre 15 m north of home at 10 m radius and 3 m/s facing the centre; once on the
circle, a whole turn stays within 0.5 m of the radius and goes round clockwise with the nose to
the centre; a second orbit counter-clockwise facing along the circle; then return and land.

usage: mavsdk_orbit.py UDP_PORT GRPC_PORT
"""
import asyncio
import math
import sys
import time

from mavsdk_grpc.action import OrbitYawBehavior

from common import fail, mavsdk_connected, mavsdk_disarmed, run_mavsdk

port, grpc_port = int(sys.argv[1]), int(sys.argv[2])
latest = {}
K = 1.0 / 111_320.0


async def watch(drone):
    async def position():
        async for x in drone.telemetry.position():
            latest["position"] = x

    async def heading():
        async for x in drone.telemetry.heading():
            latest["heading"] = x.heading_deg

    for f in (position, heading):
        asyncio.ensure_future(f())


def offset_from(center):
    """North and east of `center` (lat, lon), m."""
    p = latest["position"]
    return ((p.latitude_deg - center[0]) / K,
            (p.longitude_deg - center[1]) / K * math.cos(math.radians(center[0])))


async def one_turn(what, center, radius, clockwise, heading_of):
    """Waits until on the circle, then samples a whole turn: the radius within 0.5 m, the
    angle moving the right way, the heading as `heading_of(angle)` says (within 15 deg: the
    yaw setpoint turns with no yaw-rate feed-forward, so the heading lags it by rate / MC_YAW_P)."""
    deadline = time.time() + 30
    while True:
        n, e = offset_from(center)
        if abs(math.hypot(n, e) - radius) < 0.5:
            break
        if time.time() > deadline:
            fail(f"{what}: not on the circle within 30 s ({math.hypot(n, e):.2f} m from the centre)")
        await asyncio.sleep(0.02)
    # Settle onto the speed and the heading (a turn of up to 180 deg at 1 rad/s) first.
    await asyncio.sleep(2.0)
    last = None
    turned = 0.0
    worst = 0.0
    worst_heading = 0.0
    recent = []
    deadline = time.time() + 60
    while turned < 2 * math.pi:
        n, e = offset_from(center)
        worst = max(worst, abs(math.hypot(n, e) - radius))
        if worst > 0.5:
            fail(f"{what}: {math.hypot(n, e):.2f} m from the centre, radius {radius} m")
        a = math.atan2(e, n)
        if last is not None:
            step = (a - last + math.pi) % (2 * math.pi) - math.pi
            if (step < -1e-3) if clockwise else (step > 1e-3):
                fail(f"{what}: going round the wrong way ({step:.3f} rad)")
            turned += abs(step)
        last = a
        # The heading and the position reach this script as two telemetry streams, each read
        # by its own task: on a loaded machine one is a few hundred ms older than the other.
        # So the heading is held against the positions of the last 0.3 s, the closest one.
        now = time.time()
        recent.append((now, a))
        while recent[0][0] < now - 0.3:
            recent.pop(0)
        wants = [math.degrees(heading_of(b)) % 360 for _, b in recent]
        errs = [abs((latest["heading"] - w + 180) % 360 - 180) for w in wants]
        err = min(errs)
        want = wants[errs.index(err)]
        worst_heading = max(worst_heading, err)
        if err > 15:
            fail(f"{what}: heading {latest['heading']:.1f}, expected {want:.1f}")
        if time.time() > deadline:
            fail(f"{what}: a turn took over 60 s ({turned:.2f} rad)")
        await asyncio.sleep(0.02)
    print(f"{what}: one turn, radius error worst {worst:.3f} m, heading error worst {worst_heading:.1f} deg",
          flush=True)


async def main():
    drone = await mavsdk_connected(port, grpc_port)
    await watch(drone)
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
            break
    async for home in drone.telemetry.home():
        break
    await drone.action.set_takeoff_altitude(5.0)
    await drone.action.arm()
    await drone.action.takeoff()
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 4.5:
            break
    await asyncio.sleep(1.0)
    center = (home.latitude_deg + 15.0 * K, home.longitude_deg)
    alt = home.absolute_altitude_m + 6.0

    await drone.action.do_orbit(10.0, 3.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                center[0], center[1], alt)
    await one_turn("clockwise, facing the centre", center, 10.0, True, lambda a: a + math.pi)

    await drone.action.do_orbit(-6.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TANGENT_TO_CIRCLE,
                                center[0], center[1], alt)
    await one_turn("counter-clockwise, facing along the circle", center, 6.0, False,
                   lambda a: a - math.pi / 2)

    # An orbit the vehicle cannot fly is refused, the orbit goes on.
    try:
        await drone.action.do_orbit(0.2, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                    center[0], center[1], alt)
        fail("a 0.2 m orbit was accepted")
    except Exception as e:
        print("0.2 m radius refused:", e, flush=True)

    await drone.action.return_to_launch()
    await mavsdk_disarmed(drone)
    print("returned, landed and disarmed", flush=True)
    print("OK")


run_mavsdk(main, 200)
