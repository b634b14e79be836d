"""Writing bake results: image files (EXR/PNG through OpenImageIO, or the
built-in encoders of ``image_codec`` where Blender has no OpenImageIO module), JSON
stats and Blender Image datablocks, safely.

Rules every writer here follows, so a bake never destroys or half-writes
anything:
- names that come from the scene (object, light names) go through
  ``sanitize_name`` before they become file names;
- ``plan_outputs`` computes every target path of a bake up front and checks
  them all (folder writable, no duplicates, nothing overwritten unless asked)
  before anything is written;
- each file is written to a temporary file in the same folder and moved into
  place with ``os.replace`` (atomic on one file system); an existing file is
  never touched unless ``overwrite=True`` (``FileExistsError`` first).

Pixel arrays are (h, w, C) float32 in Blender's BOTTOM-UP row order (row 0
is v = 0); image files are top-down, so writers flip. Shadow data is linear
non-colour data: PNGs store the clamped values as they are, no transfer curve.

``bpy`` and ``OpenImageIO`` are imported lazily inside functions so this
module imports without Blender. OpenImageIO's Python module ships inside
Blender 5.0+ (and its ``bpy`` wheel): ``import bpy`` comes first; in the
wheel its site-packages folder is not on ``sys.path``, so ``_oiio`` adds it.
Blender 4.x has the libraries but no Python module; there the built-in
encoders write the same pixels.
"""
from __future__ import annotations

import json
import os
import pathlib
import re
import sys
import tempfile

import numpy as np

from .enums import FORMATS as IMAGE_FORMATS

_WINDOWS_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(1, 10)), *(f"LPT{i}" for i in range(1, 10))}
_BAD_CHARS = re.compile(r'[\x00-\x1f\x7f/\\:*?"<>|]')
_MAX_NAME = 120


# ---------------------------------------------------------------- names and paths


def sanitize_name(name) -> str:
    """A safe file-name component from a scene name: path separators,
    Windows-forbidden and control characters become "_", ".." sequences are
    broken up, leading/trailing dots and spaces are dropped, Windows device
    names (CON, NUL, COM1, ...) get a "_" prefix, the length is capped, and
    an empty result becomes "unnamed"."""
    s = _BAD_CHARS.sub("_", str(name))
    while ".." in s:
        s = s.replace("..", "_")
    s = s.strip(" .")[:_MAX_NAME].strip(" .")
    if not s:
        return "unnamed"
    if s.split(".")[0].upper() in _WINDOWS_RESERVED:
        s = "_" + s
    return s


