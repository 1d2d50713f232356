"""Robustness of the vehicle's mission and command services against a misbehaving or lossy
ground link, with pymavlink (MISSION_ITEM_INT protocol).

usage: robustness.py CASE PORT
  unsupported  a mission item with command 31000 -> MAV_MISSION_UNSUPPORTED, old plan kept
  abandoned    COUNT 5, two items, then silence -> ACK OPERATION_CANCELLED/STATUSTEXT, old plan kept
  nospace      MISSION_COUNT above capacity -> MAV_MISSION_NO_SPACE, old plan kept
  badcoords    NaN latitude, lat 95, lon 200 -> MAV_MISSION_INVALID_PARAM5_X/6_Y + STATUSTEXT naming the item
  lossy        20-item upload through a relay dropping 20 % of datagrams each way (seeded)
  garbage      corrupt/unknown/truncated frames at the vehicle during a hover; prints what was sent
  unknowncmd   COMMAND_LONG 31999 -> COMMAND_ACK UNSUPPORTED naming 31999
"""
import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 dialect: STATUSTEXT chunk ids, mission_type fields

import math
import random
import socket
import struct
import sys
import threading
import time

from pymavlink import mavutil

from common import command, connect, fail, free_port, recv, wait_armable, wait_disarmed

ml = mavutil.mavlink
case, port = sys.argv[1], int(sys.argv[2])
LAT0, LON0 = 47.397742, 8.545594
K = 1.0 / 111_320.0
KL = K / math.cos(math.radians(LAT0))
MISSION = ml.MAV_MISSION_TYPE_MISSION


def wp(seq, n, e, alt=5.0, cmd=ml.MAV_CMD_NAV_WAYPOINT, lat=None, lon=None):
    """(seq, frame, command, p1..p4, x, y, z) of a MISSION_ITEM_INT, frame 6 (relative alt)."""
    x = int(round((LAT0 + n * K if lat is None else lat) * 1e7))
    y = int(round((LON0 + e * KL if lon is None else lon) * 1e7))
    return (seq, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0.0, 1.0, 0.0, float("nan"), x, y, alt)


def send_item(m, it):
    seq, frame, cmd, p1, p2, p3, p4, x, y, z = it
    m.mav.mission_item_int_send(1, 1, seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, MISSION)


def upload(m, items, timeout=10.0, resend=False, stop_after=None):
    """Uploads `items`; returns the MISSION_ACK type, or None on timeout. With `resend`, re-sends
    COUNT when the vehicle stays silent and the last item when the final ACK is missing (lossy
    links). With `stop_after`, answers that many requests and then goes silent."""
    m.mav.mission_count_send(1, 1, len(items), MISSION)
    deadline = time.time() + timeout
    answered, last_heard, sent_last = set(), time.time(), None
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.1)
        if msg is None:
            if resend and sent_last is not None and time.time() - sent_last > 0.5:
                send_item(m, items[-1])
                sent_last = time.time()
            elif resend and not answered and time.time() - last_heard > 1.0:
                m.mav.mission_count_send(1, 1, len(items), MISSION)
                last_heard = time.time()
            continue
        if msg.get_srcSystem() != 1 or getattr(msg, "mission_type", 0) != MISSION:
            continue
        last_heard = time.time()
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        if stop_after is not None and len(answered) >= stop_after and msg.seq not in answered:
            continue  # silent from here on
        if msg.seq >= len(items):
            fail(f"vehicle requested item {msg.seq} of {len(items)}")
        send_item(m, items[msg.seq])
        answered.add(msg.seq)
        if msg.seq == len(items) - 1:
            sent_last = time.time()
    return None


def download(m, retries=20, per_try=0.5):
    """Downloads the mission with MISSION_REQUEST_INT, retrying each step."""
    def ask(send, type_, cond):
        for _ in range(retries):
            send()
            got = recv(m, type_, per_try, cond)
            if got is not None:
                return got
        fail(f"no {type_} after {retries} tries")

    count = ask(lambda: m.mav.mission_request_list_send(1, 1, MISSION), "MISSION_COUNT",
                lambda c: getattr(c, "mission_type", 0) == MISSION).count
    out = []
    for seq in range(count):
        it = ask(lambda: m.mav.mission_request_int_send(1, 1, seq, MISSION), "MISSION_ITEM_INT",
                 lambda i: i.seq == seq and getattr(i, "mission_type", 0) == MISSION)
        out.append((it.seq, it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z))
    m.mav.mission_ack_send(1, 1, ml.MAV_MISSION_ACCEPTED, MISSION)
    return out


