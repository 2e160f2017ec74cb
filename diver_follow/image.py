"""sensor_msgs/Image and CompressedImage <-> numpy, without cv_bridge.

Works on any message-shaped object (rclpy messages, rosbags messages, test doubles) that
has the fields of ``sensor_msgs/Image`` (height, width, encoding, is_bigendian, step,
data) or ``sensor_msgs/CompressedImage`` (format, data). Only ``numpy_to_image`` builds a
real rclpy message, and it imports ``sensor_msgs`` lazily.

Every malformed input raises :class:`ImageFormatError`, whose message names the field.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import cv2
import numpy as np


class ImageFormatError(ValueError):
    """A frame cannot be decoded; the message names the offending field."""


@dataclass(frozen=True)
class Encoding:
    name: str
    dtype: np.dtype
    channels: int
    # bytes per pixel in the packed row (yuv422 packs 2 bytes per pixel)
    bytes_per_pixel: int


_ENCODINGS = {
    e.name: e
    for e in [
        Encoding("mono8", np.dtype(np.uint8), 1, 1),
        Encoding("8UC1", np.dtype(np.uint8), 1, 1),
        Encoding("mono16", np.dtype(np.uint16), 1, 2),
        Encoding("16UC1", np.dtype(np.uint16), 1, 2),
        Encoding("32FC1", np.dtype(np.float32), 1, 4),
        Encoding("64FC1", np.dtype(np.float64), 1, 8),
        Encoding("rgb8", np.dtype(np.uint8), 3, 3),
        Encoding("bgr8", np.dtype(np.uint8), 3, 3),
        Encoding("8UC3", np.dtype(np.uint8), 3, 3),
        Encoding("rgba8", np.dtype(np.uint8), 4, 4),
        Encoding("bgra8", np.dtype(np.uint8), 4, 4),
        # packed 4:2:2, 2 bytes per pixel: UYVY ("yuv422", ROS' name) and YUYV
        Encoding("yuv422", np.dtype(np.uint8), 2, 2),
        Encoding("yuv422_yuy2", np.dtype(np.uint8), 2, 2),
    ]
}

SUPPORTED_ENCODINGS = tuple(_ENCODINGS)
MAX_SIDE = 16384          # larger images are rejected as absurd
MAX_BYTES = 512 * 2**20   # 512 MiB per frame
# The luminance of a float image (32FC1, 64FC1) is its value clipped to [0, FLOAT_MAX];
# NaN and -inf become 0, +inf becomes FLOAT_MAX. 16-bit images map 0-65535 to 0-255.
FLOAT_MAX = 65535.0
_SYS_BIG = sys.byteorder == "big"


def encoding_info(encoding: str) -> Encoding:
    try:
        return _ENCODINGS[encoding]
    except KeyError:
        raise ImageFormatError(
            f"encoding: unsupported {encoding!r}; supported: {', '.join(SUPPORTED_ENCODINGS)}"
        ) from None


def _buffer(data) -> np.ndarray:
    """The message's data as a flat uint8 array, without copying where possible."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8) if data.dtype != np.uint8 else data.reshape(-1)
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except TypeError:
        # a list of ints (some test doubles); this copies
        try:
            return np.asarray(data, dtype=np.uint8).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ImageFormatError(f"data: not a byte buffer ({type(data).__name__})") from exc


def check_image(msg) -> Encoding:
    """Validate the geometry fields of an Image message; return its encoding."""
    try:
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
    except (AttributeError, TypeError, ValueError) as exc:
        raise ImageFormatError(f"height/width/step: missing or not integers ({exc})") from exc
    enc = encoding_info(getattr(msg, "encoding", ""))
    if h <= 0 or w <= 0:
        raise ImageFormatError(f"height/width: zero size ({w}x{h})")
    if h > MAX_SIDE or w > MAX_SIDE:
        raise ImageFormatError(f"height/width: absurd size {w}x{h} (max side {MAX_SIDE})")
    if enc.name.startswith("yuv422") and w % 2:
        raise ImageFormatError(f"width: {w} is odd, which {enc.name} cannot pack")
    row = w * enc.bytes_per_pixel
    if step < row:
        raise ImageFormatError(
            f"step: {step} is less than width*bytes_per_pixel = {w}*{enc.bytes_per_pixel} = {row}"
        )
    if h * step > MAX_BYTES:
        raise ImageFormatError(f"height*step: {h * step} bytes exceeds {MAX_BYTES}")
    n = len(msg.data)
    if n != h * step:
        what = "shorter" if n < h * step else "longer"
        raise ImageFormatError(
            f"data: {n} bytes is {what} than height*step = {h}*{step} = {h * step}")
    return enc


