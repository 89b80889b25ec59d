"""A small MAVLink vehicle for tests: speaks the mission protocol over UDP on 127.0.0.1 and
flies toward its current waypoint (fast), reporting positions and reached items."""

from __future__ import annotations

import math
import socket
import threading
import time

from pymavlink import mavutil

m = mavutil.mavlink


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Emulator(threading.Thread):
    """``drop_first_count``: ignore the first MISSION_COUNT (the GCS must resend);
    ``silent_after_reached``: stop sending anything after that many MISSION_ITEM_REACHED."""

    def __init__(self, port: int, home: tuple[float, float], speed_m_s: float = 400.0, rate_hz: float = 100.0,
                 drop_first_count: bool = False, silent_after_reached: int | None = None):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.lat, self.lon = home
        self.home = home
        self.step = speed_m_s / rate_hz
        self.dt = 1.0 / rate_hz
        self.drop_first_count = drop_first_count
        self.silent_after = silent_after_reached
        self.mission: list = []
        self.incoming: list = []
        self.current: int | None = None
        self.reached = 0
        self.uploads = 0
        self.counts_seen = 0
        self.rtl = False
        self.stop = threading.Event()

    @property
    def silent(self) -> bool:
        return self.silent_after is not None and self.reached >= self.silent_after

    def send(self, fn, *args) -> None:
        if not self.silent:
            fn(*args)

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            self.counts_seen += 1
            if self.drop_first_count and self.counts_seen == 1:
                return
            self.incoming = [None] * msg.count
            self.send(self.conn.mav.mission_request_int_send, 255, 190, 0, m.MAV_MISSION_TYPE_MISSION)
        elif kind == "MISSION_ITEM_INT" and self.incoming and 0 <= msg.seq < len(self.incoming):
            self.incoming[msg.seq] = (msg.x / 1e7, msg.y / 1e7)
            if msg.seq + 1 < len(self.incoming):
                self.send(self.conn.mav.mission_request_int_send, 255, 190, msg.seq + 1, m.MAV_MISSION_TYPE_MISSION)
            else:
                self.mission, self.incoming, self.current = self.incoming, [], None
                self.uploads += 1
                self.send(self.conn.mav.mission_ack_send, 255, 190, m.MAV_MISSION_ACCEPTED, m.MAV_MISSION_TYPE_MISSION)
        elif kind == "COMMAND_LONG":
            if msg.command == m.MAV_CMD_MISSION_START:
                self.current = 1
            elif msg.command == m.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self.current, self.rtl = None, True
            self.send(self.conn.mav.command_ack_send, msg.command, m.MAV_RESULT_ACCEPTED)

    def move(self) -> None:
        if self.rtl:
            target = self.home
        elif self.current is not None and self.current < len(self.mission):
            target = self.mission[self.current]
        else:
            return
        dn = (target[0] - self.lat) * 111_195.0
        de = (target[1] - self.lon) * 111_195.0 * math.cos(math.radians(self.lat))
        d = math.hypot(dn, de)
        if d <= self.step:
            self.lat, self.lon = target
            if not self.rtl:
                self.send(self.conn.mav.mission_item_reached_send, self.current)
                self.reached += 1
                self.current += 1
        else:
            self.lat += dn / d * self.step / 111_195.0
            self.lon += de / d * self.step / (111_195.0 * math.cos(math.radians(self.lat)))

    def run(self) -> None:
        tick = 0
        while not self.stop.is_set():
            while True:
                msg = self.conn.recv_match(blocking=False)
                if msg is None:
                    break
                self.handle(msg)
            self.move()
            self.send(self.conn.mav.global_position_int_send, int(tick * self.dt * 1000), int(self.lat * 1e7),
                      int(self.lon * 1e7), 20000, 20000, 0, 0, 0, 0)
            if tick % 20 == 0:
                self.send(self.conn.mav.heartbeat_send, m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
            tick += 1
            time.sleep(self.dt)

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        self.conn.close()
