"""The MAVLink client that reads PX4's events (hexagen.verify.px4.mavlink_events) and the judge that
asks whether the ground station was told: checked on frames built here from the MAVLink 2 framing
rules, CRC-16/MCRF4XX's published check value, and PX4's event-id rule (FNV-1a, 24 bits, the
component in the top byte). The SIH tests read the events a real boot sent (tests/test_px4_failsafe.py)."""

import json
import struct

import pytest

from conftest import px4_tree


def _fnv1a_32(text: str) -> int:
    """FNV-1a, 32 bits (offset basis 2166136261, prime 16777619): the hash PX4's events::ID uses."""
    h = 2166136261
    for b in text.encode():
        h = ((h ^ b) * 16777619) & 0xFFFFFFFF
    return h


def _frame(msgid: int, payload: bytes, crc_extra: int, seq: int = 7, corrupt: bool = False) -> bytes:
    """A MAVLink 2 frame: STX 0xFD, len, incompat, compat, seq, sysid, compid, msgid (24 bits LE),
    the payload with its trailing zeros trimmed, then the X.25 checksum of all but STX and CRC_EXTRA."""
    from hexagen.verify.px4.mavlink_events import x25_crc

    body = payload.rstrip(b"\0")
    head = bytes([len(body), 0, 0, seq, 1, 1]) + msgid.to_bytes(3, "little")
    crc = x25_crc(head + body + bytes([crc_extra])) ^ (1 if corrupt else 0)
    return b"\xfd" + head + body + crc.to_bytes(2, "little")


def test_checksum_is_mavlinks():
    from hexagen.verify.px4.mavlink_events import x25_crc

    assert x25_crc(b"123456789") == 0x6F91  # CRC-16/MCRF4XX's check value (the CRC catalogue's)


def test_event_frames_decoded_and_bad_ones_dropped():
    from hexagen.verify.px4.mavlink_events import decode_event, parse_frames

    args = bytes([3, 0, 0, 0]) + bytes(36)
    payload = struct.pack("<IIHBBB", (1 << 24) | 6525430, 12_345, 42, 0, 0, 0x23) + args
    assert len(payload) == 53
    v1 = b"\xfe\x02\x00\x01\x01\x00" + b"\x05\x06" + b"\x00\x00"  # a MAVLink 1 heartbeat-shaped frame
    other = _frame(0, bytes(9), 50)  # a heartbeat: not an event
    data = v1 + other + _frame(410, payload, 160) + _frame(410, payload, 160, corrupt=True)
    frames = parse_frames(data)
    assert [m for m, _ in frames] == [410]
    e = decode_event(frames[0][1], 1.0)
    assert (e.id, e.time_boot_ms, e.sequence, e.log_level, e.arguments[:1]) == ((1 << 24) | 6525430, 12_345, 42,
                                                                                 "error", b"\x03")
    assert parse_frames(_frame(410, payload, 161)) == []  # another message's CRC_EXTRA: not EVENT


def test_the_judge_refuses_an_event_missing_late_or_other():
    from hexagen.verify.px4.failsafe import Log, told

    log = Log(*([None] * 8), events=[{"name": "hexa_robust_control_inputs_lost", "id": 1, "time_boot_ms": 10_300}])
    assert told(log, "hexa_robust_control_inputs_lost", 10_000_000, 0.5, "x") == []
    assert told(log, "hexa_robust_control_inputs_lost", 10_000_000, 0.2, "x")  # 0.3 s after: too late
    assert told(log, "hexa_robust_control_inputs_lost", 10_400_000, 1.0, "x")  # before the window
    assert told(log, "hexa_robust_control_setpoint_lost", 10_000_000, 1.0, "x")  # another event
    with pytest.raises(Exception, match="no events recorded"):
        told(Log(*([None] * 8)), "hexa_robust_control_inputs_lost", 0, 1.0, "x")


def test_catalogue_ids_are_px4s(tmp_path):
    """A metadata file shaped as PX4 writes it: full id = component << 24 | the 24-bit id."""
    from hexagen.verify.px4.mavlink_events import EventCatalogue

    d = tmp_path / "build" / "px4_sitl_default" / "events"
    d.mkdir(parents=True)
    sub = _fnv1a_32("hexa_robust_control_landed") & 0xFFFFFF
    (d / "all_events.json").write_text(json.dumps({"components": {"1": {"event_groups": {"default": {"events": {
        str(sub): {"name": "hexa_robust_control_landed", "message": "on the ground"}}}}}}}))
    cat = EventCatalogue.of_tree(tmp_path)
    assert cat.id_of("hexa_robust_control_landed") == (1 << 24) | sub
    with pytest.raises(KeyError):
        cat.id_of("hexa_robust_control_unknown")


def test_the_built_trees_events_are_the_modules_with_px4s_ids():
    """In a built PX4 tree: every event the installed module's sources send is in PX4's metadata (so
    a ground station can word it) under the id events::ID gives its name."""
    import re

    from hexagen.verify.px4.mavlink_events import EventCatalogue

    tree = px4_tree()
    try:
        cat = EventCatalogue.of_tree(tree)
    except FileNotFoundError as e:
        pytest.fail(str(e))
    sources = sorted((tree / "src/modules/hexa_robust_control").glob("*.cpp"))
    names = sorted({n for p in sources for n in re.findall(r'events::ID\("(\w+)"\)', p.read_text())})
    assert len(names) >= 8, names
    for n in names:
        assert cat.id_of(n) == (1 << 24) | (_fnv1a_32(n) & 0xFFFFFF), n