def image_to_numpy(msg) -> np.ndarray:
    """Decode an Image to an array (H, W) or (H, W, C) in the encoding's native layout.

    Row padding (``step``) is removed and big-endian data is brought to the native byte
    order. The result may be a read-only view of the message buffer; copy it to modify.
    yuv422 encodings come back as (H, W, 2) uint8 packed pairs.
    """
    enc = check_image(msg)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = _buffer(msg.data)
    rows = buf.reshape(h, step)[:, : w * enc.bytes_per_pixel]
    if enc.dtype.itemsize > 1:
        big = bool(msg.is_bigendian)
        dt = enc.dtype.newbyteorder(">" if big else "<")
        if not rows.flags.c_contiguous or (rows.ctypes.data % enc.dtype.itemsize):
            rows = np.ascontiguousarray(rows)
        arr = rows.view(dt)
        if big != _SYS_BIG:
            arr = arr.astype(enc.dtype)
    else:
        arr = rows
    if enc.channels == 1:
        return arr.reshape(h, w)
    return arr.reshape(h, w, enc.channels)


def numpy_to_image(array: np.ndarray, encoding: str, header=None, msg=None):
    """Build a ``sensor_msgs/Image`` (tightly packed, native byte order).

    ``msg`` may be an existing message object to fill (any Image-shaped object); by default
    a new rclpy ``sensor_msgs.msg.Image`` is created. ``msg.data`` is set from
    ``array.tobytes()``: assigning a list or array would copy element by element.
    """
    enc = encoding_info(encoding)
    a = np.asarray(array)
    want_ndim = 2 if enc.channels == 1 else 3
    if a.ndim != want_ndim or (want_ndim == 3 and a.shape[2] != enc.channels):
        want = "(H, W)" if want_ndim == 2 else f"(H, W, {enc.channels})"
        raise ImageFormatError(f"encoding: {encoding} needs shape {want}, got {a.shape}")
    if a.dtype != enc.dtype:
        raise ImageFormatError(f"encoding: {encoding} needs dtype {enc.dtype}, got {a.dtype}")
    if msg is None:
        from sensor_msgs.msg import Image

        msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = _SYS_BIG
    msg.step = int(a.shape[1] * enc.bytes_per_pixel)
    msg.data = np.ascontiguousarray(a).tobytes()
    return msg


def to_bgr(msg) -> np.ndarray:
    """Decode an Image into a BGR uint8 array (for drawing and video)."""
    return _bgr(image_to_numpy(msg), msg.encoding)


def _bgr(arr: np.ndarray, e: str) -> np.ndarray:
    """A decoded Image array (``image_to_numpy``) of encoding ``e`` as BGR uint8."""
    if e in ("bgr8", "8UC3"):
        return arr
    if e == "rgb8":
        return cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    if e == "bgra8":
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2BGR)
    if e == "rgba8":
        return cv2.cvtColor(arr, cv2.COLOR_RGBA2BGR)
    if e == "yuv422":
        return cv2.cvtColor(np.ascontiguousarray(arr), cv2.COLOR_YUV2BGR_UYVY)
    if e == "yuv422_yuy2":
        return cv2.cvtColor(np.ascontiguousarray(arr), cv2.COLOR_YUV2BGR_YUY2)
    return cv2.cvtColor(_gray8(arr, e), cv2.COLOR_GRAY2BGR)


def to_bgr8(frame: np.ndarray) -> np.ndarray:
    """A writable BGR uint8 copy of a decoded frame (grey, BGR or BGRA; uint8, uint16 or
    float, as ``decode_frame`` gives them), for drawing and video: 16-bit keeps its high
    byte, float in [0, 1] is scaled by 255 and any other float frame by its own maximum."""
    a = _gray8(np.asarray(frame), "")
    if a.ndim == 2:
        return cv2.cvtColor(a, cv2.COLOR_GRAY2BGR)
    if a.ndim == 3 and a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_BGRA2BGR)
    if a.ndim == 3 and a.shape[2] == 3:
        return np.array(a, copy=True)
    raise ImageFormatError(f"shape: a frame is (H, W), (H, W, 3) or (H, W, 4), not {a.shape}")


