"""Image conversion: every encoding round-trips, padding and endianness honoured,
and every malformed case raises ImageFormatError naming the field."""

import sys
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from diver_follow import image as im

RNG = np.random.default_rng(7)
H, W = 6, 10


def sample(encoding):
    e = im.encoding_info(encoding)
    shape = (H, W) if e.channels == 1 else (H, W, e.channels)
    if e.dtype.kind == "f":
        return RNG.random(shape).astype(e.dtype)
    info = np.iinfo(e.dtype)
    return RNG.integers(0, info.max, size=shape, dtype=e.dtype)


def blank():
    return SimpleNamespace(header=None, height=0, width=0, encoding="", is_bigendian=0,
                           step=0, data=b"")


def padded(arr, encoding, pad=6, big=False):
    """An Image-shaped message with `pad` junk bytes per row, in either byte order."""
    e = im.encoding_info(encoding)
    a = arr.astype(arr.dtype.newbyteorder(">" if big else "<"))
    rows = a.reshape(H, -1).view(np.uint8)
    junk = np.full((H, pad), 0xAB, np.uint8)
    data = np.hstack([rows, junk]).tobytes()
    return SimpleNamespace(height=H, width=W, encoding=encoding, is_bigendian=int(big),
                           step=W * e.bytes_per_pixel + pad, data=data)


@pytest.mark.parametrize("encoding", im.SUPPORTED_ENCODINGS)
def test_round_trip_every_encoding(encoding):
    arr = sample(encoding)
    msg = im.numpy_to_image(arr, encoding, msg=blank())
    assert isinstance(msg.data, bytes)
    assert msg.step == W * im.encoding_info(encoding).bytes_per_pixel
    back = im.image_to_numpy(msg)
    assert back.dtype == arr.dtype and back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)


@pytest.mark.parametrize("encoding", im.SUPPORTED_ENCODINGS)
@pytest.mark.parametrize("big", [False, True])
def test_padded_rows_and_byte_order(encoding, big):
    arr = sample(encoding)
    back = im.image_to_numpy(padded(arr, encoding, big=big))
    np.testing.assert_array_equal(back, arr)
    assert back.dtype.isnative or back.dtype.itemsize == 1


def test_big_endian_mono16_values():
    arr = np.array([[0x0102, 0xFF00]], np.uint16)
    msg = SimpleNamespace(height=1, width=2, encoding="mono16", is_bigendian=1, step=4,
                          data=bytes([0x01, 0x02, 0xFF, 0x00]))
    np.testing.assert_array_equal(im.image_to_numpy(msg), arr)
    msg.is_bigendian = 0
    np.testing.assert_array_equal(im.image_to_numpy(msg), arr.byteswap())


def test_luminance_matches_opencv():
    bgr = sample("bgr8")
    want = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    for enc, arr in [("bgr8", bgr), ("rgb8", bgr[:, :, ::-1].copy()),
                     ("bgra8", cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)),
                     ("rgba8", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA))]:
        lum = im.to_luminance(padded(arr, enc))
        np.testing.assert_array_equal(lum, want)
    mono = sample("mono8")
    np.testing.assert_array_equal(im.to_luminance(im.numpy_to_image(mono, "mono8", msg=blank())),
                                  mono)


def test_yuv_luminance_is_the_y_bytes():
    y = RNG.integers(0, 255, (H, W), dtype=np.uint8)
    uv = RNG.integers(0, 255, (H, W), dtype=np.uint8)
    uyvy = np.stack([uv, y], axis=2)
    yuyv = np.stack([y, uv], axis=2)
    np.testing.assert_array_equal(im.to_luminance(padded(uyvy, "yuv422")), y)
    np.testing.assert_array_equal(im.to_luminance(padded(yuyv, "yuv422_yuy2")), y)
    assert im.to_bgr(padded(uyvy, "yuv422")).shape == (H, W, 3)


def test_sixteen_bit_and_float_luminance():
    m16 = np.array([[0, 65535]], np.uint16)
    msg = im.numpy_to_image(m16, "16UC1", msg=blank())
    np.testing.assert_allclose(im.to_luminance(msg), [[0.0, 255.0]], atol=1e-3)
    f = np.array([[np.nan, 0.5]], np.float32)
    out = im.to_luminance(im.numpy_to_image(f, "32FC1", msg=blank()))
    assert np.all(np.isfinite(out)) and out[0, 1] == 0.5


@pytest.mark.parametrize("encoding", ["32FC1", "64FC1"])
def test_float_luminance_is_clipped_and_non_finite_replaced(encoding):
    dt = im.encoding_info(encoding).dtype
    big = float(np.finfo(dt).max)
    f = np.array([[np.nan, np.inf, -np.inf, big, -big, 0.5, 1e6, -3.0]], dt)
    out = im.to_luminance(im.numpy_to_image(f, encoding, msg=blank()))
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, [[0.0, im.FLOAT_MAX, 0.0, im.FLOAT_MAX, 0.0, 0.5,
                                         im.FLOAT_MAX, 0.0]])
    assert np.isfinite(im.to_bgr(im.numpy_to_image(f, encoding, msg=blank()))).all()