def same(a, b):
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            if isinstance(u, float) and math.isnan(u):
                if not (isinstance(v, float) and math.isnan(v)):
                    return False
            elif abs(u - v) > 1e-3:
                return False
    return True


def expect_plan(m, want, what):
    got = download(m)
    if not same(got, want):
        fail(f"{what}: stored plan changed:\n want {want}\n got  {got}")
    print(f"{what}: stored plan identical ({len(got)} items)", flush=True)


def ack_name(t):
    return ml.enums["MAV_MISSION_RESULT"][t].name if t in ml.enums["MAV_MISSION_RESULT"] else str(t)


def baseline(m):
    """Uploads and checks a 3-waypoint plan: the 'previous plan' of the cases."""
    old = [wp(0, 10, 0), wp(1, 10, 10), wp(2, 0, 10)]
    r = upload(m, old)
    if r != ml.MAV_MISSION_ACCEPTED:
        fail(f"baseline upload: {ack_name(r) if r is not None else 'timeout'}")
    expect_plan(m, old, "baseline")
    return old


def statustexts(m, timeout, cond=lambda t: True):
    """STATUSTEXTs for `timeout` s, chunks (same non-zero id) joined; stops at the first text
    that satisfies `cond`."""
    seen, chunks, deadline = [], {}, time.time() + timeout
    while time.time() < deadline:
        s = recv(m, "STATUSTEXT", deadline - time.time())
        if s is None:
            continue
        sid = getattr(s, "id", 0)
        if sid:
            chunks[sid] = chunks.get(sid, "") + s.text
            if len(s.text) == 50:
                continue  # more chunks follow
            text = chunks.pop(sid)
        else:
            text = s.text
        seen.append(text)
        if cond(text):
            return seen, text
    return seen, None


def case_unsupported(m):
    old = baseline(m)
    items = [wp(0, 5, 0), wp(1, 5, 5), wp(2, 0, 0, cmd=31000)]
    r = upload(m, items)
    print("ACK", ack_name(r) if r is not None else None, flush=True)
    if r != ml.MAV_MISSION_UNSUPPORTED:
        fail(f"command 31000: expected MAV_MISSION_UNSUPPORTED, got {ack_name(r) if r is not None else 'no ACK'}")
    expect_plan(m, old, "after UNSUPPORTED")


def case_abandoned(m):
    old = baseline(m)
    items = [wp(i, i, 0) for i in range(5)]
    t0 = time.time()
    r = upload(m, items, timeout=3.0, stop_after=2)
    took = time.time() - t0
    seen, _ = statustexts(m, 0.5)
    print("ACK", ack_name(r) if r is not None else None, f"after {took:.2f} s; STATUSTEXT {seen}", flush=True)
    if r != ml.MAV_MISSION_OPERATION_CANCELLED and not any("timed out" in t for t in seen):
        fail(f"abandoned upload: no OPERATION_CANCELLED within 3 s (got {r}) nor a STATUSTEXT: {seen}")
    expect_plan(m, old, "after abandoned upload")


def case_nospace(m):
    old = baseline(m)
    m.mav.mission_count_send(1, 1, 2001, MISSION)
    ack = recv(m, "MISSION_ACK", 3, lambda a: a.get_srcSystem() == 1)
    print("ACK", ack, flush=True)
    if ack is None or ack.type != ml.MAV_MISSION_NO_SPACE:
        fail(f"COUNT 2001: expected MAV_MISSION_NO_SPACE, got {ack}")
    # Nor must the vehicle start requesting items.
    req = recv(m, "MISSION_REQUEST_INT", 0.5)
    if req is not None:
        fail(f"vehicle requested items after NO_SPACE: {req}")
    expect_plan(m, old, "after NO_SPACE")


