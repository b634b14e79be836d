"""Where the room's visibility tests go: Penumbra's tests per texel, per light and receiver.

    .venv/bin/python bench/room_lights.py [--res 32]

Bakes the room of ``bench/room_scene.py`` (irradiance, paper preset, through
``api.bake_lightmaps``) with all lights, then each light alone, and prints the
tests per texel per receiver and the texels by dominant configuration. As a
diagnosis only (the benchmark never changes the scene), it then bakes the
emissive screen again with its *Visibility › Shadow* off: the difference is
what the light costs by being among its own occluders.
"""
import argparse
import time

import bpy

import room_scene
from _common import penumbra  # noqa: F401  (loads the package and bpy)

from penumbra import api


def bake(names, lights, res, label):
    t0 = time.perf_counter()
    o = api.bake_lightmaps(names, lights=lights, settings=api.BakeSettings(mode="irradiance", resolution=res))
    per = ", ".join(f"{r['name']} {r['tests_per_texel_mean']:.1f}" for r in o.stats["receivers"])
    dom = ", ".join(f"{k} {v}" for k, v in o.stats["dominant_configuration_texels"].items() if v)
    print(f"{label:34s} {time.perf_counter() - t0:6.1f} s  {o.stats['tests_per_texel_mean']:7.1f} tests/texel "
          f"({per}); dominant: {dom}", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=32)
    args = ap.parse_args()
    names = room_scene.build_room()
    bake(names, None, args.res, "all lights")
    for light in room_scene.LIGHTS:
        bake(names, [light], args.res, light)
    bpy.data.objects["Screen"].visible_shadow = False
    bake(names, ["Screen"], args.res, "Screen, its shadow off (diagnosis)")


if __name__ == "__main__":
    main()