def check_output_dir(path, create: bool = False) -> pathlib.Path:
    """Return ``path`` resolved if it is an existing, writable folder (with
    ``create``, make it first). Writability is probed with a real temporary
    file, since permission bits lie for root and on network drives."""
    p = pathlib.Path(path).expanduser()
    if create:
        try:
            p.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise NotADirectoryError(f"output path {str(p)!r} exists and is not a folder") from None
        except OSError as e:
            raise PermissionError(f"cannot create output folder {str(p)!r}: {e.strerror or e}") from None
    if not p.exists():
        raise FileNotFoundError(f"output folder {str(p)!r} does not exist")
    if not p.is_dir():
        raise NotADirectoryError(f"output path {str(p)!r} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=p, prefix=".penumbra-probe-")
        os.close(fd)
        os.remove(probe)
    except OSError as e:
        raise PermissionError(f"output folder {str(p)!r} is not writable: {e.strerror or e}") from None
    return p.resolve()


def plan_outputs(out_dir, files: dict, overwrite: bool = False, create: bool = False) -> dict:
    """Decide every file a bake will write before it writes any.

    ``files`` maps a caller's key (e.g. ``("lightmap", "Floor")``) to a file
    name (e.g. ``"Floor_shadow.exr"``); each name is passed through
    ``sanitize_name``. Checks the folder (``check_output_dir``; with
    ``create``, a missing folder's nearest existing parent, and the folder is
    not made here: the first write makes it), that no two keys land on the
    same file (compared case-insensitively, as on Windows and macOS) and,
    unless ``overwrite``, that none exists yet; every problem is reported in
    one error. Returns {key: absolute Path}."""
    folder = pathlib.Path(out_dir).expanduser().absolute()
    probe = folder
    while create and not probe.exists() and probe.parent != probe:
        probe = probe.parent
    check_output_dir(probe)
    plan, seen, clashes = {}, {}, []
    for key, name in files.items():
        safe = sanitize_name(name)
        target = folder / safe
        low = safe.lower()
        if low in seen:
            clashes.append(f"{seen[low]!r} and {key!r} would both write {safe!r}")
        seen[low] = key
        plan[key] = target
    if clashes:
        raise ValueError("output names collide: " + "; ".join(clashes) + "; rename the objects or lights")
    if not overwrite:
        existing = sorted(str(p) for p in plan.values() if os.path.lexists(p))
        if existing:
            more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
            raise FileExistsError(
                f"{existing[0]} already exists{more}; turn on overwrite to replace it "
                f"({len(existing)} output file{'s' if len(existing) > 1 else ''} in all; nothing was written)")
    return plan


def _refuse_existing(path: pathlib.Path, overwrite: bool):
    if not overwrite and os.path.lexists(path):
        raise FileExistsError(f"{str(path)!r} already exists; pass overwrite=True to replace it (nothing was written)")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path, overwrite: bool, write_temp):
    """Call ``write_temp(tmp_path)`` then move the temporary file onto
    ``path``; the temporary file is removed whatever happens."""
    path = pathlib.Path(path)
    _refuse_existing(path, overwrite)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"output folder {str(path.parent)!r} does not exist")
    # Hidden, same folder (so os.replace stays on one file system), and the
    # real extension last so format-sniffing writers pick the right one.
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        write_temp(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp made it 0600
        _refuse_existing(path, overwrite)  # again: something may have appeared meanwhile
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


# ---------------------------------------------------------------- image files

IMAGE_WRITERS = ("oiio", "builtin")


def _oiio():
    """OpenImageIO as bundled with Blender (``import bpy`` first), or None
    where this Blender's Python has no such module (Blender 4.x)."""
    import bpy  # noqa: F401  (loads Blender's libraries)

    try:
        import OpenImageIO
    except ImportError:
        # The bpy wheel keeps Blender's bundled packages out of sys.path.
        sp = os.path.join(bpy.utils.resource_path("LOCAL"), "python", "lib",
                          "python%d.%d" % sys.version_info[:2], "site-packages")
        if os.path.isdir(sp) and sp not in sys.path:
            sys.path.append(sp)
        try:
            import OpenImageIO
        except ImportError:
            return None
    return OpenImageIO


def image_writer() -> str:
    """The writer ``write_image_file`` uses by default: "oiio" where
    Blender's Python has OpenImageIO (5.0 and newer), else "builtin" (the
    numpy/zlib encoders in ``image_codec``, same pixels)."""
    return "oiio" if _oiio() is not None else "builtin"


def _default_channel_names(c: int) -> tuple:
    return {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}.get(
        c, tuple(f"channel{i}" for i in range(c)))


def write_image_file(path, pixels, fmt: str = "exr", channel_names=None, half: bool = False,
                     bit_depth: int = 16, overwrite: bool = False, writer: str | None = None) -> pathlib.Path:
    """Write ``pixels`` (h, w) or (h, w, C), bottom-up rows, to ``path``.

    ``fmt`` "exr": float (or ``half``) with ``channel_names`` (any C, e.g.
    one channel per light; OpenEXR stores channels sorted by name, so read
    them back by name), ZIP compressed. "png": C in 1..4, ``bit_depth`` 8 or
    16, values clamped to [0, 1] and stored linearly (non-colour data).
    ``writer``: "oiio" (OpenImageIO), "builtin" (``image_codec``) or None for
    ``image_writer()``; both give the same pixels. Written atomically;
    refuses to replace an existing file unless ``overwrite``. Returns the
    path."""
    fmt = str(fmt).lower()
    if fmt not in IMAGE_FORMATS:
        raise ValueError(f"image format must be one of {IMAGE_FORMATS}, got {fmt!r}")
    if writer is not None and writer not in IMAGE_WRITERS:
        raise ValueError(f"image writer must be one of {IMAGE_WRITERS}, got {writer!r}")
    px = np.asarray(pixels, dtype=np.float32)
    if px.ndim == 2:
        px = px[..., None]
    if px.ndim != 3 or px.shape[0] < 1 or px.shape[1] < 1 or px.shape[2] < 1:
        raise ValueError(f"pixels must be an (h, w) or (h, w, C) array, got shape {np.shape(pixels)}")
    h, w, c = px.shape
    if channel_names is None:
        channel_names = _default_channel_names(c)
    channel_names = tuple(str(n) for n in channel_names)
    if len(channel_names) != c:
        raise ValueError(f"{len(channel_names)} channel names given for {c} channels")
    if len(set(channel_names)) != c or any(not n or _BAD_CHARS.search(n) for n in channel_names):
        raise ValueError("channel names must be unique, non-empty, without control characters or slashes: "
                         f"{channel_names}")
    if fmt == "png":
        if c > 4:
            raise ValueError(f"PNG holds at most 4 channels, got {c}; use EXR")
        if bit_depth not in (8, 16):
            raise ValueError(f"PNG bit depth must be 8 or 16, got {bit_depth!r}")
    if not np.all(np.isfinite(px)):
        raise ValueError("pixels contain NaN or infinite values")
    path = pathlib.Path(path)
    _refuse_existing(path, overwrite)  # before any work
    top_down = np.ascontiguousarray(px[::-1])  # files run top-down
    if fmt == "png":
        top = 255 if bit_depth == 8 else 65535
        top_down = np.rint(np.clip(top_down, 0.0, 1.0) * top).astype(np.uint8 if bit_depth == 8 else np.uint16)
    oiio = _oiio() if writer != "builtin" else None
    if writer == "oiio" and oiio is None:
        raise RuntimeError("this Blender's Python has no OpenImageIO module; use the built-in writer")
    if oiio is None:
        from . import image_codec

        data = (image_codec.encode_exr(top_down, channel_names, half=half) if fmt == "exr"
                else image_codec.encode_png(top_down))

        def write(tmp):
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())

        return _atomic_write(path, overwrite, write)

    if fmt == "exr":
        spec = oiio.ImageSpec(w, h, c, oiio.HALF if half else oiio.FLOAT)
        spec.channelnames = channel_names
        spec.attribute("compression", "zip")
        # OpenImageIO stamps the write time into every EXR (capDate) unless
        # told a DateTime; an empty one keeps two bakes of the same scene,
        # settings and seed byte-identical (the stats JSON says when it ran).
        spec.attribute("DateTime", "")
        writer_name = "openexr"
    else:
        spec = oiio.ImageSpec(w, h, c, oiio.UINT8 if bit_depth == 8 else oiio.UINT16)
        spec.channelnames = channel_names
        if c in (2, 4):
            spec.alpha_channel = c - 1
            # Store the values as given: without this OpenImageIO divides the
            # colour by the alpha (e.g. a shadow mask's 4th light) first.
            spec.attribute("oiio:UnassociatedAlpha", 1)
        writer_name = "png"

    def write(tmp):
        out = oiio.ImageOutput.create(writer_name)
        if out is None:
            raise RuntimeError(f"OpenImageIO has no {writer_name} writer: {oiio.geterror()}")
        if not out.open(tmp, spec):
            raise OSError(f"cannot write {str(path)!r}: {out.geterror()}")
        ok = out.write_image(top_down)
        err = out.geterror()
        out.close()
        if not ok:
            raise OSError(f"writing {str(path)!r} failed: {err}")

    return _atomic_write(path, overwrite, write)