def case_badcoords(m):
    old = baseline(m)
    # NaN latitude needs the float MISSION_ITEM (MISSION_ITEM_INT coordinates are integers).
    m.mav.mission_count_send(1, 1, 3, MISSION)
    want = {0: "ok", 1: "nan"}
    deadline, ack = time.time() + 5, None
    while time.time() < deadline and ack is None:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.2)
        if msg is None or msg.get_srcSystem() != 1:
            continue
        if msg.get_type() == "MISSION_ACK":
            ack = msg
            break
        lat = LAT0 if msg.seq != 1 else float("nan")
        m.mav.mission_item_send(1, 1, msg.seq, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT, ml.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                0, 1, 0, float("nan"), lat, LON0, 5.0, MISSION)
    seen, named = statustexts(m, 1.0, lambda t: "item 1" in t)
    print("NaN latitude: ACK", ack, "STATUSTEXT", seen, flush=True)
    if ack is None or ack.type != ml.MAV_MISSION_INVALID_PARAM5_X:
        fail(f"NaN latitude: expected MAV_MISSION_INVALID_PARAM5_X, got {ack}")
    if named is None:
        fail(f"NaN latitude: no STATUSTEXT naming item 1: {seen}")
    for what, bad, expected, item_no in [
        ("latitude 95", wp(1, 0, 0, lat=95.0), ml.MAV_MISSION_INVALID_PARAM5_X, 1),
        ("longitude 200", wp(2, 0, 0, lon=200.0), ml.MAV_MISSION_INVALID_PARAM6_Y, 2),
    ]:
        items = [wp(0, 5, 0), wp(1, 5, 5), wp(2, 0, 5)]
        items[bad[0]] = bad
        r = upload(m, items)
        seen, named = statustexts(m, 1.0, lambda t, n=item_no: f"item {n}" in t)
        print(what, "ACK", ack_name(r) if r is not None else None, "STATUSTEXT", seen, flush=True)
        if r != expected:
            fail(f"{what}: expected {ack_name(expected)}, got {ack_name(r) if r is not None else 'no ACK'}")
        if named is None:
            fail(f"{what}: no STATUSTEXT naming item {item_no}: {seen}")
    expect_plan(m, old, "after invalid coordinates")


class LossyRelay:
    """Relays datagrams between the vehicle (which sends to `vehicle_port`) and a client
    listening on `client_port`, dropping `loss` of them each way with seeded generators."""

    def __init__(self, vehicle_port, client_port, loss, seed):
        self.v = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.v.bind(("127.0.0.1", vehicle_port))
        self.c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.c.bind(("127.0.0.1", 0))
        self.client = ("127.0.0.1", client_port)
        self.vehicle = None
        self.loss = loss
        self.stats = {"up": [0, 0], "down": [0, 0]}  # [forwarded, dropped]
        for sock, rng, name in [(self.v, random.Random(seed), "down"), (self.c, random.Random(seed + 1), "up")]:
            sock.settimeout(0.2)
            threading.Thread(target=self.run, args=(sock, rng, name), daemon=True).start()

    def run(self, sock, rng, name):
        while True:
            try:
                data, frm = sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if name == "down":
                self.vehicle = frm
            if rng.random() < self.loss:
                self.stats[name][1] += 1
                continue
            self.stats[name][0] += 1
            try:
                if name == "down":
                    self.c.sendto(data, self.client)
                elif self.vehicle is not None:
                    self.v.sendto(data, self.vehicle)
            except OSError:
                pass


def case_lossy(_m_unused):
    pass


