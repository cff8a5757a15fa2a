"""What a ground station is told by PX4's events: a MAVLink client that reads them off the wire.

PX4 sends each event it publishes as a MAVLink ``EVENT`` message (id 410; ``mavlink_events.cpp``
``SendProtocol::send_event``) on every link but an Iridium one. A ground station names and words
it from the autopilot's event metadata (``all_events.json.xz``, which QGroundControl fetches over
MAVLink FTP and PX4's build writes to ``build/<board>/events/``). Here ``EventListener`` receives
PX4 SITL's ground-station link (PX4 sends it to 127.0.0.1:14550 from boot, ``px4-rc.mavlink``),
decodes the MAVLink 2 frames, checks their CRC and keeps the ``EVENT`` messages; ``EventCatalogue``
reads the tree's metadata, so that a test asks for "hexa_robust_control_landed" and gets the text a
ground station shows.

Facts used, from the MAVLink definitions (common.xml, as generated in PX4's build,
``mavlink_msg_event.h``): the ``EVENT`` payload in wire order is id (uint32), event_time_boot_ms
(uint32), sequence (uint16), destination_component, destination_system, log_levels (uint8 each),
arguments (40 bytes): 53 bytes, CRC_EXTRA 160; MAVLink 2 trims trailing zero bytes of a payload.
An event's full id is its 24-bit id in the metadata with the component (1, the autopilot) in the top
byte (``events::ID`` in PX4's ``events.h``).
"""

from __future__ import annotations

import json
import lzma
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

GCS_PORT = 14550
"""PX4 SITL's ground-station link sends to 127.0.0.1:14550 (instance 0)."""

MSG_ID_EVENT = 410
CRC_EXTRA_EVENT = 160
EVENT_PAYLOAD = 53
LOG_LEVELS = ("emergency", "alert", "critical", "error", "warning", "notice", "info", "debug", "protocol",
              "disabled")


def x25_crc(data: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, the X.25 polynomial as MAVLink accumulates it)."""
    for b in data:
        tmp = (b ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@dataclass(frozen=True)
class Event:
    """One EVENT message as received: `received` is the client's monotonic clock (s)."""

    id: int
    time_boot_ms: int
    sequence: int
    log_level: str  # external (what the ground station is shown)
    arguments: bytes
    received: float


def parse_frames(data: bytes) -> list[tuple[int, bytes]]:
    """(message id, payload padded to its full length for EVENT) of each MAVLink 2 frame in one UDP
    datagram whose checksum holds; MAVLink 1 frames and other messages' checksums are skipped (only
    EVENT's CRC_EXTRA is known here, so only EVENT frames are checked and returned)."""
    out = []
    i = 0
    while i < len(data):
        if data[i] == 0xFD and i + 10 <= len(data):
            n, incompat = data[i + 1], data[i + 2]
            end = i + 10 + n + 2 + (13 if incompat & 0x01 else 0)
            if end > len(data):
                break
            msgid = int.from_bytes(data[i + 7:i + 10], "little")
            payload = data[i + 10:i + 10 + n]
            if msgid == MSG_ID_EVENT:
                crc = x25_crc(data[i + 1:i + 10 + n] + bytes([CRC_EXTRA_EVENT]))
                if crc == int.from_bytes(data[i + 10 + n:i + 12 + n], "little"):
                    out.append((msgid, payload.ljust(EVENT_PAYLOAD, b"\0")))
            i = end
        elif data[i] == 0xFE and i + 8 <= len(data):
            i += 8 + data[i + 1]
        else:
            i += 1
    return out


def decode_event(payload: bytes, received: float) -> Event:
    eid, t_ms, seq, _dc, _ds, levels = struct.unpack_from("<IIHBBB", payload)
    external = levels & 0x0F
    return Event(eid, t_ms, seq, LOG_LEVELS[external] if external < len(LOG_LEVELS) else str(external),
                 bytes(payload[13:53]), received)


class EventListener:
    """``with EventListener() as ev:`` receives PX4's ground-station link in a thread; ``ev.events``
    is what arrived (each sequence number once: PX4 re-sends an event a client asks for again)."""

    def __init__(self, port: int = GCS_PORT):
        self.port = port
        self.events: list[Event] = []
        self._seen: set[int] = set()
        self._stop = threading.Event()
        self._lock = threading.Lock()

    def __enter__(self) -> EventListener:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(("127.0.0.1", self.port))
        except OSError as e:
            self._sock.close()
            raise RuntimeError(f"UDP port {self.port} (PX4 SITL's ground-station link) is taken: {e}; "
                               "close the ground station or the other PX4 first") from e
        self._sock.settimeout(0.2)
        self._thread = threading.Thread(target=self._receive, name="px4-events", daemon=True)
        self._thread.start()
        return self

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.monotonic()
            for _msgid, payload in parse_frames(data):
                e = decode_event(payload, now)
                with self._lock:
                    if e.sequence not in self._seen:
                        self._seen.add(e.sequence)
                        self.events.append(e)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._sock.close()


@dataclass(frozen=True)
class EventCatalogue:
    """A tree's event metadata: full id -> (name, message), as a ground station words an event."""

    events: dict[int, tuple[str, str]]

    @classmethod
    def of_tree(cls, tree: Path, board: str = "px4_sitl_default") -> EventCatalogue:
        d = Path(tree) / "build" / board / "events"
        plain, packed = d / "all_events.json", d / "all_events.json.xz"
        if plain.is_file():
            meta = json.loads(plain.read_text())
        elif packed.is_file():
            meta = json.loads(lzma.decompress(packed.read_bytes()))
        else:
            raise FileNotFoundError(f"{d}: no all_events.json(.xz): build {board} first")
        out = {}
        for comp, c in meta.get("components", {}).items():
            for group in c.get("event_groups", {}).values():
                for sub, e in group.get("events", {}).items():
                    out[(int(comp) << 24) | int(sub)] = (e["name"], e.get("message", ""))
        return cls(out)

    def id_of(self, name: str) -> int:
        ids = [i for i, (n, _) in self.events.items() if n == name]
        if len(ids) != 1:
            raise KeyError(f"event {name!r}: {len(ids)} entries in the tree's metadata (build the module in)")
        return ids[0]

    def named(self, events: list[Event], name: str) -> list[Event]:
        """The received events called `name`."""
        eid = self.id_of(name)
        return [e for e in events if e.id == eid]