def _gray8(arr: np.ndarray, encoding: str) -> np.ndarray:
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype == np.uint16:
        return (arr >> 8).astype(np.uint8)
    # float: values in [0, 1] are intensities; anything else is scaled by its own range
    f = _bounded_float(arr)
    hi = float(f.max()) if f.size else 1.0
    scale = 255.0 if hi <= 1.0 else 255.0 / max(hi, 1e-12)
    return np.clip(f * scale, 0, 255).astype(np.uint8)


def _bounded_float(arr: np.ndarray) -> np.ndarray:
    """A float image as float32 in [0, FLOAT_MAX]: NaN and -inf -> 0, +inf -> FLOAT_MAX."""
    f = np.clip(arr, 0.0, FLOAT_MAX).astype(np.float32)   # NaN stays NaN through clip
    np.nan_to_num(f, copy=False, nan=0.0)
    return f


def luminance(frame: np.ndarray, encoding: str | None = None) -> np.ndarray:
    """The luminance of a decoded frame as a 2-D array: uint8 for 8-bit frames, else float32.

    ``frame`` is (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA, in uint8, uint16 or float;
    ``encoding`` "rgb8"/"rgba8" says the channels are RGB/RGBA, "yuv422" (UYVY) or
    "yuv422_yuy2" (YUYV) that an (H, W, 2) uint8 frame is packed 4:2:2 (its Y bytes are the
    luminance). Every value is finite and bounded: uint8 in 0-255 (grey returned as is,
    colour through one ``cv2.cvtColor``); 16-bit as float32 in 0-255 (0-65535 scaled, the
    fractions kept); float as float32 clipped to [0, FLOAT_MAX] with NaN and -inf set to 0
    and +inf to FLOAT_MAX. Any other shape or dtype raises ImageFormatError.
    """
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[2] == 2 and a.dtype == np.uint8:
        if encoding == "yuv422":        # U Y V Y: luma at odd bytes
            return a[:, :, 1]
        if encoding == "yuv422_yuy2":   # Y U Y V: luma at even bytes
            return a[:, :, 0]
        raise ImageFormatError(f"encoding: a 2-channel frame is packed yuv422 or yuv422_yuy2,"
                               f" not {encoding!r}")
    if a.dtype.kind == "f":
        a = _bounded_float(a)
    elif a.dtype not in (np.uint8, np.uint16):
        raise ImageFormatError(f"dtype: a {a.dtype} frame has no luminance "
                               "(uint8, uint16 or float)")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 3 and a.shape[2] in (3, 4):
        rgb = encoding in ("rgb8", "rgba8")
        code = {(3, False): cv2.COLOR_BGR2GRAY, (3, True): cv2.COLOR_RGB2GRAY,
                (4, False): cv2.COLOR_BGRA2GRAY, (4, True): cv2.COLOR_RGBA2GRAY}
        a = cv2.cvtColor(a, code[(a.shape[2], rgb)])
    elif a.ndim != 2:
        raise ImageFormatError(f"shape: a frame is (H, W), (H, W, 3) or (H, W, 4), "
                               f"not {a.shape}")
    if a.dtype == np.uint16:
        return a.astype(np.float32) * np.float32(255.0 / 65535.0)
    return a


def to_luminance(msg) -> np.ndarray:
    """The luminance (as :func:`luminance`) of an Image message.

    This is the detector's hot path: mono8 is a view of the buffer, colour goes through
    one ``cv2.cvtColor``, and packed YUV takes its Y bytes without any conversion.
    """
    return luminance(image_to_numpy(msg), msg.encoding)


_COMPRESSED_OK = ("jpeg", "jpg", "png")


def _compressed_buffer(msg) -> np.ndarray:
    fmt = str(getattr(msg, "format", "")).lower()
    if not any(k in fmt for k in _COMPRESSED_OK):
        raise ImageFormatError(f"format: unsupported compressed format {msg.format!r}"
                               " (jpeg or png)")
    buf = _buffer(msg.data)
    if buf.size == 0:
        raise ImageFormatError("data: empty compressed image")
    size = compressed_size(buf)
    if size is not None:
        w, h = size
        # what it would decode to, at worst 4 channels of 16 bits: a few kB of png can
        # claim gigapixels, and decoding it first would take the memory before any check
        if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE) or w * h * 8 > MAX_BYTES:
            raise ImageFormatError(f"data: the {msg.format!r} header says {w}x{h} px, beyond "
                                   f"{MAX_SIDE} px a side or {MAX_BYTES >> 20} MiB decoded; "
                                   "not decoded")
    return buf


