"""pymavlink around fence exclusion zones: a FENCE plan with an exclusion circle across the
mission's first straight leg and an exclusion polygon across its second, a mission with a
waypoint inside the circle refused at upload (MISSION_ACK error, STATUSTEXT naming the item),
then take-off, two waypoints and a landing flown with every GLOBAL_POSITION_INT checked against
the zones with the client's own geometry (the body radius counted), every item reached once,
and the closest approach to each zone printed.

usage: fence_exclusion.py PORT BODY_RADIUS_M [--planning-off] [--log-checked]

--planning-off sets PLN_ENABLE 0 before the flight: the legs are flown straight through the
zones, and the check must fail saying which zone was entered (the test of the checker).
--log-checked: the caller also checks the true path in the flight log against the zones (printed
as a ZONES line), so two reported positions too far apart to vouch for the way between them (the
streams run on the wall clock: a busy machine stalls them while simulated time runs on) are
reported, not a failure.
"""
import json
import math
import sys
import time

from pymavlink import mavutil

from common import command, connect, fail, home_position, recv, upload_items, wait_armable

port, body = int(sys.argv[1]), float(sys.argv[2])
planning_off = "--planning-off" in sys.argv[3:]
# The caller checks the flight log's true path against the zones too (every physics sample the
# log keeps): a stretch between two reported positions too long to vouch for is then left to it.
log_checked = "--log-checked" in sys.argv[3:]
ml = mavutil.mavlink
t0 = time.time()
m = connect(port)
wait_armable(m)

home = home_position(m)
lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7

# Flat earth about home on the WGS84 ellipsoid (radii of curvature at home's latitude): good to
# millimetres over the 100 m this flight spans.
E2 = 1 / 298.257223563 * (2 - 1 / 298.257223563)
_w = math.sqrt(1 - E2 * math.sin(math.radians(lat0)) ** 2)
M_PER_RAD_N = 6378137.0 * (1 - E2) / _w ** 3
M_PER_RAD_E = 6378137.0 / _w * math.cos(math.radians(lat0))


def geo(n, e):
    """(lat, lon) in degrees of the point N m north and E m east of home."""
    return lat0 + math.degrees(n / M_PER_RAD_N), lon0 + math.degrees(e / M_PER_RAD_E)


def ne(lat, lon):
    return math.radians(lat - lat0) * M_PER_RAD_N, math.radians(lon - lon0) * M_PER_RAD_E


# The mission's legs: take-off above home, 50 m north, then 50 m east, land there.
WP1, WP2 = (50.0, 0.0), (50.0, 50.0)
# A 15 m circle centred on the first leg's midpoint, and an irregular pentagon across the
# second leg (given by its vertices' lat/lon; the checks below use only those).
circle_c, circle_r = geo(25.0, 0.0), 15.0
pentagon = [geo(n, e) for n, e in [(58.0, 20.0), (61.0, 28.0), (53.0, 33.0), (42.0, 29.0), (44.0, 21.0)]]

# For the caller's check of the true path in the flight log: the zones as uploaded (lat/lon).
print("ZONES " + json.dumps({"home": [lat0, lon0], "circle": {"center": list(circle_c), "radius_m": circle_r},
                             "polygon": [list(v) for v in pentagon]}), flush=True)


def in_polygon(p, poly):
    inside = False
    for (an, ae), (bn, be) in zip(poly, poly[1:] + poly[:1]):
        if (ae > p[1]) != (be > p[1]) and p[0] < an + (p[1] - ae) * (bn - an) / (be - ae):
            inside = not inside
    return inside


def seg_dist(p, a, b):
    ab = (b[0] - a[0], b[1] - a[1])
    t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / (ab[0] ** 2 + ab[1] ** 2)
    t = min(1.0, max(0.0, t))
    return math.hypot(p[0] - a[0] - t * ab[0], p[1] - a[1] - t * ab[1])


def clearance_circle(p):
    """Signed distance from P (north, east) to the circle's edge, m (negative inside)."""
    c = ne(*circle_c)
    return math.hypot(p[0] - c[0], p[1] - c[1]) - circle_r


def clearance_polygon(p):
    poly = [ne(*v) for v in pentagon]
    d = min(seg_dist(p, a, b) for a, b in zip(poly, poly[1:] + poly[:1]))
    return -d if in_polygon(p, poly) else d


