"""Shared helpers for the ground-station client tests (run by tests/tests/gcs*.rs).

Every wait has a timeout; a failed expectation raises with what was seen.
"""
import os
import socket
import sys
import time

from pymavlink import mavutil

PREARM = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK


def fail(msg):
    """Prints why and exits at once with status 1: from inside a MAVSDK script's event loop too,
    where SystemExit would wait for mavsdk_server's gRPC threads and hang the client."""
    print(f"FAIL: {msg}", flush=True)
    sys.stderr.flush()
    os._exit(1)


def connect(port, timeout=15):
    """Listens on udp PORT (the vehicle sends there, as PX4 SITL does to 14550)."""
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    hb = m.wait_heartbeat(timeout=timeout)
    if hb is None:
        fail(f"no HEARTBEAT on udp port {port} within {timeout} s")
    return m


def free_port(kind=socket.SOCK_DGRAM):
    """A port on 127.0.0.1 free right now (udp, or tcp with SOCK_STREAM)."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def recv(m, type_, timeout, cond=lambda msg: True):
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type=type_, blocking=True, timeout=max(0.01, deadline - time.time()))
        if msg is not None and cond(msg):
            return msg
    return None


def statustext(m, timeout, cond=lambda text: True):
    """The next whole STATUSTEXT (chunks with one id joined, MAVLink 2's statustext_long way)
    whose text satisfies `cond`, or None after `timeout` seconds."""
    deadline = time.time() + timeout
    parts = {}
    while time.time() < deadline:
        s = m.recv_match(type="STATUSTEXT", blocking=True, timeout=max(0.0, deadline - time.time()))
        if s is None:
            break
        if s.get_srcSystem() != 1:
            continue
        sid = getattr(s, "id", 0)
        parts.setdefault(sid, []).append(s.text)
        # A chunk shorter than the 50-character field ends its text (an id of 0 is unchunked).
        if sid == 0 or len(s.text) < 50:
            text = "".join(parts.pop(sid))
            if cond(text):
                return text
    return None


def wait_armable(m, timeout=60):
    s = recv(m, "SYS_STATUS", timeout, lambda s: s.onboard_control_sensors_health & PREARM)
    if s is None:
        fail(f"vehicle not armable within {timeout} s")


def command(m, cmd, *params, timeout=3):
    """COMMAND_LONG to system 1 component 1; returns the COMMAND_ACK result."""
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = recv(m, "COMMAND_ACK", timeout, lambda a: a.command == cmd)
    if ack is None:
        fail(f"no COMMAND_ACK for command {cmd} within {timeout} s")
    return ack.result


def home_position(m):
    """HOME_POSITION asked for with REQUEST_MESSAGE; fails when refused or not sent."""
    ml = mavutil.mavlink
    if command(m, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_HOME_POSITION) != ml.MAV_RESULT_ACCEPTED:
        fail("REQUEST_MESSAGE HOME_POSITION refused")
    home = recv(m, "HOME_POSITION", 3)
    if home is None:
        fail("no HOME_POSITION")
    return home


def wait_disarmed(m, timeout):
    hb = recv(m, "HEARTBEAT", timeout,
              lambda h: h.get_srcSystem() == 1 and not h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    if hb is None:
        fail(f"not disarmed within {timeout} s")


async def mavsdk_connected(port, grpc_port):
    """A MAVSDK-Python classic (gRPC) System on udp PORT, its mavsdk_server on GRPC_PORT, once
    connected."""
    from mavsdk_grpc import System
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{port}")
    async for s in drone.core.connection_state():
        if s.is_connected:
            break
    return drone


async def mavsdk_disarmed(drone):
    """Returns once a MAVSDK System's telemetry reports the vehicle disarmed (after a landing or
    a return); the script's own timeout bounds the wait."""
    async for armed in drone.telemetry.armed():
        if not armed:
            return


def until(what, timeout, cond, period=0.05):
    """Polls cond() until it gives something true, which is returned; fails after TIMEOUT s."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(period)
    fail(f"{what} not within {timeout} s")


def native_autopilot(port, timeout=15.0):
    """MAVSDK-Python 4.x native: a ground station's Mavsdk listening on udp PORT and the first
    autopilot it hears, once connected."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
    system = mavsdk.first_autopilot(timeout)
    if system is None:
        fail(f"no autopilot within {timeout:.0f} s")
    until("connected", 10, system.is_connected)
    return mavsdk, system