def read_image_file(path, with_formats: bool = False) -> tuple:
    """Read an image back: (pixels (h, w, C) float32 BOTTOM-UP, channel names),
    plus, with ``with_formats``, each channel's stored sample type ("half",
    "float", "uint8", "uint16"). For tests and comparisons; PNG values come
    back in [0, 1]. Reads with OpenImageIO where Blender has it, else with
    the ``OpenEXR`` and ``png`` (pypng) packages (test requirements)."""
    oiio = _oiio()
    if oiio is not None:
        config = oiio.ImageSpec()
        config.attribute("oiio:UnassociatedAlpha", 1)  # PNG values as stored, not times alpha
        inp = oiio.ImageInput.open(str(path), config)
        if inp is None:
            raise OSError(f"cannot read {str(path)!r}: {oiio.geterror()}")
        try:
            spec = inp.spec()
            names = tuple(spec.channelnames)
            kinds = tuple(str(spec.channelformat(i)) for i in range(spec.nchannels))
            data = inp.read_image(oiio.FLOAT)
        finally:
            inp.close()
        if data is None:
            raise OSError(f"cannot read pixels of {str(path)!r}")
        data = np.asarray(data, dtype=np.float32)
    else:
        data, names, kinds = _read_without_oiio(path)
    if data.ndim == 2:
        data = data[..., None]
    pixels = np.ascontiguousarray(data[::-1])
    return (pixels, names, kinds) if with_formats else (pixels, names)


