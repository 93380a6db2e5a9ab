"""The micro-ROS framing and the XRCE agent against the byte traces of eProsima's client and agent."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.rosbot.kinematics import SkidSteer, WheelOdometry
from drivers.rosbot.messages import CDR
from drivers.rosbot.xrce import Agent, parse_create, split_submessages
from drivers.rosbot.xrce_framing import FrameParser, crc16_arc, encode_frame

H = bytes.fromhex
# The client's first ping, as framed on the wire (address 0 both ways, CRC-16/ARC little-endian).
PING_FRAME = H("7e 00 00 10 00 80 00 00 00 02 01 08 00 00 0a ff fd 02 00 00 00 cf 12")
# A payload with both bytes that need escaping.
ESCAPED_FRAME = H("7E 00 00 0C 00 81 01 05 00 07 01 04 00 7D 5E 7D 5D 00 01 F2 03")
CREATE_CLIENT = H("80000000 00011000 58524345 0100 010f deadbeef 81 00 fc01")
STATUS_AGENT = H("81000000 04010b00 0000 58524345 0100 010f 00")
PING_IN_SESSION = H("81000000 02010800 000afffd 02000000")
INFO_OUT_OF_SESSION = H(
    "80000000 06011c00 000afffd 0000 01 0d 58524345 0100 010f 00 01 0d 00 0100 0000 00000000"
)
PARTICIPANT = (
    H("81800000 01072c00 000a 0001 01 03 0000 1d000000 0001 0000 15000000") + b"rosbot_ros2_firmware\0"
)
PARTICIPANT += H("00 ff00")
STATUS_PARTICIPANT = H("81800000 05010600 000a0001 0000")
ACKNACK_AFTER_0 = H("81000000 0a010500 0100 0000 80")


def cdr_string(text: str) -> bytes:
    raw = text.encode() + b"\0"
    return struct.pack("<I", len(raw)) + raw


def topic_payload(request: int, object_id: int, name: str, type_name: str) -> bytes:
    """A binary CREATE of a TOPIC under participant 0001, as rmw_microxrcedds writes it."""
    blob = bytearray(cdr_string(name) + b"\x00\x01")
    blob += bytes(-len(blob) % 4) + cdr_string(type_name)
    return (
        struct.pack(">HHBB", request, object_id, 2, 3)
        + bytes(2)
        + struct.pack("<I", len(blob))
        + blob
        + H("0001")
    )


TOPIC = H("81800100 01075200") + topic_payload(
    0x0B, 0x0022, "rt/_motors_cmd", "std_msgs::msg::dds_::Float32MultiArray_"
)
DATAREADER = H(
    "81800200 01071d00 0013 0006 06 03 0000 0f000000 0022 01 00 0200 01 00 0500 00 00 00 00 00 0004"
)
READ_DATA = H("81800300 08011000 0014 0006 01 00 00 01 ffff 0000 0000 0000")
DATA_1234 = H("81010000 09012000 0014 0006 00000000 00000000 04000000 0000803f 00000040 00004040 00008040")
TIMESTAMP = H("81000000 0e010800 f476206b c1bbf62d")


def test_crc_and_frames_match_the_documented_bytes():
    assert crc16_arc(b"123456789") == 0xBB3D
    assert encode_frame(PING_FRAME[5:-2]) == PING_FRAME
    assert encode_frame(H("81 01 05 00 07 01 04 00 7E 7D 00 01")) == ESCAPED_FRAME
    parser = FrameParser()
    assert parser.feed(b"\x01\x02" + ESCAPED_FRAME + PING_FRAME[:9] + PING_FRAME) == [
        (0, 0, H("81 01 05 00 07 01 04 00 7E 7D 00 01")),
        (0, 0, PING_FRAME[5:-2]),
    ]
    assert (parser.garbage_bytes, parser.bad_frames) == (2, 1)  # the cut frame, dropped at the next flag


def session(*messages: bytes) -> tuple[Agent, list[bytes], list[tuple[str, str, bytes]]]:
    samples: list[tuple[str, str, bytes]] = []
    agent = Agent(lambda *s: samples.append(s), clock=lambda: 1_800_000_000.25)
    out = []
    for m in messages:
        agent.handle(m)
        out += agent.take()
    return agent, out, samples


def test_session_entities_and_data_match_the_real_agent_byte_for_byte():
    ping_out = H("80000000 02010800 000afffd 02000000")
    agent, out, _ = session(ping_out, CREATE_CLIENT, PARTICIPANT)
    assert out == [INFO_OUT_OF_SESSION, STATUS_AGENT, STATUS_PARTICIPANT, ACKNACK_AFTER_0]
    assert (
        agent.node_name == "rosbot_ros2_firmware" and agent.mtu == 508 and agent.client_key == H("deadbeef")
    )
    agent.handle(TOPIC)
    agent.handle(DATAREADER)
    agent.handle(READ_DATA)
    agent.take()
    assert agent.subscribed("_motors_cmd")
    reader = agent.entities[0x0006]
    assert (reader.kind, reader.reliable, reader.depth, agent.topic_of(reader).name) == (
        "datareader", False, 5, "rt/_motors_cmd"
    )  # fmt: skip
    assert agent.publish("_motors_cmd", CDR.serialize("std_msgs/Float32MultiArray", {"data": [1, 2, 3, 4]}))
    assert agent.take() == [DATA_1234]
    agent.handle(PING_IN_SESSION)
    [info] = agent.take()
    assert info[:4] == H("81000000") and info[8:14] == H("000afffd 0001")  # in session: status 1


def test_time_sync_echoes_the_client_time():
    agent, out, _ = session(CREATE_CLIENT, TIMESTAMP)
    reply = out[-1]
    assert reply[:8] == H("81000000 0f011800")
    transmit, receive, originate = (
        struct.unpack_from("<iI", reply, 8),
        struct.unpack_from("<iI", reply, 16),
        reply[24:],
    )
    assert transmit == receive == (1_800_000_000, 250_000_000) and originate == TIMESTAMP[8:]
    assert agent.synced


def test_write_data_reaches_the_owner_by_topic_and_reliable_ones_are_acknowledged():
    topic = H("81800000 01075200 000b 0002 02 03 0000 44000000 14000000") + b"rt/_motors_response\0"
    topic += H("00 01 0000 24000000") + b"sensor_msgs::msg::dds_::JointState_\0" + H("0001")
    publisher = H("81800100 01071000 000c 0003 03 03 0000 02000000 0000 0001")
    writer = H("81800200 01071c00 000d 0005 05 03 0000 0e000000 0002 01 00 0200 01 00 0500 00 00 00 00 0003")
    names = ["rr_wheel_joint", "rl_wheel_joint", "fr_wheel_joint", "fl_wheel_joint"]
    joints = {"header": {"frame_id": "wheels_state"}, "name": names, "position": [1, 2, 3, 4]}
    joints |= {"velocity": [0] * 4, "effort": [0] * 4}
    sample = CDR.serialize("sensor_msgs/JointState", joints)
    assert len(sample) == 232  # the firmware's JointState, as the typesupport lays it out
    write = H("81010000 0701ec00 0015 0005") + sample
    _, out, samples = session(CREATE_CLIENT, topic, publisher, writer, write)
    assert samples == [("_motors_response", "sensor_msgs::msg::dds_::JointState_", sample)]
    statuses = [out[1], out[3], out[5]]  # each CREATE: STATUS OK on the agent's reliable stream, then ACKNACK
    oids = (H("0002"), H("0003"), H("0005"))
    assert statuses == [
        H("8180") + struct.pack("<H", i) + H("05010600 00") + bytes((0x0B + i,)) + oid + H("0000")
        for i, oid in enumerate(oids)
    ]
    assert out[-1] == H("81000000 0a010500 0300 0000 80")  # the best-effort WRITE_DATA is not acknowledged
    assert CDR.deserialize("sensor_msgs/JointState", sample)["position"] == [1, 2, 3, 4]


def test_reliable_input_in_order_with_a_nack_for_the_gap_and_fragments_reassembled():
    agent, _, samples = session(CREATE_CLIENT)
    writer = parse_create(H("000c 0015 05 03 0000 0e000000 0002 01 00 0300 01 00 0a00 00000000 0003"))
    agent.entities.update(
        {0x0002: parse_create(topic_payload(0x0B, 0x0002, "rt/blob", "x::y_")), 0x0015: writer}
    )
    assert writer.reliable and writer.depth == 10
    blob = bytes(range(256)) * 5
    inner = struct.pack("<BBH", 7, 1, 4 + len(blob)) + H("0019 0015") + blob
    chunks = [inner[i : i + 500] for i in range(0, len(inner), 500)]
    frags = [
        struct.pack("<BBH", 13, 3 if i == len(chunks) - 1 else 1, len(c)) + c for i, c in enumerate(chunks)
    ]
    assert [len(c) for c in chunks] == [500, 500, 288]
    agent.handle(H("81800000") + frags[0])
    agent.handle(H("81800200") + frags[2])  # seq 1 lost on the way
    acks = agent.take()
    assert acks[-1] == H("81000000 0a010500 0100 0001 80")  # next expected 1, bit 0: seq 1 missing
    assert samples == []
    agent.handle(H("81800100") + frags[1])
    assert samples == [("blob", "x::y_", blob)]
    assert agent.take()[-1] == H("81000000 0a010500 0300 0000 80")


def test_reliable_output_keeps_a_window_of_four_resends_on_nack_and_fragments():
    agent, _, _ = session(CREATE_CLIENT)
    for i in range(6):
        agent._status(0x80, struct.pack(">HH", 20 + i, 0x0001), 0)
    sent = agent.take()
    assert [struct.unpack_from("<H", m, 2)[0] for m in sent] == [0, 1, 2, 3]  # the client's window
    agent.handle(H("81000000 0a010500 0200 0001 80"))  # 0 and 1 arrived, 2 missing
    again = agent.take()
    assert again[0] == sent[2] and [struct.unpack_from("<H", m, 2)[0] for m in again[1:]] == [4, 5]
    agent.poll(now=1e9)
    [heartbeat] = agent.take()
    assert heartbeat == H("81000000 0b010500 0200 0500 80")
    big = agent._send_reliable
    agent.handle(H("81000000 0a010500 0600 0000 80"))
    big(b"\x09\x01" + struct.pack("<H", 1196) + bytes(1196))
    pieces = agent.take()
    assert [len(p) for p in pieces] == [508, 508, 4 + 4 + 1200 - 1000]
    subs = [split_submessages(p, 4)[0] for p in pieces]
    assert [(s[0], s[1]) for s in subs] == [(13, 1), (13, 1), (13, 3)]


def test_a_session_from_a_new_client_key_replaces_everything():
    agent, _, _ = session(CREATE_CLIENT, PARTICIPANT)
    agent.handle(CREATE_CLIENT.replace(H("deadbeef"), H("01020304")))
    assert agent.entities == {} and agent.counts["sessions"] == 2 and agent.client_key == H("01020304")
    agent.handle(PARTICIPANT)  # the new session's streams start at 0 again
    assert agent.take()[-2:] == [STATUS_PARTICIPANT, ACKNACK_AFTER_0]


frames = st.lists(st.binary(min_size=0, max_size=120).map(encode_frame), min_size=1, max_size=6)


@settings(deadline=None)  # a loaded machine is not a failure
@given(
    frames, st.lists(st.binary(max_size=40).map(lambda b: b.replace(b"\x7e", b"")), min_size=6, max_size=6)
)
def test_parser_recovers_every_frame_between_garbage(payloads, garbage):
    stream = b"".join(g + f for g, f in zip(garbage, payloads, strict=False))
    parser = FrameParser()
    got = []
    for i in range(0, len(stream), 5):  # arbitrary chunking
        got += parser.feed(stream[i : i + 5])
    assert [encode_frame(p) for _, _, p in got] == payloads


@settings(deadline=None)
@given(
    st.binary(max_size=300),
    st.integers(1, len(PING_FRAME) - 1),
    st.integers(0, len(PING_FRAME) - 1),
    st.integers(1, 255),
)
def test_parser_survives_anything_and_resyncs_within_a_frame(junk, cut, at, flip):
    """Garbage, a frame cut short and a corrupted one: the next good frame still comes out."""
    corrupted = bytearray(PING_FRAME)
    corrupted[at] ^= flip
    parser = FrameParser()
    parser.feed(junk + PING_FRAME[:cut] + bytes(corrupted))
    out = parser.feed(PING_FRAME + PING_FRAME)
    assert out[-2:] == [(0, 0, PING_FRAME[5:-2])] * 2


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=80), max_size=8))
def test_agent_never_raises_on_malformed_messages(messages):
    agent, _, _ = session(CREATE_CLIENT, PARTICIPANT, TOPIC, DATAREADER, READ_DATA)
    for m in messages:
        agent.handle(H("8180") + m)
        agent.handle(H("8101") + m)
        agent.handle(H("8100") + m)
        agent.handle(m)
    agent.take()
    agent.poll(now=1e9)


def test_kinematics_from_husarion_geometry():
    k = SkidSteer()
    assert k.wheel_speeds(0.1, 0.0) == (0.1 / 0.0425,) * 4
    rr, rl, fr, fl = k.wheel_speeds(0.0, 0.5)
    assert rr == fr > 0 > rl == fl and rr == -rl
    assert k.body_twist(k.wheel_speeds(0.15, -0.7)) == (pytest_approx(0.15), pytest_approx(-0.7))
    odom = WheelOdometry(k)
    for i in range(101):  # a quarter turn on the spot
        odom.update(i * 0.05, [w * i * 0.05 for w in k.wheel_speeds(0.0, math.pi / 10)])
    assert abs(odom.yaw - math.pi / 2) < 1e-9 and abs(odom.x) < 1e-9 and odom.distance < 1e-9


def pytest_approx(value: float):
    import pytest

    return pytest.approx(value, abs=1e-12)
