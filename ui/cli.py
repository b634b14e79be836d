"""The headless command: bake a .blend file's lightmaps from a shell.

    blender --background --command penumbra bake scene.blend --output DIR [...]
    ./penumbra bake scene.blend --output DIR [...]        (repo launcher)
    blender --background --command penumbra merge scene.blend --output DIR   (tiles -> maps)

Both call ``main(argv)`` with argv starting at the subcommand ("bake"); it
opens the file, builds a ``BakeRequest`` from the scene's Penumbra settings
overridden by the flags, and runs the same job (``pipeline/job.py``) as the panel's Bake
button. Exit status: 0 done, 1 the bake failed (one line on stderr), 2 bad
arguments, 130 interrupted (nothing written).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys

from ..core.settings import DEFAULT_QUALITY, QUALITY_PRESETS
from ..pipeline.enums import BACKENDS, FORMATS, MODES
from ..pipeline.request import (
    DEFAULT_MARGIN,
    DEFAULT_RESOLUTION,
    DEFAULT_TOLERANCES,
    DEFAULT_UV_MAP,
    MAX_MARGIN,
    MAX_RESOLUTION,
    MAX_WORKERS,
    MIN_ATLAS_SIZE,
    BakeRequest,
)

PROG = "penumbra"
DEBUG_HINT = "(run with PENUMBRA_DEBUG=1 for the traceback)"

EPILOG = f"""\
examples:
  penumbra bake level.blend --output lightmaps/
      bake every mesh with a "{DEFAULT_UV_MAP}" UV map, {DEFAULT_RESOLUTION}x{DEFAULT_RESOLUTION} shadow maps, EXR
  penumbra bake level.blend --output out/ --objects Floor Wall --lights Key \\
      --mode irradiance --resolution 1024 --quality high --seed 7 --stats out/stats.json
  blender --background --command penumbra bake level.blend --output out/

Settings not given on the command line come from the scene's Penumbra
panel settings saved in the .blend file (or their defaults). Progress goes
to stderr, the summary to stdout. Exit status: 0 done, 1 bake failed,
2 bad arguments, 130 interrupted (nothing written).
"""


class UsageError(Exception):
    """Bad command-line arguments (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


# ---- value checks (argparse reports them as "argument --x: ...") ----------

def _int_range(lo, hi, what):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a whole number, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"{what} must be in {rng}, got {v}")
        return v
    return parse