def between(p0, v0, p1, v1, dt):
    """Points on the cubic Hermite curve from P0 to P1 (north, east) with velocities V0 and V1,
    DT s apart: the way from one reported position to the next, past P0, at most 10 cm apart."""
    n = max(1, math.ceil(math.dist(p0, p1) / 0.1))
    out = []
    for k in range(1, n + 1):
        s = k / n
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        out.append(tuple(h00 * a + h10 * dt * va + h01 * b + h11 * dt * vb for a, va, b, vb in zip(p0, v0, p1, v1)))
    return out


def upload(items, mission_type, what):
    """The MISSION_ACK's result and, for a refusal, the STATUSTEXTs saying why."""
    return upload_items(m, [i[1:] for i in items], mission_type, what)


F, G = ml.MAV_MISSION_TYPE_FENCE, ml.MAV_MISSION_TYPE_MISSION
fence = [(0, ml.MAV_FRAME_GLOBAL, ml.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, (circle_r, 0, 0, 0), *circle_c, 0)]
for lat, lon in pentagon:
    fence.append((len(fence), ml.MAV_FRAME_GLOBAL, ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                  (len(pentagon), 0, 0, 0), lat, lon, 0))
r, _ = upload(fence, F, "fence")
if r != ml.MAV_MISSION_ACCEPTED:
    fail(f"fence upload refused: MISSION_ACK type {r}")
print(f"fence uploaded: exclusion circle r {circle_r} m at 25 m north, pentagon across 50 m north", flush=True)

REL = ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
takeoff = (0, REL, ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan), lat0, lon0, 5.0)


def wp(seq, n, e):
    return (seq, REL, ml.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, math.nan), *geo(n, e), 5.0)


# A waypoint inside the circle has no way to it: refused, naming the item; nothing stored.
bad = [takeoff, wp(1, *WP1), wp(2, 25.0, 3.0)]
r, said = upload(bad, G, "mission with a waypoint inside the circle")
if r == ml.MAV_MISSION_ACCEPTED:
    fail("a mission with item 2 inside the exclusion circle was accepted")
# Refused at upload either way: as outside the geofence (the feasibility check, PX4's) or,
# with the feasibility check passed, as having no way around the zones.
if not any("item 2" in t and ("no way around" in t or "geofence" in t) for t in said):
    fail(f"the refusal (MISSION_ACK type {r}) did not name item 2: STATUSTEXT {said}")
print(f"refused: MISSION_ACK type {r}, {[t for t in said if 'item 2' in t][0]!r}", flush=True)

mission = [takeoff, wp(1, *WP1), wp(2, *WP2), (3, REL, ml.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan), *geo(*WP2), 0.0)]
r, _ = upload(mission, G, "mission")
if r != ml.MAV_MISSION_ACCEPTED:
    fail(f"mission upload refused: MISSION_ACK type {r}")
print("mission uploaded:", len(mission), "items", flush=True)

if planning_off:
    m.mav.param_set_send(1, 1, b"PLN_ENABLE", 0, ml.MAV_PARAM_TYPE_INT32)
    echo = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == "PLN_ENABLE")
    if echo is None or echo.param_value != 0:
        fail(f"PLN_ENABLE 0 not echoed: {echo}")
    print("planning off (PLN_ENABLE 0)", flush=True)

# Every position the vehicle reports, at 50 Hz of wall time (the streams run on the wall clock).
if command(m, ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20_000) != ml.MAV_RESULT_ACCEPTED:
    fail("SET_MESSAGE_INTERVAL GLOBAL_POSITION_INT refused")
if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
    fail("arming refused")
if command(m, ml.MAV_CMD_MISSION_START, 0, 0) != ml.MAV_RESULT_ACCEPTED:
    fail("MISSION_START refused")