class MavsdkPilot:
    """A MAVSDK classic System flown on the sticks: streams `sticks` ((pitch, roll, throttle,
    yaw), set `.on` False to stop) at 20 Hz, keeps the latest of each telemetry stream it is
    asked to watch, and waits on conditions over them with a timeout."""

    def __init__(self, drone, watch):
        import asyncio
        self.drone, self.latest = drone, {}
        self.sticks, self.on = (0.0, 0.0, 0.5, 0.0), True
        self.needed = [k for k in watch if k != "mode"]

        def keep(name, gen):
            async def run():
                async for x in gen():
                    self.latest[name] = str(x) if name == "mode" else x
            return run()

        for name, gen in watch.items():
            asyncio.ensure_future(keep(name, gen))
        asyncio.ensure_future(self._stream())

    async def _stream(self):
        import asyncio
        while True:
            if self.on:
                await self.drone.manual_control.set_manual_control_input(*self.sticks)
            await asyncio.sleep(0.05)

    async def until(self, what, timeout, cond):
        """Waits until cond() holds (once every watched stream has a value); fails after
        TIMEOUT s naming what was awaited and the latest values."""
        import asyncio
        deadline = time.time() + timeout
        while time.time() < deadline:
            if all(k in self.latest for k in self.needed) and cond():
                return
            await asyncio.sleep(0.05)
        fail(f"{what} not within {timeout} s ({self.latest})")

    def pos(self):
        p = self.latest["pv"].position
        return (p.north_m, p.east_m, p.down_m)

    def vel(self):
        v = self.latest["pv"].velocity
        return (v.north_m_s, v.east_m_s, v.down_m_s)


def run_mavsdk(main, timeout_s):
    """Runs a MAVSDK script's `main` coroutine, failing with "timed out" after TIMEOUT_S s."""
    import asyncio
    try:
        asyncio.run(asyncio.wait_for(main(), timeout_s))
    except asyncio.TimeoutError:
        fail("timed out")


def mavsdk_waypoint(lat, lon, alt):
    """A classic MAVSDK MissionItem: fly through at 3 m/s, 1 m acceptance, no camera or action."""
    from mavsdk_grpc.mission import MissionItem
    return MissionItem(lat, lon, alt, 3.0, True, float("nan"), float("nan"), MissionItem.CameraAction.NONE,
                       float("nan"), float("nan"), 1.0, float("nan"), float("nan"), MissionItem.VehicleAction.NONE)


def drain(m, limit_s=2.0):
    """Reads and drops what is waiting on a connection that was not read for a while: its
    socket buffer is full of telemetry, and an answer arriving now would be dropped."""
    deadline = time.time() + limit_s
    while time.time() < deadline and m.recv_match(blocking=False) is not None:
        pass


def upload_items(m, items, mission_type, what, timeout=10.0, after_refusal_s=3.0):
    """Uploads `items` ((frame, command, (p1, p2, p3, p4), lat_deg, lon_deg, alt), seq = the
    index) by the mission protocol: MISSION_COUNT, then the MISSION_ITEM_INT each
    MISSION_REQUEST(_INT) asks for. Returns the MISSION_ACK's type and the STATUSTEXTs said
    meanwhile (chunks of one text joined by id); after a refusal it waits for the text that
    says "rejected" to end (a text's last chunk is under 50 bytes), at most `after_refusal_s`."""
    ml = mavutil.mavlink
    drain(m)
    m.mav.mission_count_send(1, 1, len(items), mission_type)
    deadline, said, result = time.time() + timeout, {}, None
    while True:
        if time.time() > deadline:
            if result is not None:
                return result, list(said.values())
            fail(f"{what} upload did not finish in {timeout:.0f} s")
        msg = m.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "STATUSTEXT"],
                           blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            key = msg.id or object()
            said[key] = said.get(key, "") + msg.text
            if result is not None and "rejected" in said[key] and len(msg.text.encode()) < 50:
                return result, list(said.values())
            continue
        if msg.mission_type != mission_type or result is not None:
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type == ml.MAV_MISSION_ACCEPTED:
                return msg.type, list(said.values())
            result, deadline = msg.type, time.time() + after_refusal_s
            continue
        frame, cmd, p, lat, lon, alt = items[msg.seq]
        m.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, *p, int(round(lat * 1e7)),
                                    int(round(lon * 1e7)), alt, mission_type)