@pytest.mark.parametrize("encoding", ["mono16", "16UC1"])
def test_sixteen_bit_luminance_stays_in_0_255(encoding):
    m16 = np.array([[0, 1, 32768, 65535]], np.uint16)
    out = im.to_luminance(im.numpy_to_image(m16, encoding, msg=blank()))
    assert out.dtype == np.float32 and out.min() >= 0.0 and out.max() <= 255.0


def test_compressed_round_trip_and_gray_path():
    bgr = np.zeros((48, 64, 3), np.uint8)
    cv2.rectangle(bgr, (10, 10), (40, 30), (200, 100, 50), -1)
    for fmt in ("jpeg", "png"):
        msg = SimpleNamespace(format=fmt, data=im.encode_compressed(bgr, fmt, 95))
        out = im.compressed_to_numpy(msg)
        assert out.shape == bgr.shape
        assert np.abs(out.astype(int) - bgr).mean() < 3
        gray = im.luminance_of(msg)
        assert gray.shape == (48, 64)


@pytest.mark.parametrize("field,change,needle", [
    ("encoding", {"encoding": "bayer_lol8"}, "encoding"),
    ("data short", {"data": b"\0" * 10}, "data"),
    ("data long", {"data": b"\0" * (H * W * 3 + 1)}, "data"),
    ("step small", {"step": W * 3 - 1}, "step"),
    ("zero", {"width": 0}, "zero size"),
    ("absurd", {"height": 10**6}, "absurd"),
    ("odd yuv", {"encoding": "yuv422", "width": 5, "step": 10, "data": b"\0" * (H * 10)},
     "odd"),
    ("not int", {"height": "six"}, "height"),
])
def test_malformed_images_name_the_field(field, change, needle):
    msg = SimpleNamespace(height=H, width=W, encoding="bgr8", is_bigendian=0, step=W * 3,
                          data=b"\0" * (H * W * 3))
    for k, v in change.items():
        setattr(msg, k, v)
    with pytest.raises(im.ImageFormatError, match=needle):
        im.to_luminance(msg)


def test_malformed_compressed():
    with pytest.raises(im.ImageFormatError, match="format"):
        im.compressed_to_numpy(SimpleNamespace(format="webp", data=b"x"))
    with pytest.raises(im.ImageFormatError, match="empty"):
        im.compressed_to_numpy(SimpleNamespace(format="jpeg", data=b""))
    with pytest.raises(im.ImageFormatError, match="do not decode"):
        im.compressed_to_numpy(SimpleNamespace(format="jpeg", data=b"notajpeg" * 10))


def _claiming(fmt: str, w: int, h: int) -> bytes:
    """A real small png/jpeg whose header is rewritten to claim w x h px."""
    import struct
    import zlib

    ok, enc = cv2.imencode("." + fmt, np.full((16, 24, 3), 90, np.uint8))
    b = bytearray(enc.tobytes())
    if fmt == "png":
        b[16:24] = struct.pack(">II", w, h)
        b[29:33] = struct.pack(">I", zlib.crc32(bytes(b[12:29])) & 0xFFFFFFFF)
        return bytes(b)
    i = b.index(b"\xff\xc0")
    b[i + 5:i + 9] = struct.pack(">HH", h, w)
    return bytes(b)


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_a_compressed_frame_claiming_a_huge_size_is_refused_before_decoding(fmt):
    """A few hundred bytes of png or jpeg whose header claims 60000 x 60000 px, 30000 x
    30000 (0.9 Gpx: under OpenCV's own limit of 2^30 px, 2.7 GB as bgr8) or a side over
    MAX_SIDE are refused from the header and never decoded: decoding first could take the
    node's memory before any check. A frame of a sane size still decodes."""
    ext = "png" if fmt == "png" else "jpg"
    for w, h in ((60000, 60000), (30000, 30000), (16385, 100)):
        msg = SimpleNamespace(format=fmt, data=_claiming(ext, w, h))
        assert im.compressed_size(np.frombuffer(msg.data, np.uint8)) == (w, h)
        with pytest.raises(im.ImageFormatError, match=f"header says {w}x{h} px"):
            im.decode_compressed(msg)
        with pytest.raises(im.ImageFormatError, match="not decoded"):
            im.compressed_to_numpy(msg)
    ok = SimpleNamespace(format=fmt, data=_claiming(ext, 24, 16))
    img, enc = im.decode_compressed(ok)
    assert img.shape == (16, 24, 3) and enc == "bgr8"