def _number(ok, what, expected):
    """A float parser: ``ok(value)`` decides; ``what`` names the number for
    text that is none, ``expected`` for a value out of range."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if not (math.isfinite(v) and ok(v)):
            raise argparse.ArgumentTypeError(f"must be {expected}, got {text}")
        return v
    return parse


_open_unit = _number(lambda v: 0.0 < v < 1.0, "a number in (0, 1)", "a number strictly between 0 and 1")
_fraction = _number(lambda v: 0.0 <= v < 1.0, "a number in [0, 1)", "a number from 0 up to (not including) 1")
_positive = _number(lambda v: v > 0.0, "a positive number", "a positive number")


def _choice(options):
    def parse(text):
        v = text.lower()
        if v not in options:
            raise argparse.ArgumentTypeError(f"choose one of {', '.join(options)} (got {text!r})")
        return v
    parse.__name__ = "choice"
    return parse


def _dask_address(text):
    from ..core.parallel.dask_pool import parse_address

    try:
        parse_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text.strip()


def _tile(text):
    from ..pipeline.tiles import parse_tile

    try:
        i, n = parse_tile(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return f"{i}/{n}"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=f"{PROG} bake",
        description="Bake soft shadows from area, point, spot and sun lights and emissive meshes into lightmap files.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("blend", metavar="scene.blend", help="the .blend file to bake (it is not modified)")
    p.add_argument("--output", "-o", metavar="DIR", required=True,
                   help="folder the lightmap files are written to (created if missing)")
    p.add_argument("--scene", metavar="NAME", help="scene to bake (default: the file's active scene)")
    g = p.add_argument_group("what to bake")
    g.add_argument("--objects", nargs="+", metavar="NAME",
                   help="receiver objects. Default: the collection chosen in the scene's Penumbra "
                        "settings, if any, else every mesh object with a UV map named \"Lightmap\" "
                        "(or the --uv-map name)")
    g.add_argument("--lights", nargs="+", metavar="NAME",
                   help="light objects (area, point, spot or sun lights, or emissive meshes). "
                        "Default: the ticked lights "
                        "of the scene's Penumbra light list, else every light and emissive mesh")
    g.add_argument("--mode", type=_choice(MODES), metavar="|".join(MODES),
                   help="shadow: fraction of light reaching each texel (default); irradiance: direct "
                        "light in colour, as Cycles' direct diffuse bake; shadowmask: one light per channel")
    g.add_argument("--per-light", action="store_true", help="shadow mode: write one map per light")
    g.add_argument("--camera", action="store_true",
                   help="bake the camera pass (what the scene camera sees) instead of lightmaps")
    g = p.add_argument_group("size")
    size = g.add_mutually_exclusive_group()
    size.add_argument("--resolution", type=_int_range(1, MAX_RESOLUTION, "resolution"), metavar="N",
                      help=f"lightmap width and height in texels, 1..{MAX_RESOLUTION} (default {DEFAULT_RESOLUTION})")
    size.add_argument("--texel-density", type=_positive, metavar="D",
                      help="size each lightmap by surface area: D texels per metre")
    g.add_argument("--uv-map", metavar="NAME",
                   help="UV map to bake into (default: \"Lightmap\", else the active render UV map)")
    g.add_argument("--margin", type=_int_range(0, MAX_MARGIN, "margin"), metavar="N",
                   help=f"texels to extend colours past UV island edges, 0..{MAX_MARGIN} (default {DEFAULT_MARGIN})")
    g = p.add_argument_group("quality")
    g.add_argument("--quality", type=_choice(QUALITY_PRESETS), metavar="|".join(QUALITY_PRESETS),
                   help=f"tolerance preset: draft is fastest, paper is the paper's algorithm alone (no "
                        f"repairs), standard adds outline refinement and subdivision ({DEFAULT_QUALITY} "
                        f"is the default), high is finest")
    g.add_argument("--epsilon", type=_open_unit, metavar="E",
                   help=f"edge tolerance in (0, 1), overrides the preset "
                        f"(default: {DEFAULT_TOLERANCES.epsilon:g}, the {DEFAULT_QUALITY} preset's)")
    g.add_argument("--nu", type=_open_unit, metavar="V",
                   help=f"gap tolerance in (0, 1), overrides the preset "
                        f"(default: {DEFAULT_TOLERANCES.nu:g}, the {DEFAULT_QUALITY} preset's)")
    g.add_argument("--mu", type=_open_unit, metavar="M",
                   help=f"minimum-finding tolerance in (0, 1), overrides the preset "
                        f"(default: {DEFAULT_TOLERANCES.mu:g}, the {DEFAULT_QUALITY} preset's)")
    g.add_argument("--seed", type=_int_range(0, 2**64 - 1, "seed"), metavar="N",
                   help="random seed; the same seed gives the same pixels (default 0)")
    g.add_argument("--light-threshold", type=_fraction, metavar="F",
                   help="per texel, skip lights below F x the texel's strongest light: no shadow rays, "
                        "added unshadowed (default 0: every light everywhere)")
    g.add_argument("--backend", type=_choice(BACKENDS), metavar="|".join(BACKENDS),
                   help="ray tracer: embree (fast, needs the Embree wheel), bvh (Blender's own), "
                        "auto picks embree when available (default)")
    g.add_argument("--workers", type=_int_range(0, MAX_WORKERS, "workers"), metavar="N",
                   help="worker processes baking at once with Embree (default 0: one per core, up to 8; "
                        "1: this process alone); the pixels are the same")
    g = p.add_argument_group("many machines (farm/README.md)")
    g.add_argument("--dask", type=_dask_address, metavar="ADDRESS",
                   help="bake the chunks on a Dask cluster: tcp://HOST:PORT of its scheduler, or local:N for N "
                        "worker processes here (needs the distributed package); the files are written here "
                        "and the pixels are the same")
    g.add_argument("--tile", type=_tile, metavar="I/N",
                   help="bake only tile I of N (rows of every receiver) into <output>/<scene>_tile_I_of_N.npz; "
                        "'penumbra merge' turns the N tiles into the files of a whole bake")
    g = p.add_argument_group("files")
    g.add_argument("--format", dest="file_format", type=_choice(FORMATS), metavar="|".join(FORMATS),
                   help="file type: exr (float, default) or png (16-bit, clamped to 0..1)")
    g.add_argument("--half", action="store_true", help="write half-float EXR files")
    g.add_argument("--overwrite", action="store_true",
                   help="replace existing files (default: stop before writing anything if one exists)")
    g.add_argument("--stats", metavar="FILE",
                   help="write bake statistics as JSON to FILE (default: <output>/<scene>_stats.json)")
    g.add_argument("--quiet", "-q", action="store_true", help="no progress lines on stderr")
    g = p.add_argument_group("lightmapping")
    g.add_argument("--unwrap", action="store_true",
                   help=f"give receivers without a \"{DEFAULT_UV_MAP}\" UV map one (Smart UV Project, margin from "
                        "the texel size); other UV maps are not touched. Default receivers: every mesh with faces")
    g.add_argument("--atlas", type=_int_range(MIN_ATLAS_SIZE, MAX_RESOLUTION, "atlas size"), metavar="SIZE",
                   help="pack every receiver into shared SIZE x SIZE pages (one UDIM tile each), each sized by "
                        "its surface area and the texel density (automatic unless --texel-density)")
    g.add_argument("--apply", action="store_true",
                   help="wire the lightmaps into the receivers' materials (one node group, \"Penumbra Lightmap\"); "
                        "needs --save-blend")
    g.add_argument("--save-blend", metavar="FILE",
                   help="save the baked file, lightmaps wired in, as FILE (the input file is never modified)")
    g.add_argument("--changed-only", action="store_true",
                   help="re-bake only the receivers whose geometry, lights, nearby occluders or settings changed "
                        "since the bake recorded in the stats file; the others keep their files")
    g.add_argument("--no-seam-blend", action="store_true",
                   help="leave UV seams as baked (default: blend the texels on both sides so no line shows)")
    return p


def parse_args(argv) -> argparse.Namespace:
    """Parse the arguments after "bake"; UsageError on bad ones."""
    args = build_parser().parse_args(list(argv))
    if args.half and args.file_format == "png":
        raise UsageError("--half applies to EXR files only, not --format png")
    if args.apply and not args.save_blend:
        raise UsageError("--apply needs --save-blend FILE: the input file is never modified")
    if args.save_blend and not args.apply:
        raise UsageError("--save-blend saves the file with the lightmaps wired in: add --apply")
    if args.save_blend and os.path.abspath(args.save_blend) == os.path.abspath(args.blend):
        raise UsageError("--save-blend must not be the input file: it is never modified")
    return args


MERGE_EPILOG = """\
examples:
  penumbra bake level.blend --output /shared/out --tile 1/4     (and 2/4, 3/4, 4/4, anywhere)
  penumbra merge level.blend --output /shared/out --tiles 4

