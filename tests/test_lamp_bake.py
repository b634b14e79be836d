"""Point, spot and sun lamps through the whole product: the command line's
``--lights``, one map per light and the shadow mask, beside an area light.

The shadows themselves are checked against exact references in
test_soft_lights.py and against Cycles in test_cycles_lamp_units.py; here
a lamp behind an opaque box must give the box's shadow in its own map and
nowhere else.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

LAUNCH = Path(__file__).resolve().parents[1] / "tools" / "launch.py"

BUILD = r'''
import bpy, math, sys
for ob in list(bpy.data.objects): bpy.data.objects.remove(ob)
bpy.ops.mesh.primitive_plane_add(size=4)
bpy.context.active_object.name = "Floor"
bpy.context.active_object.data.uv_layers[0].name = "Lightmap"
bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0, 0, 0.6))
bpy.ops.object.light_add(type="AREA", location=(0, 0, 2))
bpy.context.active_object.name = "Key"
bpy.ops.object.light_add(type="POINT", location=(0.3, 0.2, 1.8))
bpy.context.active_object.name = "Bulb"
bpy.context.active_object.data.shadow_soft_size = 0.2
bpy.ops.object.light_add(type="SPOT", location=(-0.2, 0.1, 2.2))
bpy.context.active_object.name = "Spot"
bpy.context.active_object.data.shadow_soft_size = 0.1
bpy.context.active_object.data.spot_size = math.radians(80)
bpy.ops.object.light_add(type="SUN", rotation=(0.3, 0.2, 0))
bpy.context.active_object.name = "Sun"
bpy.context.active_object.data.angle = math.radians(5)
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-1])
'''


def _launch(*args):
    return subprocess.run([sys.executable, str(LAUNCH), "bake", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.skipif(not LAUNCH.exists(), reason="tools/launch.py not there")
def test_lamps_on_the_command_line_one_map_per_light_and_shadow_mask(tmp_path):
    blend = tmp_path / "s.blend"
    subprocess.run([sys.executable, "-c", BUILD, str(blend)], check=True, capture_output=True, timeout=120)
    out = tmp_path / "maps"
    p = _launch(str(blend), "--output", str(out), "--resolution", "16", "--lights", "Bulb", "Spot", "Sun",
                "--per-light")
    assert p.returncode == 0, p.stderr
    names = sorted(os.listdir(out))
    for light in ("Bulb", "Spot", "Sun"):
        assert f"Floor_shadow_{light}.exr" in names, names
    assert not any("Key" in n for n in names)  # --lights left the area light out
    from penumbra.pipeline import outputs

    for light in ("Bulb", "Spot", "Sun"):
        px, _names = outputs.read_image_file(str(out / f"Floor_shadow_{light}.exr"))
        # The box's shadow: some texels dark, most lit, values in [0, 1].
        assert px.min() < 0.2 and np.median(px) > 0.9 and px.max() <= 1.0 + 1e-6, (light, px.min(), np.median(px))
    mask = tmp_path / "mask"
    p = _launch(str(blend), "--output", str(mask), "--resolution", "8", "--mode", "shadowmask")
    assert p.returncode == 0, p.stderr
    stats = [n for n in os.listdir(mask) if n.endswith(".json")]
    import json

    s = json.loads((mask / stats[0]).read_text())
    assert sorted(s["lights"]) == ["Bulb", "Key", "Spot", "Sun"]
    assert s["light_kinds"]["Sun"] == "sun, 5 deg" and s["light_kinds"]["Bulb"].startswith("point, soft falloff")
