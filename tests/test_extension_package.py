"""The repo as a Blender extension: the manifest validates, the build makes
one zip per platform without tests/docs/bench/.venv, and a zip installs and
enables through Blender's own extension operator. Run under each supported
Blender (``./penumbra test --blender VERSION``), it uses that version's
own extension tool and installer, and installs the embreex wheel for that
version's Python.

Blender's extension tool ships inside the bpy wheel; the install runs in a
fresh Python (a subprocess) with BLENDER_USER_RESOURCES pointing at a
temporary folder, set before ``import bpy``, so no real user configuration
is touched and the module is loaded the way users get it:
``bl_ext.user_default.penumbra``.
"""
import json
import os
import pathlib
import platform
import subprocess
import sys
import textwrap
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PLATFORM = {("Linux", "x86_64"): "linux_x64", ("Windows", "AMD64"): "windows_x64",
            ("Darwin", "arm64"): "macos_arm64", ("Darwin", "x86_64"): "macos_x64"}.get(
    (platform.system(), platform.machine()))
EXCLUDED_TOP = ("tests/", "dev/", "farm/", "docs/", "bench/", "tools/", ".venv/", ".ci/", "out/", "dist/", ".git/",
                "requirements/")
EXCLUDED_FILES = ("penumbra", "requirements.txt")


def ext_tool() -> pathlib.Path:
    bpy = pytest.importorskip("bpy")
    tool = (pathlib.Path(bpy.utils.resource_path("LOCAL")) / "scripts" / "addons_core" / "bl_pkg" / "cli"
            / "blender_ext.py")
    assert tool.exists(), f"Blender's extension tool is not at {tool}"
    return tool