closest = {"circle": math.inf, "pentagon": math.inf}
clearance = {"circle": clearance_circle, "pentagon": clearance_polygon}
where = {}
reached, texts_seen, samples, prev = [], [], 0, None
max_off_leg1 = 0.0
biggest_gap = (0.0, 0.0, 0.0)
MAX_CURVE_S = 1.0
unvouched = []
armed_seen, complete = False, False
deadline = time.time() + 60
while True:
    if time.time() > deadline:
        fail(f"not landed and disarmed in 60 s: reached {reached}, {samples} positions")
    msg = m.recv_match(type=["GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT",
                             "STATUSTEXT"], blocking=True, timeout=1)
    if msg is None:
        continue
    t = msg.get_type()
    if t == "GLOBAL_POSITION_INT" and msg.get_srcSystem() == 1:
        p, v = ne(msg.lat * 1e-7, msg.lon * 1e-7), (msg.vx * 0.01, msg.vy * 0.01)
        t_s = msg.time_boot_ms * 1e-3
        samples += 1
        # The sample and the way from the one before, every 10 cm or so (the vehicle's cubic
        # through both positions and velocities, not the chord, which cuts into a zone the
        # vehicle flies around): nothing slips between two samples. They come every 0.2 s of
        # flight or so, but the streams run on the wall clock, and when the simulator catches
        # up after a stall (a busy machine) two samples may be seconds apart: over more than
        # MAX_CURVE_S of flight a cubic through the ends is no evidence either way (a 6.3 s,
        # 19 m stretch around the circle's arc cut 0.3 m into it on a loaded CI machine while
        # the vehicle kept 0.7 m out), so only the sample itself is checked there, and the
        # stretch is counted (and more than 20 m between two samples still fails below).
        long_gap = prev is not None and t_s - prev_t > MAX_CURVE_S
        if long_gap:
            unvouched.append((round(t_s - prev_t, 2), round(math.dist(p, prev), 1)))
        pts = [p] if prev is None or long_gap else between(prev, prev_v, p, v, t_s - prev_t)
        for name, f in clearance.items():
            for q in pts:
                d = f(q) - body
                if d < closest[name]:
                    gap = (0.0, 0.0) if prev is None else (math.dist(p, prev), t_s - prev_t)
                    closest[name], where[name] = d, (q, t_s, gap)
        if min(closest.values()) < 0:
            name = min(closest, key=closest.get)
            (n, e), ts, (gap_m, gap_s) = where[name]
            fail(f"the vehicle entered the exclusion {name}: body {-closest[name]:.2f} m inside "
                 f"at {n:.1f} m north, {e:.1f} m east (t = {ts:.1f} s; body radius {body} m; "
                 f"{gap_m:.2f} m and {gap_s:.2f} s from the position before)")
        if reached == [0] and abs(p[1]) > abs(max_off_leg1):
            max_off_leg1 = p[1]
        if prev is not None and math.dist(p, prev) > biggest_gap[0]:
            biggest_gap = (math.dist(p, prev), t_s - prev_t, t_s)
        prev, prev_v, prev_t = p, v, t_s
    elif t == "MISSION_ITEM_REACHED":
        reached.append(msg.seq)
    elif t == "MISSION_CURRENT" and msg.mission_state == ml.MISSION_STATE_COMPLETE and armed_seen:
        complete = True
    elif t == "STATUSTEXT":
        texts_seen.append(msg.text)
    elif t == "HEARTBEAT" and msg.get_srcSystem() == 1:
        armed = msg.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
        armed_seen |= bool(armed)
        if armed_seen and not armed:
            break
print(f"landed and disarmed: {samples} positions, reached {reached}; farthest apart: {biggest_gap[0]:.2f} m, "
      f"{biggest_gap[1]:.2f} s (at t = {biggest_gap[2]:.1f} s); stretches over {MAX_CURVE_S} s between "
      f"samples (only their ends checked, s and m): {unvouched}", flush=True)
for name in closest:
    (n, e), ts, _ = where[name]
    print(f"closest approach to the exclusion {name}: {closest[name]:.2f} m beyond the body radius "
          f"({closest[name] + body:.2f} m from the centre of the vehicle) at {n:.1f} m north, {e:.1f} m east, "
          f"t = {ts:.1f} s", flush=True)
if biggest_gap[0] > 20 and log_checked:
    print(f"two positions {biggest_gap[0]:.1f} m apart (t = {biggest_gap[2]:.1f} s): left to the flight log's "
          "true path", flush=True)
elif biggest_gap[0] > 20:
    fail(f"two positions {biggest_gap[0]:.1f} m apart (t = {biggest_gap[2]:.1f} s): "
         "too far apart to vouch for the way between them")
# The route the autopilot flew around the circle: off the straight leg by about its radius.
print(f"largest east offset on the first leg: {max_off_leg1:.1f} m (the straight leg: 0)", flush=True)
if abs(max_off_leg1) < circle_r:
    fail(f"the first leg kept within {abs(max_off_leg1):.1f} m of the straight line: not around the circle")
if reached != list(range(len(mission))):
    fail(f"MISSION_ITEM_REACHED {reached}, expected each of 0..{len(mission) - 1} once")
if not complete:
    fail("MISSION_CURRENT never said the mission was complete")
if any("fence" in s.lower() or "no way" in s for s in texts_seen):
    fail(f"the vehicle said: {texts_seen}")
print(f"STATUSTEXT in flight: {texts_seen}", flush=True)
print(f"{time.time() - t0:.1f} s", flush=True)
print("OK")
