"""Built-in EXR and PNG encoders (numpy and zlib only), for Blenders whose
Python has no OpenImageIO module (Blender 4.x: the libraries are there, the
Python binding is not).

They write what ``outputs.write_image_file`` writes through OpenImageIO,
pixel for pixel:

- OpenEXR 2 single-part scanline files, ZIP compression (blocks of 16
  scanlines, OpenEXR's byte split and delta predictor, then zlib), any number
  of channels with any names (stored sorted by name, as OpenEXR requires),
  each HALF or FLOAT; half values are numpy's float32 -> float16 rounding
  (round to nearest even), the same as OpenEXR's ``half``.
- PNG, 8 or 16 bits, 1 to 4 channels (grey, grey + alpha, RGB, RGBA), no
  colour or gamma chunk (non-colour data stored as it is).

Both take top-down pixel arrays (row 0 is the top of the image) and return
the file's bytes; the caller writes them (atomically). Output depends only on
the input: same pixels, same bytes.
"""
from __future__ import annotations

import concurrent.futures
import os
import struct
import zlib

import numpy as np

_EXR_MAGIC = 20000630
_EXR_LONG_NAMES = 0x400  # version flag: names longer than 31 bytes
_EXR_HALF, _EXR_FLOAT = 1, 2
_EXR_ZIP = 3
_EXR_ZIP_LINES = 16
_ZLIB_LEVEL = 6


def _attr(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def _zip_block(raw: bytes) -> bytes:
    """OpenEXR's ZIP compressor: even bytes then odd bytes, a byte-wise delta
    predictor, zlib. Returns ``raw`` itself where that is not smaller (the
    format stores such blocks uncompressed)."""
    u = np.frombuffer(raw, dtype=np.uint8)
    split = np.concatenate([u[0::2], u[1::2]])
    d = split.copy()
    # OpenEXR's d = (x[i] - x[i-1] + 384) & 255, in wrapping uint8 arithmetic.
    np.subtract(split[1:], split[:-1], out=d[1:])
    d[1:] += 128
    packed = zlib.compress(d.tobytes(), _ZLIB_LEVEL)
    return packed if len(packed) < len(raw) else raw


def encode_exr(pixels, channel_names, half: bool = False) -> bytes:
    """EXR file bytes for ``pixels`` (h, w, C) float32, TOP-DOWN rows, with
    ``channel_names`` (C unique names) and HALF (``half``) or FLOAT samples."""
    px = np.asarray(pixels, dtype=np.float32)
    h, w, c = px.shape
    names = [str(n) for n in channel_names]
    if len(names) != c:
        raise ValueError(f"{len(names)} channel names given for {c} channels")
    order = sorted(range(c), key=lambda i: names[i].encode())  # OpenEXR's channel order
    sample = np.dtype("<f2") if half else np.dtype("<f4")
    pixel_type = _EXR_HALF if half else _EXR_FLOAT

    chlist = b"".join(names[i].encode() + b"\0" + struct.pack("<iB3xii", pixel_type, 0, 1, 1) for i in order) + b"\0"
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    header = b"".join([
        _attr("channels", "chlist", chlist),
        _attr("compression", "compression", bytes([_EXR_ZIP])),
        _attr("dataWindow", "box2i", box),
        _attr("displayWindow", "box2i", box),
        _attr("lineOrder", "lineOrder", bytes([0])),
        _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
        _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0)),
        _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)),
    ]) + b"\0"
    flags = _EXR_LONG_NAMES if any(len(n.encode()) > 31 for n in names) else 0
    prefix = struct.pack("<ii", _EXR_MAGIC, 2 | flags) + header

    # Scanline layout: per line, each channel's w samples in channel order.
    planar = np.ascontiguousarray(px[:, :, order].transpose(0, 2, 1)).astype(sample)  # (h, C, w)
    starts = range(0, h, _EXR_ZIP_LINES)

    def block(y):
        data = _zip_block(planar[y:y + _EXR_ZIP_LINES].tobytes())
        return struct.pack("<ii", y, len(data)) + data

    if len(starts) > 8:  # zlib and numpy release the GIL: blocks in parallel, kept in order
        with concurrent.futures.ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
            blocks = list(pool.map(block, starts))
    else:
        blocks = [block(y) for y in starts]
    offsets, pos = [], len(prefix) + 8 * len(blocks)
    for b in blocks:
        offsets.append(pos)
        pos += len(b)
    return prefix + struct.pack(f"<{len(offsets)}Q", *offsets) + b"".join(blocks)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(values) -> bytes:
    """PNG file bytes for ``values`` (h, w, C) uint8 or uint16, TOP-DOWN rows,
    C in 1..4 (grey, grey + alpha, RGB, RGBA). Every row uses PNG's "Up"
    filter (row 0: against zeros, the same as no filter)."""
    v = np.asarray(values)
    if v.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"PNG samples must be uint8 or uint16, got {v.dtype}")
    h, w, c = v.shape
    if c not in (1, 2, 3, 4):
        raise ValueError(f"PNG holds 1 to 4 channels, got {c}")
    depth = 8 * v.dtype.itemsize
    colour_type = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    rows = np.ascontiguousarray(v.astype(v.dtype.newbyteorder(">"))).view(np.uint8).reshape(h, w * c * v.dtype.itemsize)
    up = rows.copy()
    up[1:] = rows[1:] - rows[:-1]  # uint8 arithmetic wraps modulo 256, as the filter wants
    filtered = np.concatenate([np.full((h, 1), 2, dtype=np.uint8), up], axis=1)
    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr)
            + _png_chunk(b"IDAT", zlib.compress(filtered.tobytes(), _ZLIB_LEVEL)) + _png_chunk(b"IEND", b""))