def compressed_size(buf) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR or a JPEG's start-of-frame header, without
    decoding (the JPEG's segments are followed through the whole buffer, without a copy);
    None when the bytes are neither format. A PNG or JPEG whose header cannot be found
    before its data raises ImageFormatError: it cannot be sized, so it is not decoded."""
    b = memoryview(np.ascontiguousarray(buf, np.uint8)).cast("B")
    n = len(b)
    if bytes(b[:8]) == b"\x89PNG\r\n\x1a\n":
        if n < 24 or bytes(b[12:16]) != b"IHDR":
            raise ImageFormatError("data: a png without its IHDR header first")
        return int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big")
    if bytes(b[:2]) != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= n:
        if b[i] != 0xFF:
            break
        marker = b[i + 1]
        if marker == 0xFF:                 # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:
            i += 2                         # markers without a length
            continue
        seg = int.from_bytes(b[i + 2:i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > n:
                break
            return int.from_bytes(b[i + 7:i + 9], "big"), int.from_bytes(b[i + 5:i + 7], "big")
        if marker in (0xD8, 0xD9, 0xDA) or seg < 2:   # a new image, the end, or scan data
            break
        i += 2 + seg
    raise ImageFormatError("data: a jpeg without a frame header before its image data")


def compressed_to_numpy(msg) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` (jpeg/png) to BGR uint8 (for drawing)."""
    buf = _compressed_buffer(msg)
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if img is None:
        raise ImageFormatError(f"data: {buf.size} bytes do not decode as {msg.format!r}")
    return img


def decode_compressed(msg) -> tuple[np.ndarray, str]:
    """Decode a ``sensor_msgs/CompressedImage`` (jpeg/png) at its own depth: (array, encoding)
    with colour as BGR ("bgr8", or "bgr16" for a 16-bit png) and grey as "mono8"/"mono16"."""
    buf = _compressed_buffer(msg)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None:
        raise ImageFormatError(f"data: {buf.size} bytes do not decode as {msg.format!r}")
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    sixteen = img.dtype == np.uint16
    if img.ndim == 3:
        return img, "bgr16" if sixteen else "bgr8"
    return img, "mono16" if sixteen else "mono8"


def compressed_luminance(msg) -> np.ndarray:
    """The luminance (as :func:`luminance`) of a compressed frame decoded by
    :func:`decode_compressed`."""
    return luminance(decode_compressed(msg)[0])


def decode_frame(msg) -> tuple[np.ndarray, str]:
    """An Image or CompressedImage as a writable array and its encoding, for the offline
    tools: colour as BGR ("bgr8"; "bgr16" from a 16-bit png), grey as "mono8"/"mono16",
    float grey as "32FC1"/"64FC1". ``luminance(array)`` equals ``luminance_of(msg)`` for
    every encoding except packed YUV, which decodes to BGR (its luminance is then that of
    the BGR image, within a grey level or two of the Y bytes the node reads).
    """
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):
        return decode_compressed(msg)
    arr = image_to_numpy(msg)
    e = msg.encoding
    if e in ("mono8", "8UC1"):
        return arr.copy(), "mono8"
    if e in ("mono16", "16UC1"):
        return arr.astype(np.uint16, copy=True), "mono16"
    if e in ("32FC1", "64FC1"):
        return arr.copy(), e
    return np.array(_bgr(arr, e), dtype=np.uint8, copy=True), "bgr8"


def encode_compressed(bgr: np.ndarray, fmt: str = "jpeg", quality: int = 80) -> bytes:
    ext = ".png" if fmt == "png" else ".jpg"
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext == ".jpg" else []
    ok, enc = cv2.imencode(ext, bgr, params)
    if not ok:
        raise ImageFormatError(f"format: OpenCV could not encode {fmt}")
    return enc.tobytes()


def luminance_of(msg) -> np.ndarray:
    """Luminance of either message type (dispatch on the presence of ``format``)."""
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):
        return compressed_luminance(msg)
    return to_luminance(msg)