def run(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    r = run(ext_tool(), "build", "--source-dir", ROOT, "--output-dir", out, "--split-platforms")
    assert r.returncode == 0, r.stdout + r.stderr
    return {z.name: z for z in out.glob("*.zip")}


def test_manifest_validates():
    r = run(ext_tool(), "validate", ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


def test_build_one_zip_per_platform_without_dev_files(zips):
    assert sorted(zips) == sorted(f"penumbra-0.1.0-{p}.zip" for p in
                                  ("linux_x64", "windows_x64", "macos_arm64", "macos_x64"))
    for name, z in zips.items():
        names = zipfile.ZipFile(z).namelist()
        assert "blender_manifest.toml" in names and "__init__.py" in names
        bad = [n for n in names if n.startswith(EXCLUDED_TOP) or n in EXCLUDED_FILES
               or "__pycache__" in n or n.split("/")[-1].startswith(".")]
        assert not bad, f"{name} ships development files: {bad[:10]}"
        wheels = sorted(n for n in names if n.startswith("wheels/"))
        if "macos_x64" in name:
            assert wheels == [], (name, wheels)  # no embreex for Intel macs
        else:  # one embreex per Python the supported Blenders use: 3.11 (4.2 to 5.0) and 3.13 (5.1+)
            tag = {"linux_x64": "manylinux_2_28_x86_64", "windows_x64": "win_amd64",
                   "macos_arm64": "macosx_13_0_arm64"}[name[len("penumbra-0.1.0-"):-len(".zip")]]
            assert [w.split("-")[2] for w in wheels] == ["cp311", "cp313"] and all(
                w.startswith("wheels/embreex-4.4.0.post1-") and tag in w for w in wheels), (name, wheels)
            for w in wheels:  # unmodified: byte for byte the file in wheels/
                assert zipfile.ZipFile(z).read(w) == (ROOT / w).read_bytes(), w
        r = run(ext_tool(), "validate", z)  # this Blender's own validator accepts the zip
        assert r.returncode == 0, (name, r.stdout + r.stderr)


INSTALL = textwrap.dedent('''
    import json, os, sys
    import bpy, addon_utils
    zip_path, out, repo = sys.argv[1], sys.argv[2], sys.argv[3]
    result = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True)
    mod = "bl_ext.user_default.penumbra"
    report = {
        "result": sorted(result),
        "enabled": mod in bpy.context.preferences.addons,
        "loaded": list(addon_utils.check(mod)),
        "module_file": getattr(sys.modules.get(mod), "__file__", None),
        "user_resources": os.environ.get("BLENDER_USER_RESOURCES"),
    }
    try:
        import embreex  # the bundled wheel, installed by Blender
        report["embreex"] = embreex.__file__
    except ImportError as e:
        report["embreex"] = None
    # Bake through the installed copy: the Fig. 7 scene, by the Python API
    # and by the operator, as a script would under ``blender --python``.
    import importlib
    import numpy as np
    pkg = sys.modules[mod]
    # The scene comes from the repo's development package (not in the zip).
    sys.path.insert(0, os.path.join(repo, "tools"))
    from package_loader import load_package
    load_package()
    importlib.import_module("penumbra.dev.demo").build_fig7_scene()
    blend = os.path.join(os.path.dirname(out), "fig7.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    api = importlib.import_module(mod + ".api")
    res = api.bake_lightmaps(["Floor"], settings=api.BakeSettings(resolution=48, seed=3))
    np.save(os.path.join(os.path.dirname(out), "api.npy"), res.arrays["Floor/shadow"])
    report["api_stats"] = {k: res.stats[k] for k in ("texels", "tests_per_texel_mean", "seconds_total")}
    r = bpy.ops.penumbra.bake(objects=[{"name": "Floor"}], resolution=48, seed=3)
    img = bpy.data.images["Penumbra Floor shadow"]
    px = np.empty(len(img.pixels), dtype=np.float32)
    img.pixels.foreach_get(px)
    np.save(os.path.join(os.path.dirname(out), "operator.npy"), px.reshape(img.size[1], img.size[0], -1))
    report["operator"] = sorted(r)
    report["blend"] = blend
    with open(out, "w") as f:
        json.dump(report, f)
''')


def test_zip_installs_and_enables_in_fresh_blender(zips, tmp_path):
    if PLATFORM is None:
        pytest.skip(f"no extension platform for {platform.system()} {platform.machine()}")
    zip_path = zips[f"penumbra-0.1.0-{PLATFORM}.zip"]
    user = tmp_path / "blender_user"
    user.mkdir()
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user)}
    script = tmp_path / "install.py"
    script.write_text(INSTALL)
    report_path = tmp_path / "report.json"
    r = run(script, zip_path, report_path, ROOT, env=env)
    assert r.returncode == 0 and report_path.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert report["result"] == ["FINISHED"], report
    assert report["enabled"] and report["loaded"] == [True, True], (report, r.stderr[-3000:])
    installed = pathlib.Path(report["module_file"]).resolve()
    assert user.resolve() in installed.parents, f"installed outside the temporary user folder: {installed}"
    pkg_dir = installed.parent
    assert not any((pkg_dir / d).exists() for d in ("tests", "dev", "docs", "bench", ".venv", "tools")), \
        sorted(p.name for p in pkg_dir.iterdir())
    if PLATFORM != "macos_x64":
        # Blender installed the bundled wheel into the user's extension site-packages.
        assert list(user.glob("extensions/.local/lib/python3.*/site-packages/embreex/__init__.py")), \
            sorted(str(p.relative_to(user)) for p in user.glob("extensions/.local/**/*") if p.is_dir())[:20]
        assert report["embreex"], "embreex does not import after the install"
        py = "python%d.%d" % sys.version_info[:2]
        assert f"/{py}/site-packages/embreex" in pathlib.Path(report["embreex"]).as_posix(), report["embreex"]
    # The installed copy baked, and all three ways in give the same pixels:
    # the API and the operator there, the headless command from this repo.
    import numpy as np

    print("installed-copy bake:", report["api_stats"])
    assert report["operator"] == ["FINISHED"], report
    api = np.load(tmp_path / "api.npy")
    op = np.load(tmp_path / "operator.npy")
    assert api.shape == (48, 48, 1) and report["api_stats"]["texels"] == 48 * 48
    assert np.array_equal(op[..., 0], api[..., 0]), "operator and API pixels differ"
    assert api.min() == 0.0 and api.max() == 1.0 and np.mean((api > 0) & (api < 1)) > 0.05  # umbra, penumbra, light
    out_dir = tmp_path / "cli"
    r = run(ROOT / "tools" / "launch.py", "bake", report["blend"], "--output", out_dir, "--objects", "Floor",
            "--resolution", "48", "--seed", "3", "--format", "exr")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    import penumbra.pipeline.outputs as outputs

    cli, _ = outputs.read_image_file(out_dir / "Floor_shadow.exr")
    assert np.array_equal(cli[..., 0], api[..., 0]), "headless command and API pixels differ"


def test_manifest_claims_exactly_the_tested_blenders():
    """blender_version_min/max cover the series the matrix tests, no more:
    min is the oldest tested series' .0, max the series after the newest,
    and every tested series has its pinned requirements."""
    import re
    import tomllib

    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    script = (ROOT / "penumbra").read_text()
    tested = re.search(r'^ALL_BLENDERS="([^"]+)"', script, re.M).group(1).split()
    ci = re.search(r'^CI_BLENDERS="([^"]+)"', script, re.M).group(1).split()
    default = re.search(r'^DEFAULT_BLENDER=(\S+)', script, re.M).group(1)
    key = lambda v: tuple(map(int, v.split(".")))  # noqa: E731
    assert tested == sorted(tested, key=key)
    assert manifest["blender_version_min"] == tested[0] + ".0"
    major, minor = key(tested[-1])
    assert key(manifest["blender_version_max"])[:2] in ((major, minor + 1), (major + 1, 0))
    assert set(ci) == {default, tested[0], tested[-1]}  # CI: default, oldest, newest
    for v in tested:
        req = ROOT / ("requirements.txt" if v == default else f"requirements/blender-{v}.txt")
        pins = [line for line in req.read_text().splitlines() if line.startswith("bpy==")]
        assert len(pins) == 1 and pins[0].startswith(f"bpy=={v}."), (v, pins)