The bake's settings come from the tiles (all must agree, and match the
scene in the file); the merge writes the maps and stats a one-machine bake
would, and nothing at all when a tile is missing or does not belong.
"""


def build_merge_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=f"{PROG} merge",
        description="Assemble the partial results of 'penumbra bake --tile I/N' into the lightmap files.",
        epilog=MERGE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("blend", metavar="scene.blend", help="the .blend file the tiles were baked from (not modified)")
    p.add_argument("partials", nargs="*", metavar="PARTIAL.npz",
                   help="the tiles' partial results (default: <output>/<scene>_tile_*_of_N.npz)")
    p.add_argument("--output", "-o", metavar="DIR", required=True,
                   help="folder the lightmap files are written to (and where the partials are looked for)")
    p.add_argument("--scene", metavar="NAME", help="scene (default: the file's active scene)")
    p.add_argument("--tiles", type=_int_range(1, None, "tiles"), metavar="N",
                   help="merge the tiles of the split into N (default: the only split found)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing files (default: stop before writing anything if one exists)")
    p.add_argument("--stats", metavar="FILE",
                   help="write bake statistics as JSON to FILE (default: <output>/<scene>_stats.json)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines on stderr")
    return p


# ---- scene defaults ---------------------------------------------------------

def default_receivers(scene, uv_map: str = "", unwrap: bool = False) -> list:
    """The scene settings' collection if one is chosen, else every mesh
    object with a UV map named ``uv_map`` (default "Lightmap"), or, with
    ``unwrap``, every render-visible mesh object with faces."""
    settings = getattr(scene, "penumbra", None)
    if settings is not None and settings.receivers_source == "COLLECTION" and settings.receivers_collection:
        return sorted({o.name for o in settings.receivers_collection.all_objects if o.type == "MESH"})
    if unwrap:
        return sorted(o.name for o in scene.objects
                      if o.type == "MESH" and o.data is not None and len(o.data.polygons) and not o.hide_render)
    name = uv_map or DEFAULT_UV_MAP
    return sorted(o.name for o in scene.objects
                  if o.type == "MESH" and o.data is not None and name in o.data.uv_layers)


def request_from_args(args, scene) -> BakeRequest:
    """The scene's Penumbra settings, overridden by the flags given."""
    from .properties import light_names, request_from_scene

    req = request_from_scene(scene) if hasattr(scene, "penumbra") else BakeRequest()
    ch = {
        "objects": list(args.objects) if args.objects else default_receivers(scene, args.uv_map or "", args.unwrap),
        "lights": list(args.lights) if args.lights else (light_names(scene) if hasattr(scene, "penumbra") else None),
        "output_dir": os.path.abspath(args.output),
        "write_images": False,
        "stats_path": os.path.abspath(args.stats) if args.stats else "",
        "dask": args.dask or "",  # the command line's own choice, never the add-on preference
        "tile": args.tile or "",
    }
    if args.quality is not None:
        ch.update(quality=args.quality, epsilon=None, nu=None, mu=None)
    for flag in ("epsilon", "nu", "mu", "mode", "uv_map", "seed", "light_threshold", "margin", "backend",
                 "file_format", "workers"):
        v = getattr(args, flag)
        if v is not None:
            ch[flag] = v
    if args.resolution is not None:
        ch.update(resolution=args.resolution, texel_density=0.0)
    if args.texel_density is not None:
        ch["texel_density"] = args.texel_density
    for flag in ("per_light", "camera", "overwrite"):
        if getattr(args, flag):
            ch[flag] = True
    if args.half:
        ch["half_float"] = True
    for flag in ("unwrap", "apply", "changed_only"):
        if getattr(args, flag):
            ch[flag] = True
    if args.atlas:
        ch["atlas_size"] = args.atlas
    if args.save_blend:
        ch["save_blend"] = os.path.abspath(args.save_blend)
    if args.no_seam_blend:
        ch["fix_seams"] = False
    return dataclasses.replace(req, **ch)