def test_a_jpeg_header_behind_large_segments_is_still_found():
    """The frame header may follow any number of large segments (two 64 KiB APP1 blocks
    here: a first version read only the first 64 KiB, and a jpeg claiming 60000 x 16000
    px passed unchecked); a jpeg or png whose header cannot be found is not decoded."""
    import struct

    big = _claiming("jpg", 60000, 16000)
    app1 = b"\xff\xe1" + struct.pack(">H", 65535) + bytes(65533)
    padded = big[:2] + app1 + app1 + big[2:]
    assert im.compressed_size(np.frombuffer(padded, np.uint8)) == (60000, 16000)
    with pytest.raises(im.ImageFormatError, match="header says 60000x16000"):
        im.decode_compressed(SimpleNamespace(format="jpeg", data=padded))
    small = _claiming("jpg", 24, 16)
    img, _ = im.decode_compressed(SimpleNamespace(format="jpeg",
                                                  data=small[:2] + app1 + small[2:]))
    assert img.shape == (16, 24, 3)
    headless = b"\xff\xd8" + app1 + b"\xff\xda\x00\x08" + bytes(100)
    with pytest.raises(im.ImageFormatError, match="without a frame header"):
        im.decode_compressed(SimpleNamespace(format="jpeg", data=headless))
    with pytest.raises(im.ImageFormatError, match="IHDR"):
        im.decode_compressed(SimpleNamespace(format="png", data=b"\x89PNG\r\n\x1a\n" + bytes(40)))


def test_numpy_to_image_rejects_wrong_shape_or_dtype():
    with pytest.raises(im.ImageFormatError, match="shape"):
        im.numpy_to_image(np.zeros((4, 4), np.uint8), "bgr8", msg=blank())
    with pytest.raises(im.ImageFormatError, match="dtype"):
        im.numpy_to_image(np.zeros((4, 4), np.float64), "mono8", msg=blank())


def test_real_rclpy_message_round_trip():
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    arr = sample("bgr8")
    msg = im.numpy_to_image(arr, "bgr8")
    assert isinstance(msg, sensor_msgs.Image)
    assert msg.is_bigendian == (sys.byteorder == "big")
    np.testing.assert_array_equal(im.image_to_numpy(msg), arr)


def _node_and_offline(msg, msgtype="sensor_msgs/msg/Image"):
    """The luminance the detector node computes from ``msg`` and the one the offline tools
    compute from the same message read out of a bag (``bags.decode_image`` then
    ``image.luminance``)."""
    from diver_follow.bags import decode_image

    img, _enc = decode_image(msg, msgtype)
    return im.luminance_of(msg), im.luminance(img)


@pytest.mark.parametrize("encoding", ["mono8", "8UC1", "mono16", "16UC1", "bgr8", "rgb8",
                                      "bgra8", "rgba8", "32FC1", "64FC1"])
@pytest.mark.parametrize("big", [False, True])
def test_node_and_offline_paths_give_the_same_luminance(encoding, big):
    arr = sample(encoding)
    if arr.dtype.kind == "f":
        arr = arr * 3000.0 - 500.0          # negative and above 255: clipped the same way
        arr.flat[:3] = [np.nan, np.inf, -np.inf]
    msg = padded(arr, encoding, big=big)
    msg.data = np.frombuffer(msg.data, np.uint8)   # as rosbags gives it
    node, offline = _node_and_offline(msg)
    assert node.dtype == offline.dtype and node.shape == (H, W)
    np.testing.assert_array_equal(node, offline)
    assert np.isfinite(node).all() and node.min() >= 0
    if encoding in ("mono16", "16UC1"):
        assert node.max() <= 255.0


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_node_and_offline_paths_agree_on_compressed_frames(fmt):
    bgr = np.random.default_rng(3).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    bgr = cv2.GaussianBlur(bgr, (5, 5), 1.0)
    msg = SimpleNamespace(format=fmt, data=im.encode_compressed(bgr, fmt, 60))
    node, offline = _node_and_offline(msg, "sensor_msgs/msg/CompressedImage")
    np.testing.assert_array_equal(node, offline)
    m16 = (np.arange(48 * 64, dtype=np.uint16).reshape(48, 64) * 21)
    ok, buf = cv2.imencode(".png", m16)
    msg = SimpleNamespace(format="png", data=buf.tobytes())
    node, offline = _node_and_offline(msg, "sensor_msgs/msg/CompressedImage")
    np.testing.assert_array_equal(node, offline)
    assert node.dtype == np.float32 and 250.0 < node.max() <= 255.0


@pytest.mark.parametrize("frame,encoding,needle", [
    (np.zeros((4, 4), np.int32), None, "dtype"),
    (np.zeros((4, 4, 5), np.uint8), None, "shape"),
    (np.zeros((4, 4, 2), np.uint8), None, "yuv422"),
])
def test_luminance_rejects_frames_it_cannot_read(frame, encoding, needle):
    with pytest.raises(im.ImageFormatError, match=needle):
        im.luminance(frame, encoding)