def main_lossy():
    client_port = free_port()
    relay = LossyRelay(port, client_port, 0.2, seed=20240613)
    m = connect(client_port, timeout=20)
    old = [wp(0, 10, 0), wp(1, 10, 10), wp(2, 0, 10)]
    r = None
    for attempt in range(5):  # the baseline goes through the lossy link as well
        r = upload(m, old, timeout=15, resend=True)
        if r == ml.MAV_MISSION_ACCEPTED:
            break
    if r != ml.MAV_MISSION_ACCEPTED:
        fail(f"baseline through the lossy link: {r}")
    expect_plan(m, old, "baseline (lossy)")
    new = [wp(i, 3 * (i % 5), 3 * (i // 5), alt=5.0 + i * 0.25) for i in range(20)]
    t0 = time.time()
    r = upload(m, new, timeout=30, resend=True)
    took = time.time() - t0
    print(f"20-item upload through 20 % loss: {ack_name(r) if r is not None else 'timeout'} in {took:.2f} s; "
          f"relay forwarded/dropped {relay.stats}", flush=True)
    got = download(m, retries=40)
    if r == ml.MAV_MISSION_ACCEPTED:
        if not same(got, new):
            fail(f"ACCEPTED but the stored plan differs:\n want {new}\n got  {got}")
        print("stored plan is the new one, identical", flush=True)
    else:
        if not (same(got, old) or same(got, new)):
            fail(f"failed upload ({r}) left neither the old nor the new plan: {got}")
        print("upload failed cleanly; stored plan is", "new" if same(got, new) else "old", flush=True)
    print("OK")


def case_unknowncmd(m):
    m.mav.command_long_send(1, 1, 31999, 0, 1, 2, 3, 4, 5, 6, 7)
    ack = recv(m, "COMMAND_ACK", 1.0, lambda a: a.get_srcSystem() == 1 and a.command == 31999)
    print("ACK", ack, flush=True)
    if ack is None:
        fail("no COMMAND_ACK naming command 31999 within 1 s")
    if ack.result != ml.MAV_RESULT_UNSUPPORTED:
        fail(f"COMMAND_ACK result {ack.result}, expected UNSUPPORTED ({ml.MAV_RESULT_UNSUPPORTED})")
    if ack.get_srcComponent() != 1:
        fail(f"COMMAND_ACK from component {ack.get_srcComponent()}")
    # The vehicle still answers known commands afterwards.
    if command(m, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION) != ml.MAV_RESULT_ACCEPTED:
        fail("REQUEST_MESSAGE refused after the unknown command")


def garbage_frames(rng, vehicle_seen_seq):
    """Yields (kind, bytes) of malformed traffic."""
    enc = ml.MAVLink(None, srcSystem=200, srcComponent=1)
    enc.robust_parsing = True
    hb = ml.MAVLink_heartbeat_message(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(enc)
    # MAVLink 2 frame: flip a payload byte so the CRC no longer matches.
    bad = bytearray(hb)
    bad[12] ^= 0x5A
    yield "bad_crc", bytes(bad)
    # A frame cut short.
    yield "truncated", hb[: len(hb) // 2]
    # An unknown message id (0x00ABCD) with a junk CRC.
    body = bytes([0xFD, 4, 0, 0, vehicle_seen_seq & 0xFF, 200, 1, 0xCD, 0xAB, 0x00]) + b"\x01\x02\x03\x04"
    yield "unknown_id", body + b"\x55\xAA"
    # Noise without a start byte.
    yield "junk", bytes(rng.randrange(0, 0xFD) for _ in range(rng.randrange(1, 64)))
    # A valid CRC whose payload cannot be decoded: HEARTBEAT with an unknown MAV_TYPE value.
    yield "undecodable", ml.MAVLink_heartbeat_message(250, 250, 0, 0, 0, 3).pack(enc)


def main_garbage():
    # A loss-free relay in front of the client learns the vehicle's address from the source of
    # its first datagram (the vehicle receives on the socket it sends from).
    client_port = free_port()
    relay = LossyRelay(port, client_port, 0.0, seed=1)
    m = connect(client_port)
    vehicle = relay.vehicle
    print("vehicle sends from", vehicle, flush=True)
    wait_armable(m)
    if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
        fail("arming refused")
    # Altitude NaN: MIS_TAKEOFF_ALT above home.
    r = command(m, ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))
    if r != ml.MAV_RESULT_ACCEPTED:
        fail(f"takeoff refused: {r}")
    p = recv(m, "GLOBAL_POSITION_INT", 40, lambda p: p.relative_alt > 2000)
    if p is None:
        fail("did not climb to 2 m")
    time.sleep(1.5)
    p = recv(m, "GLOBAL_POSITION_INT", 2)
    hover = p.relative_alt / 1000.0
    print(f"hovering at {hover:.2f} m", flush=True)
    m.recv_match(blocking=False)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = random.Random(7)
    sent = {}
    hb_count, alts = 0, []
    t_end = time.time() + 4.0
    while time.time() < t_end:
        for kind, data in garbage_frames(rng, rng.randrange(256)):
            raw.sendto(data, vehicle)
            sent[kind] = sent.get(kind, 0) + 1
        # Several bad frames in one datagram, then a lone header byte.
        raw.sendto(b"".join(d for _, d in garbage_frames(rng, 0)), vehicle)
        sent["mixed_datagrams"] = sent.get("mixed_datagrams", 0) + 1
        raw.sendto(b"\xfd", vehicle)
        sent["lone_stx"] = sent.get("lone_stx", 0) + 1
        deadline = time.time() + 0.02
        while time.time() < deadline:
            msg = m.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.01)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
                hb_count += 1
            elif msg.get_type() == "GLOBAL_POSITION_INT":
                alts.append(msg.relative_alt / 1000.0)
    sent["undecodable"] = sent["undecodable"] + sent["mixed_datagrams"]
    print("sent", " ".join(f"{k}={v}" for k, v in sorted(sent.items())), flush=True)
    print(f"during 4 s of garbage: {hb_count} HEARTBEATs, altitude {min(alts):.2f}..{max(alts):.2f} m "
          f"({len(alts)} samples)" if alts else "no altitude samples", flush=True)
    if hb_count < 3:
        fail(f"only {hb_count} HEARTBEATs during 4 s of garbage")
    if not alts or min(alts) < hover - 0.7 or max(alts) > hover + 0.7:
        fail(f"altitude did not hold at {hover:.2f} m: {min(alts) if alts else None}..{max(alts) if alts else None}")
    if command(m, ml.MAV_CMD_NAV_LAND) != ml.MAV_RESULT_ACCEPTED:
        fail("LAND refused after the garbage")
    wait_disarmed(m, 60)
    print("landed and disarmed", flush=True)
    print("OK")


def case_prearm(m):
    """Arming before the estimator is ready: DENIED with a STATUSTEXT saying why."""
    m.mav.command_long_send(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", 3, lambda a: a.command == ml.MAV_CMD_COMPONENT_ARM_DISARM)
    if ack is None or ack.result not in (ml.MAV_RESULT_DENIED, ml.MAV_RESULT_TEMPORARILY_REJECTED):
        fail(f"arming right after boot was not refused: {ack}")
    seen, text = statustexts(m, 3, lambda t: "Arming denied" in t)
    if text is None:
        fail(f"no STATUSTEXT giving the reason; saw {seen}")
    print("refused:", text, flush=True)
    wait_armable(m)
    if command(m, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED:
        fail("arming refused once ready")
    # Armed on the ground without a take-off: auto-disarm (COM_DISARM_PRFLT).
    wait_disarmed(m, 30)
    print("armed when ready, auto-disarmed without take-off", flush=True)


def case_store(m):
    """Uploads a plan and sets a parameter (checked after a restart by `restored`)."""
    baseline(m)
    m.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 3.5, ml.MAV_PARAM_TYPE_REAL32)
    p = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == "MPC_XY_CRUISE")
    if p is None or abs(p.param_value - 3.5) > 1e-6:
        fail(f"param set: {p}")
    time.sleep(0.5)


def case_restored(m):
    """After a restart with the same data directory: the plan and the parameter are back."""
    expect_plan(m, [wp(0, 10, 0), wp(1, 10, 10), wp(2, 0, 10)], "after restart")
    m.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    p = recv(m, "PARAM_VALUE", 3, lambda p: p.param_id == "MPC_XY_CRUISE")
    if p is None or abs(p.param_value - 3.5) > 1e-6:
        fail(f"parameter not restored: {p}")
    print("parameter restored", p.param_value, flush=True)


if case == "lossy":
    main_lossy()
elif case == "garbage":
    main_garbage()
else:
    fn = globals().get(f"case_{case}")
    if fn is None:
        fail(f"unknown case {case!r}")
    conn = connect(port)
    fn(conn)
    print("OK")