# ---- checks before baking --------------------------------------------------

class CliError(Exception):
    """A one-line reason for exit status 1."""


def open_blend(path: str):
    import bpy

    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise CliError(f"cannot open {path}: no such file")
    if not os.access(path, os.R_OK):
        raise CliError(f"cannot open {path}: not readable")
    try:
        bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    except Exception as exc:  # RuntimeError with Blender's report
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CliError(f"cannot open {path}: {reason}") from None


def _ensure_registered():
    """The repo launcher imports the package without enabling it."""
    import bpy

    if not hasattr(bpy.types.Scene, "penumbra"):
        import importlib

        importlib.import_module(__package__.rpartition(".")[0]).register()


# ---- the command -----------------------------------------------------------

def _err(msg):
    print(f"{PROG}: {msg}", file=sys.stderr, flush=True)


def run_bake(args) -> int:
    from ..pipeline.modal_driver import ModalBakeDriver, outcome_summary, progress_text
    from ..pipeline.validation import BakeError

    scene = _open_scene(args)
    # The job checks the folder and makes it (and only) when the bake ends.
    request = dataclasses.replace(request_from_args(args, scene), create_output_dir=True)
    driver = None
    try:
        driver = ModalBakeDriver(scene, request, budget=0.5)
        last = [None]

        def progress(d):
            if args.quiet:
                return
            line = progress_text(d.current_object, d.progress, d.eta_seconds)
            if line != last[0]:
                last[0] = line
                _err(line)

        outcome = driver.run(progress=progress)
    except BakeError as exc:
        _err(f"error: {exc}")
        return 1
    except KeyboardInterrupt:
        if driver is not None:
            driver.cancel()
        _err("cancelled: nothing was written")
        return 130
    for w in getattr(outcome, "warnings", []) or []:
        _err(f"warning: {w}")
    print(f"{PROG}: baked {outcome_summary(outcome)}")
    stats = getattr(outcome, "stats", {}) or {}
    if stats.get("skipped_unchanged"):
        skipped = stats["skipped_unchanged"]
        print(f"{PROG}: {len(skipped)} receiver{'s' if len(skipped) != 1 else ''} unchanged, not re-baked: "
              f"{', '.join(skipped)}")
    if stats.get("atlas"):
        print(f"{PROG}: {stats['atlas']['pages']} atlas page(s) of {stats['atlas']['size']}²")
    for f in getattr(outcome, "files", []) or []:
        print(f"wrote {f}")
    sys.stdout.flush()
    return 0