def _read_without_oiio(path):
    suffix = pathlib.Path(path).suffix.lower()
    try:
        if suffix == ".exr":
            import OpenEXR
        else:
            import png
    except ImportError as e:
        raise RuntimeError(f"cannot read {str(path)!r}: this Blender has no OpenImageIO module and "
                           f"the {e.name!r} package is not installed") from None
    if suffix == ".exr":
        chans = OpenEXR.File(str(path), separate_channels=True).channels()
        names = tuple(chans)
        dtypes = [str(chans[n].pixels.dtype) for n in names]
        kinds = tuple({"float16": "half", "float32": "float"}.get(d, d) for d in dtypes)
        data = np.stack([np.asarray(chans[n].pixels, dtype=np.float32) for n in names], axis=-1)
        return data, names, kinds
    w, h, rows, info = png.Reader(filename=str(path)).read()
    planes, depth = info["planes"], info["bitdepth"]
    data = np.vstack([np.asarray(r, dtype=np.float32) for r in rows]).reshape(h, w, planes) / float(2 ** depth - 1)
    names = _default_channel_names(planes)
    return data, names, ("uint%d" % depth,) * planes


# ---------------------------------------------------------------- JSON


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, pathlib.PurePath):
        return str(o)
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"cannot store a {type(o).__name__} in JSON")


def write_json(path, data, overwrite: bool = False) -> pathlib.Path:
    """Write ``data`` as strict JSON (numpy scalars and arrays converted; NaN
    and infinity refused, since standard JSON has neither), atomically, never
    replacing a file unless ``overwrite``."""
    path = pathlib.Path(path)
    _refuse_existing(path, overwrite)
    try:
        text = json.dumps(data, indent=2, default=_json_default, allow_nan=False) + "\n"
    except ValueError as e:
        raise ValueError(f"cannot write {str(path)!r}: {e} (replace NaN/inf by None)") from None

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    return _atomic_write(path, overwrite, write)


# ---------------------------------------------------------------- Blender images


def store_image_datablock(name, pixels, non_color: bool = True, float_buffer: bool = True, pack: bool = True):
    """Create, or update in place, the Image datablock ``name`` with
    ``pixels`` (h, w) or (h, w, C<=4), bottom-up like Blender's own buffers.
    1 channel becomes grey, 3 get alpha 1; an existing image is resized if
    needed (materials using it keep working). ``non_color`` sets the colour
    space to "Non-Color" (shadow factors are data, not colour). ``pack``
    (default) packs the pixels into the .blend file (as EXR for float
    images): an unpacked generated image loses its pixels when the file is
    reloaded or its colour space is changed. Returns the bpy.types.Image."""
    import bpy

    px = np.asarray(pixels, dtype=np.float32)
    if px.ndim == 2:
        px = px[..., None]
    if px.ndim != 3 or px.shape[2] not in (1, 2, 3, 4) or px.shape[0] < 1 or px.shape[1] < 1:
        raise ValueError(f"pixels must be (h, w) or (h, w, C) with C in 1..4, got shape {np.shape(pixels)}")
    h, w, c = px.shape
    rgba = np.ones((h, w, 4), dtype=np.float32)
    if c in (1, 2):
        rgba[..., :3] = px[..., :1]
        if c == 2:
            rgba[..., 3] = px[..., 1]
    else:
        rgba[..., :c] = px
    name = str(name)
    if not name:
        raise ValueError("image name must not be empty")
    image = bpy.data.images.get(name)
    if image is not None and bool(image.is_float) != bool(float_buffer):
        # Bit depth cannot change in place: rename the old one out of the way.
        image.name = name + ".old"
        image = None
    if image is None:
        image = bpy.data.images.new(name, w, h, alpha=True, float_buffer=float_buffer)
    # Colour space first: changing it reloads a generated image's buffer.
    image.colorspace_settings.name = "Non-Color" if non_color else "Linear Rec.709" if float_buffer else "sRGB"
    if tuple(image.size) != (w, h):
        if image.source == "GENERATED":  # scale() alone would be undone by a reload
            image.generated_width, image.generated_height = w, h
        else:
            image.scale(w, h)
    image.pixels.foreach_set(rgba.reshape(-1))
    image.update()
    if pack:
        image.pack()
    return image
