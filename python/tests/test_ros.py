"""The ROS 2 bridge (``s2-ros``) as a ROS 2 graph sees it, without ROS installed: a test node made
of ``eclipse-zenoh`` and ``rosbags`` (a pure-Python implementation of ROS 2's CDR and type
hashes, with the standard message definitions) discovers the bridge's liveliness tokens, checks
them against rmw_zenoh's format, hears the polar state and steers the speed, all through a zenoh
router on loopback with multicast scouting off."""

from __future__ import annotations

import json
import struct
import subprocess
import time

import numpy as np
import pytest
import zenoh
import zenoh.ext
from conftest import ROOT, binary, free_port, start_service
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

DOMAIN = 7
NODE = "s2gate"
MSG_DIR = ROOT / "services" / "ros" / "s2gate_msgs" / "msg"


def typestore():
    """Jazzy's standard messages and s2gate_msgs from its .msg files."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"s2gate_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def dds(typename: str) -> str:
    package, kind, name = typename.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def config(mode: str, **endpoints) -> "zenoh.Config":
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for key, value in endpoints.items():
        conf.insert_json5(f"{key}/endpoints", json.dumps(value))
    return conf


@pytest.fixture
def bridge(tmp_path):
    """A router, a simulation service and the bridge running ada's live sequence generator."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(config("router", listen=[endpoint]))
    sim = start_service("s2-sim", tmp_path / "sim", ["--zenoh-connect", endpoint])
    ros = subprocess.Popen(
        [
            str(binary("s2-ros")),
            "--zenoh",
            endpoint,
            "--prefix",
            "s2/sim",
            "--token",
            "ada-token",
            "--nodes",
            "16",
            "--steps",
            "60000",
            "--domain",
            str(DOMAIN),
            "--node",
            NODE,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    session = zenoh.open(config("client", connect=[endpoint]))
    try:
        yield session, ros
    finally:
        session.close()
        if ros.poll() is None:
            ros.terminate()
            ros.wait(timeout=10)
        sim.stop()
        router.close()


def tokens(session, timeout: float = 20.0) -> list:
    """The bridge node's liveliness tokens, once all of its ten endpoints are there."""
    deadline = time.monotonic() + timeout
    while True:
        found = [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=2.0) if r.ok]
        mine = [t for t in found if t.split("/")[8] == NODE]
        if len(mine) == 9 or time.monotonic() > deadline:
            return mine
        time.sleep(0.2)


def test_the_bridge_is_a_ros_2_node_with_its_topics_as_rmw_zenoh_declares_them(bridge):
    session, _ = bridge
    store = typestore()
    found = tokens(session)
    node = [t for t in found if t.split("/")[5] == "NN"]
    assert len(node) == 1, found
    _, domain, zid, nid, eid, kind, enclave, namespace, name = node[0].split("/")
    assert (domain, nid, eid, enclave, namespace, name) == (str(DOMAIN), "0", "0", "%", "%", NODE)
    assert zid == zid.lower() and int(zid, 16) > 0
    # `ros2 topic list -t` of this graph, and each endpoint's hash as ROS 2 computes it.
    topics = {}
    for token in found:
        parts = token.split("/")
        if parts[5] in ("MP", "MS"):
            assert parts[:5] == ["@ros2_lv", str(DOMAIN), zid, "0", parts[4]] and int(parts[4]) > 0, token
            topic, type_name, type_hash, qos = parts[9].replace("%", "/"), parts[10], parts[11], parts[12]
            typename = next(t for t in store.types if dds(t) == type_name)
            assert type_hash == store.hash_rihs01(typename), (token, store.hash_rihs01(typename))
            topics[topic] = (typename, parts[5], qos)
    assert topics == {
        "/s2gate/polar": ("geometry_msgs/msg/PointStamped", "MP", "::,10:,:,:,,"),
        "/s2gate/polar_state": ("s2gate_msgs/msg/PolarState", "MP", "::,10:,:,:,,"),
        "/s2gate/spike_counts": ("std_msgs/msg/UInt32MultiArray", "MP", "::,10:,:,:,,"),
        "/s2gate/spikes": ("s2gate_msgs/msg/SpikeBatch", "MP", "::,10:,:,:,,"),
        "/s2gate/status": ("std_msgs/msg/String", "MP", ":1:,1:,:,:,,"),
        "/s2gate/direction": ("std_msgs/msg/String", "MS", "::,10:,:,:,,"),
        "/s2gate/speed": ("std_msgs/msg/Float32", "MS", "::,10:,:,:,,"),
        "/s2gate/radius": ("std_msgs/msg/Float32", "MS", "::,10:,:,:,,"),
    }


def data_key(store, topic: str, typename: str) -> str:
    return f"{DOMAIN}/{topic.strip('/')}/{dds(typename)}/{store.hash_rihs01(typename)}"


class Heard:
    """The messages of one topic, decoded with rosbags, with their attachments."""

    def __init__(self, session, store, topic: str, typename: str):
        self.messages, self.attachments = [], []

        def hear(sample):
            self.messages.append(store.deserialize_cdr(sample.payload.to_bytes(), typename))
            self.attachments.append(bytes(sample.attachment.to_bytes()))

        self.subscriber = session.declare_subscriber(data_key(store, topic, typename), hear)


def mean_dwell(states) -> float:
    """Mean steps per node over the whole handovers of `states`."""
    changes = [s.step for a, s in zip(states, states[1:]) if s.node != a.node]
    return (changes[-1] - changes[0]) / (len(changes) - 1)


def test_a_ros_2_node_hears_the_polar_state_steers_the_speed_and_sees_the_status_latched(bridge):
    session, ros = bridge
    store = typestore()
    assert len(tokens(session)) == 9
    states = Heard(session, store, "/s2gate/polar_state", "s2gate_msgs/msg/PolarState")
    points = Heard(session, store, "/s2gate/polar", "geometry_msgs/msg/PointStamped")
    counts = Heard(session, store, "/s2gate/spike_counts", "std_msgs/msg/UInt32MultiArray")
    time.sleep(3.0)
    before = list(states.messages)
    assert len(before) > 1000, f"{len(before)} states in 3 s at 1 ms ticks"
    dwell_before = mean_dwell(before)
    # A ROS 2 publisher of the speed, as rmw_zenoh declares one: its token, then samples in CDR
    # with the attachment (sequence number from 1, source time, GID).
    speed_type = "std_msgs/msg/Float32"
    speed_token = (
        f"@ros2_lv/{DOMAIN}/{session.zid()}/0/1/MP/%/%/test_node/%s2gate%speed/"
        f"{dds(speed_type)}/{store.hash_rihs01(speed_type)}/::,10:,:,:,,"
    )
    _token = session.liveliness().declare_token(speed_token)
    publisher = session.declare_publisher(data_key(store, "/s2gate/speed", speed_type))
    time.sleep(0.5)
    Float32 = store.types[speed_type]
    wanted = 55.0
    gid = bytes(range(16))
    publisher.put(
        bytes(store.serialize_cdr(Float32(data=wanted), speed_type)),
        attachment=struct.pack("<qq", 1, time.time_ns()) + bytes([16]) + gid,
    )
    steered = len(states.messages)
    time.sleep(6.0)
    after = states.messages[steered + 1000 :]
    dwell_after = mean_dwell(after)
    print(f"dwell {dwell_before:.1f} steps before, {dwell_after:.1f} after asking for {wanted}")
    assert abs(dwell_before - 33) < 5, dwell_before
    assert abs(dwell_after - wanted) < 0.15 * wanted, dwell_after

    # What the bridge sent: CDR that rosbags reads, rmw_zenoh's attachments, consistent topics.
    seqs = [struct.unpack_from("<q", a)[0] for a in states.attachments]
    assert all(len(a) == 33 and a[16] == 16 for a in states.attachments)
    assert seqs[:3] == list(range(seqs[0], seqs[0] + 3)) and seqs == sorted(seqs)
    last = states.messages[-1]
    assert 0 <= last.node < 16 and 0.0 <= last.r <= 1.0 and last.header.frame_id == "s2gate"
    assert abs(last.header.stamp.sec - time.time()) < 30
    # Every point's radius is a state's: the points taken first, the states after their topic,
    # which may arrive a little later, has caught up.
    radii = {round(np.hypot(p.point.x, p.point.y), 9) for p in points.messages[-50:]}
    time.sleep(0.2)
    assert radii <= {round(s.r, 9) for s in states.messages[-500:]} | {0.0}
    layout = counts.messages[-1].layout.dim[0]
    assert layout.label.startswith("step_start,step_end,wta,") and layout.size == len(counts.messages[-1].data)
    assert counts.messages[-1].data[1] == counts.messages[-1].data[0] + 1, "a batch per tick"

    # A late subscriber with transient-local durability gets the job's last status at once.
    latched = []
    status_type = "std_msgs/msg/String"
    late = zenoh.ext.declare_advanced_subscriber(
        session,
        data_key(store, "/s2gate/status", status_type),
        lambda sample: latched.append(store.deserialize_cdr(sample.payload.to_bytes(), status_type).data),
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
    )
    deadline = time.monotonic() + 5
    while not latched and time.monotonic() < deadline:
        time.sleep(0.05)
    assert latched, "no status for a late subscriber"
    status = json.loads(latched[0])
    assert status["state"] == "running" and status["owner"] == "ada", status
    late.undeclare()
    # The bridge gone, its lease lapses and the job ends.
    ros.terminate()
    ros.wait(timeout=10)