def _open_scene(args):
    import bpy

    _ensure_registered()
    open_blend(args.blend)
    scene = bpy.data.scenes.get(args.scene) if args.scene else bpy.context.scene
    if scene is None:
        raise CliError(f"no scene named {args.scene!r} in {args.blend}")
    return scene


def run_merge(args) -> int:
    from ..pipeline.merge import MergeJob, find_partials
    from ..pipeline.modal_driver import outcome_summary, progress_text
    from ..pipeline.validation import BakeError

    scene = _open_scene(args)
    output = os.path.abspath(args.output)
    paths = [os.path.abspath(p) for p in args.partials] or find_partials(output, scene.name)
    if args.tiles and not args.partials:
        paths = [p for p in paths if p.endswith(f"_of_{args.tiles}.npz")]
        if not paths:
            raise CliError(f"no partial results of {args.tiles} tiles in {output} "
                           f"(bake them with --tile I/{args.tiles} --output {output})")
    job = None
    try:
        job = MergeJob(scene, paths, output_dir=output, overwrite=True if args.overwrite else None,
                       stats_path=os.path.abspath(args.stats) if args.stats else None)
        last = [None]

        def progress(j):
            line = progress_text(j.current_object, j.progress, None)
            if not args.quiet and line != last[0]:
                last[0] = line
                _err(f"merging {line}")

        outcome = job.run(report=progress)
    except BakeError as exc:
        _err(f"error: {exc}")
        return 1
    except KeyboardInterrupt:
        if job is not None:
            job.cancel()
        _err("cancelled: nothing was written")
        return 130
    for w in outcome.warnings:
        _err(f"warning: {w}")
    print(f"{PROG}: merged {len(paths)} tiles: {outcome_summary(outcome)}")
    for f in outcome.files:
        print(f"wrote {f}")
    sys.stdout.flush()
    return 0


def merge_main(argv) -> int:
    """``merge scene.blend --output DIR [...]`` (argv after "merge") -> exit status."""
    try:
        args = build_merge_parser().parse_args(list(argv))
    except UsageError as exc:
        _err(f"merge: error: {exc} (see '{PROG} merge --help')")
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    return _guarded(run_merge, args)


def _guarded(run, args) -> int:
    """``run(args)`` with the command's exit statuses for what it raises."""
    try:
        return run(args)
    except CliError as exc:
        _err(f"error: {exc}")
        return 1
    except KeyboardInterrupt:
        _err("cancelled: nothing was written")
        return 130
    except Exception as exc:
        if os.environ.get("PENUMBRA_DEBUG") == "1":
            import traceback

            traceback.print_exc()
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        _err(f"error: unexpected {type(exc).__name__}{': ' + msg if msg else ''} {DEBUG_HINT}")
        return 1


def main(argv=None) -> int:
    """``main(["bake", "scene.blend", "--output", "DIR", ...])`` -> exit status.

    The leading "bake" may be left out (``tools/launch.py`` strips it):
    ``main(["scene.blend", "--output", "DIR"])`` is the same call."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "merge":
        return merge_main(argv[1:])
    if argv and argv[0] == "bake":
        argv = argv[1:]
        if not argv:
            _err(f"bake: error: the .blend file and --output DIR are required (see '{PROG} bake --help')")
            return 2
    elif argv and argv[0] == "help":
        if len(argv) > 1 and argv[1] == "merge":
            return merge_main(["--help"])
        if len(argv) > 1 and argv[1] != "bake":
            _err(f"error: unknown command {argv[1]!r} (the commands are 'bake' and 'merge')")
            return 2
        argv = ["--help"]
    elif argv and not argv[0].startswith("-") and not argv[0].lower().endswith(".blend"):
        _err(f"error: unknown command {argv[0]!r} (the commands are 'bake' and 'merge'; see '{PROG} --help')")
        return 2
    if not argv:
        _err(f"usage: {PROG} bake scene.blend --output DIR [options]  (see '{PROG} bake --help')")
        return 2
    rest = argv
    try:
        args = parse_args(rest)
    except UsageError as exc:
        _err(f"bake: error: {exc} (see '{PROG} bake --help')")
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    return _guarded(run_bake, args)


def cli_handler(argv) -> int:
    """Entry point for ``blender --command penumbra ...``."""
    return main(list(argv))


_handle = None


def register():
    global _handle
    import bpy

    if _handle is None:  # every supported Blender (4.2+) has register_cli_command
        _handle = bpy.utils.register_cli_command(PROG, cli_handler)


def unregister():
    global _handle
    import bpy

    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
