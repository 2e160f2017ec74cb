"""Tests of the rosbag2 I/O: round trips with rosbags and the independent mcap reader,
stamps, QoS metadata, errors, the recorder, and the bags committed in bags/."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from diver_follow.bags import (
    BAG_START_NS,
    CAMERA_TOPIC,
    INFO_PREFIX,
    INFO_TOPIC,
    TRUTH_TOPIC,
    TYPESTORE,
    BagError,
    BagRecorder,
    decode_image,
    iter_images,
    open_bag,
    qos_profile,
    read_info,
    read_truth,
    write_scene_bag,
)
from diver_follow.footage import render_scene
from diver_follow.footage.sheets import DEFAULT_BAGS, DEFAULT_FPS

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / "bags"


@pytest.fixture(scope="module")
def frames():
    return list(render_scene("two_divers", seed=5, duration=2.0))


@pytest.fixture(scope="module")
def bag(tmp_path_factory, frames):
    path = tmp_path_factory.mktemp("bags") / "two"
    counts = write_scene_bag(path, frames, jpeg_quality=80)
    assert counts == {CAMERA_TOPIC: 20, TRUTH_TOPIC: 20, INFO_TOPIC: 1}
    return path


def _mcap_file(path: Path) -> Path:
    (f,) = sorted(path.glob("*.mcap"))
    return f


def test_round_trip_with_rosbags(bag, frames):
    with open_bag(bag) as b:
        assert b.topics == {
            CAMERA_TOPIC: "sensor_msgs/msg/CompressedImage",
            TRUTH_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
            INFO_TOPIC: "std_msgs/msg/String",
        }
        assert b.counts[CAMERA_TOPIC] == len(frames)
        assert b.start_ns == BAG_START_NS
        assert b.duration_ns == pytest.approx(1.9e9, abs=2)
    images = list(iter_images(bag))
    assert len(images) == len(frames)
    for (stamp, img, enc), fr in zip(images, frames):
        assert enc == "bgr8" and img.shape == fr.image.shape
        assert stamp == pytest.approx(BAG_START_NS * 1e-9 + fr.stamp, abs=1e-6)
        assert np.abs(img.astype(int) - fr.image.astype(int)).mean() < 3.0
        img[0, 0] = 0  # writable


def test_header_stamps_equal_bag_times(bag):
    with open_bag(bag) as b:
        n = 0
        for topic, _mt, ts, msg in b.messages():
            if hasattr(msg, "header"):
                assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == ts
                assert msg.header.frame_id == "camera"
                n += 1
        assert n == 40


def test_offline_stamps_are_the_nodes_seconds(bag):
    """iter_images and read_truth turn a header stamp into seconds the way the nodes do
    (stamps.stamp_to_sec), so a bag gives the same stamps offline and through the nodes
    (ns * 1e-9 differs from sec + nanosec * 1e-9 in the last bit on many stamps)."""
    from diver_follow.stamps import stamp_to_ns, stamp_to_sec

    with open_bag(bag) as b:
        heads = [msg.header.stamp for t, _mt, _ts, msg in b.messages([CAMERA_TOPIC])]
    want = [stamp_to_sec(h) for h in heads]
    assert want != [stamp_to_ns(h) * 1e-9 for h in heads]    # the bag tells the two apart
    got = [t for t, _img, _enc in iter_images(bag)]
    assert got == want and len(got) == 20
    assert [f.stamp for f in read_truth(bag)] == want


def test_independent_mcap_reader_agrees(bag, frames):
    with _mcap_file(bag).open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {CAMERA_TOPIC, TRUTH_TOPIC, INFO_TOPIC}
        assert summary.schemas[topics[CAMERA_TOPIC].schema_id].name == (
            "sensor_msgs/msg/CompressedImage")
        counts: dict[str, int] = {}
        times = []
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert message.log_time == message.publish_time
            msg = TYPESTORE.deserialize_cdr(message.data, schema.name)
            if channel.topic == CAMERA_TOPIC:
                times.append(message.log_time)
                h = msg.header
                assert h.stamp.sec * 1_000_000_000 + h.stamp.nanosec == message.log_time
                assert msg.format == "jpeg"
        assert counts == {CAMERA_TOPIC: 20, TRUTH_TOPIC: 20, INFO_TOPIC: 1}
        assert times == [BAG_START_NS + round(f.stamp * 1e9) for f in frames]
        assert summary.statistics.message_count == 41


def test_qos_metadata_says_best_effort(bag):
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    by_topic = {t["topic_metadata"]["name"]: t["topic_metadata"]
                for t in meta["topics_with_message_count"]}
    (cam,) = by_topic[CAMERA_TOPIC]["offered_qos_profiles"]
    assert cam["reliability"] == "best_effort"
    assert cam["history"] == "keep_last" and cam["depth"] == 5
    assert cam["durability"] == "volatile"
    assert cam["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert by_topic[TRUTH_TOPIC]["offered_qos_profiles"][0]["reliability"] == "reliable"
    # the same profile is in the MCAP channel metadata, as ros2 bag writes it
    with _mcap_file(bag).open("rb") as fh:
        chans = make_reader(fh).get_summary().channels.values()
        cam_ch = next(c for c in chans if c.topic == CAMERA_TOPIC)
        prof = yaml.safe_load(cam_ch.metadata["offered_qos_profiles"])
        assert prof[0]["reliability"] == "best_effort"
    with open_bag(bag) as b:
        assert b.qos(CAMERA_TOPIC)[0] == qos_profile("best_effort", 5)


def test_truth_and_info_round_trip(bag, frames):
    truth = read_truth(bag)
    assert len(truth) == len(frames)
    for got, fr in zip(truth, frames):
        assert got.stamp == pytest.approx(BAG_START_NS * 1e-9 + fr.stamp, abs=1e-6)
        assert [d.id for d in got.truth.divers] == [d.id for d in fr.truth.divers]
        for a, b in zip(got.truth.divers, fr.truth.divers):
            assert a.box == b.box and a.direction == b.direction
            assert a.kick_hz == pytest.approx(b.kick_hz, abs=1e-4)
            assert a.centre == pytest.approx(b.centre, abs=0.01)
            assert a.velocity == pytest.approx(b.velocity, abs=1e-3)
    info = read_info(bag)
    assert info.startswith(f"{INFO_PREFIX}, scene=two_divers, seed=5")


def test_empty_truth_means_no_diver(tmp_path):
    fr = list(render_scene("rigid_object_negative", seed=0, duration=0.3))
    write_scene_bag(tmp_path / "neg", fr)
    truth = read_truth(tmp_path / "neg")
    assert len(truth) == 3 and all(t.truth.divers == [] for t in truth)
    with open_bag(tmp_path / "neg") as b:
        for _, _, _, msg in b.messages([TRUTH_TOPIC]):
            assert list(msg.status) == []


def test_raw_images_round_trip_exactly(tmp_path, frames):
    path = tmp_path / "raw"
    counts = write_scene_bag(path, frames[:3], compressed=False)
    assert counts["/camera/image_raw"] == 3
    with open_bag(path) as b:
        assert b.topics["/camera/image_raw"] == "sensor_msgs/msg/Image"
        assert b.qos("/camera/image_raw")[0].reliability.name == "BEST_EFFORT"
    got = list(iter_images(path))
    for (_, img, enc), fr in zip(got, frames[:3]):
        assert enc == "bgr8" and np.array_equal(img, fr.image)


def test_write_refuses_to_clobber(tmp_path, frames):
    path = tmp_path / "b"
    write_scene_bag(path, frames[:2])
    with pytest.raises(BagError, match="exists already"):
        write_scene_bag(path, frames[:2])
    write_scene_bag(path, frames[:3], overwrite=True)
    with open_bag(path) as b:
        assert b.counts[CAMERA_TOPIC] == 3
    other = tmp_path / "notabag"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    with pytest.raises(BagError, match="does not look like a bag"):
        write_scene_bag(other, frames[:2], overwrite=True)
    assert (other / "keep.txt").exists()


# ----------------------------------------------------------------------------- errors


def test_missing_path(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        open_bag(tmp_path / "nope")
    with pytest.raises(BagError, match="no such bag"):
        list(iter_images(tmp_path / "nope"))


def test_folder_that_is_not_a_bag(tmp_path):
    d = tmp_path / "folder"
    d.mkdir()
    (d / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match=r"not a rosbag2 bag: no metadata.yaml \(contains: notes"):
        open_bag(d)
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(BagError, match="not a bag"):
        open_bag(f)


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.999])
def test_truncated_bag(bag, tmp_path, keep):
    d = tmp_path / "cut"
    shutil.copytree(bag, d)
    f = _mcap_file(d)
    size = f.stat().st_size
    with f.open("r+b") as fh:
        fh.truncate(int(size * keep))
    with pytest.raises(BagError, match="truncated or corrupt") as exc:
        list(iter_images(d))
    assert str(d) in str(exc.value)


@pytest.mark.parametrize("where", [0.0005, 0.3, 0.6])
def test_garbage_bytes(bag, tmp_path, where):
    d = tmp_path / "bad"
    shutil.copytree(bag, d)
    f = _mcap_file(d)
    size = f.stat().st_size
    junk = np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    with f.open("r+b") as fh:
        fh.seek(max(8, int(size * where)))
        fh.write(junk)
    with pytest.raises(BagError, match="truncated or corrupt"):
        list(iter_images(d))
    with pytest.raises(BagError, match="truncated or corrupt"):
        read_truth(d)


def test_bag_folder_without_metadata_or_a_bare_mcap_file(bag, tmp_path, frames):
    d = tmp_path / "nometa"
    shutil.copytree(bag, d)
    (d / "metadata.yaml").unlink()
    with open_bag(d) as b:  # the one .mcap inside is read directly
        assert b.counts[CAMERA_TOPIC] == len(frames)
        assert b.qos(CAMERA_TOPIC)[0].reliability.name == "BEST_EFFORT"
    assert len(list(iter_images(_mcap_file(d)))) == len(frames)


def test_missing_storage_file(bag, tmp_path):
    d = tmp_path / "nofile"
    shutil.copytree(bag, d)
    _mcap_file(d).unlink()
    with pytest.raises(BagError, match="cannot open bag"):
        open_bag(d)


def test_empty_bag(tmp_path):
    rec = BagRecorder(tmp_path / "empty", {CAMERA_TOPIC: "sensor_msgs/msg/CompressedImage"})
    assert rec.close() == {CAMERA_TOPIC: 0}
    with pytest.raises(BagError, match="empty"):
        list(iter_images(tmp_path / "empty"))
    with open_bag(tmp_path / "empty", allow_empty=True) as b:
        assert b.message_count == 0 and CAMERA_TOPIC in b.topics
    zero = tmp_path / "zero.mcap"
    zero.write_bytes(b"")
    with pytest.raises(BagError, match="empty"):
        open_bag(zero)


def test_bag_without_a_camera_topic(tmp_path):
    String = TYPESTORE.types["std_msgs/msg/String"]
    with BagRecorder(tmp_path / "chat", {"/chatter": "std_msgs/String"}) as rec:
        rec.write("/chatter", BAG_START_NS, String(data="hello"))
    with pytest.raises(BagError, match=r"no camera topic .* /chatter \[std_msgs/msg/String"):
        list(iter_images(tmp_path / "chat"))
    with pytest.raises(BagError, match="not in bag"):
        list(iter_images(tmp_path / "chat", topic="/camera/image_raw"))
    with pytest.raises(BagError, match="not an image topic"):
        list(iter_images(tmp_path / "chat", topic="/chatter"))
    with pytest.raises(BagError, match="no ground-truth topic"):
        read_truth(tmp_path / "chat")


# ----------------------------------------------------------------------------- recorder


def test_recorder_writes_objects_and_raw_cdr(tmp_path):
    Twist = TYPESTORE.types["geometry_msgs/msg/Twist"]
    Vector3 = TYPESTORE.types["geometry_msgs/msg/Vector3"]
    Point = TYPESTORE.types["geometry_msgs/msg/PointStamped"]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    path = tmp_path / "rec"
    rec = BagRecorder(path, {"/cmd_vel": "geometry_msgs/msg/Twist",
                             "/diver/position": "geometry_msgs/msg/PointStamped"})
    for i in range(5):
        tw = Twist(linear=Vector3(x=0.1 * i, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=-i))
        rec.write("/cmd_vel", BAG_START_NS + i * 100_000_000, tw)
    # what a ROS-side recorder hands over: CDR from rclpy.serialization.serialize_message
    pt = Point(header=Header(stamp=Time(sec=1, nanosec=5), frame_id="camera"),
               point=TYPESTORE.types["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0))
    cdr = TYPESTORE.serialize_cdr(pt, "geometry_msgs/msg/PointStamped")
    rec.write_raw("/diver/position", BAG_START_NS, bytes(cdr))
    with pytest.raises(BagError, match="was not declared"):
        rec.write("/nope", 0, tw)
    assert rec.close() == {"/cmd_vel": 5, "/diver/position": 1}
    with open_bag(path) as b:
        assert b.qos("/cmd_vel")[0].reliability.name == "RELIABLE"
        msgs = list(b.messages())
    assert [m[0] for m in msgs].count("/cmd_vel") == 5
    got = next(m[3] for m in msgs if m[0] == "/diver/position")
    assert (got.point.x, got.point.y, got.point.z) == (1.0, 2.0, 3.0)
    assert got.header.frame_id == "camera"
    assert [m[3].angular.z for m in msgs if m[0] == "/cmd_vel"] == [0, -1, -2, -3, -4]
    with pytest.raises(BagError, match="unknown message type"):
        BagRecorder(tmp_path / "bad", {"/x": "no_pkg/msg/Nothing"})
    assert not (tmp_path / "bad").exists()  # no half-made bag left behind


def test_decode_image_honours_step_and_encodings():
    Image = TYPESTORE.types["sensor_msgs/msg/Image"]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    hdr = Header(stamp=Time(sec=0, nanosec=0), frame_id="c")
    rgb = np.arange(4 * 3 * 3, dtype=np.uint8).reshape(4, 3, 3)
    padded = np.zeros((4, 12), dtype=np.uint8)
    padded[:, :9] = rgb.reshape(4, 9)
    msg = Image(header=hdr, height=4, width=3, encoding="rgb8", is_bigendian=0, step=12,
                data=padded.reshape(-1))
    img, enc = decode_image(msg, "sensor_msgs/msg/Image")
    assert enc == "bgr8" and np.array_equal(img, rgb[..., ::-1])
    m16 = np.array([[1, 256], [513, 65535]], dtype=">u2")
    msg = Image(header=hdr, height=2, width=2, encoding="mono16", is_bigendian=1, step=4,
                data=np.frombuffer(m16.tobytes(), dtype=np.uint8))
    img, enc = decode_image(msg, "sensor_msgs/msg/Image")
    assert enc == "mono16" and img.tolist() == [[1, 256], [513, 65535]]
    msg = Image(header=hdr, height=2, width=2, encoding="mono8", is_bigendian=0, step=1,
                data=np.zeros(4, dtype=np.uint8))
    with pytest.raises(BagError, match="step: 1 is less than"):
        decode_image(msg, "sensor_msgs/msg/Image")


# ----------------------------------------------------------------------------- bags/


@pytest.mark.parametrize("name", sorted(DEFAULT_BAGS))
def test_committed_bags(name):
    scene, seed, duration, _q = DEFAULT_BAGS[name]
    path = BAGS / name
    n = int(round(duration * DEFAULT_FPS))
    size = sum(f.stat().st_size for f in path.iterdir())
    assert size < 4.2e6
    with open_bag(path) as b:
        assert b.topics[CAMERA_TOPIC] == "sensor_msgs/msg/CompressedImage"
        assert b.counts == {CAMERA_TOPIC: n, TRUTH_TOPIC: n, INFO_TOPIC: 1}
        assert b.qos(CAMERA_TOPIC)[0].reliability.name == "BEST_EFFORT"
    assert read_info(path).startswith(f"{INFO_PREFIX}, scene={scene}, seed={seed}")
    truth = read_truth(path)
    with_diver = sum(1 for t in truth if t.truth.divers)
    if scene.endswith("_negative"):
        assert with_diver == 0
    else:
        assert with_diver > 0.8 * n
    first = next(iter_images(path))
    assert first[1].shape == (576, 768, 3) and first[2] == "bgr8"


def test_committed_bags_total_size():
    total = sum(f.stat().st_size for f in BAGS.rglob("*") if f.is_file())
    assert total < 15e6
