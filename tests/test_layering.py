"""The package's layers, read from its import statements (an AST walk).

core (numpy only) <- pipeline (Blender glue, no UI) <- ui (every bpy.types
class and entry point) <- entry (api.py, __init__.py): an import may point
down or sideways, never up; core never imports Blender (mathutils only in
the mathutils-BVH backend, lazily); nothing shipped imports dev/; and no
files import each other in a circle. Module-level and function-level
imports count alike. The checker is a plain function of an import graph, so
the tests at the end feed it bad graphs and watch it fail.
"""
from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOT_SHIPPED = {"tests", "bench", "tools", "dev", "docs", "wheels", "requirements"}
LAYERS = {"core": 0, "pipeline": 1, "ui": 2}
ENTRY = 3  # api.py, __init__.py at the package root
BLENDER_MODULES = {"bpy", "bmesh", "bpy_extras", "mathutils", "gpu", "blf"}
MATHUTILS_ALLOWED = {"core.visibility.bvh"}


def shipped_modules(root: pathlib.Path = ROOT) -> dict:
    """{dotted module name: path} of every .py file the extension ships
    ("" is the package itself; "core" is core/__init__.py)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        top = rel.parts[0]
        if len(rel.parts) > 1 and (top in NOT_SHIPPED or top.startswith(".")):
            continue
        if "__pycache__" in rel.parts:
            continue
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _package_of(module: str, path: pathlib.Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def imports_of(module: str, path: pathlib.Path, modules: dict) -> tuple[set, set]:
    """(internal modules, external top-level names) that ``module`` imports
    anywhere in its file."""
    internal, external = set(), set()
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _package_of(module, path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                name = alias.name
                if name == "penumbra" or name.startswith("penumbra."):
                    internal.add(name.partition(".")[2])
                else:
                    external.add(name.partition(".")[0])
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                name = node.module or ""
                if name == "penumbra" or name.startswith("penumbra."):
                    base = name.partition(".")[2]
                else:
                    external.add(name.partition(".")[0])
                    continue
            else:
                parts = package.split(".") if package else []
                if node.level > 1:
                    parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(p for p in [*parts, node.module or ""] if p)
            for alias in node.names:
                sub = f"{base}.{alias.name}" if base else alias.name
                # "from . import gather" names a module; "from .job import Job" a name in one.
                internal.add(sub if sub in modules or _is_dev(sub) else base)
    return internal, external


def _is_dev(module: str) -> bool:
    return module == "dev" or module.startswith("dev.")


def import_graph(root: pathlib.Path = ROOT) -> tuple[dict, dict]:
    """({module: internal modules it imports}, {module: external names})."""
    modules = shipped_modules(root)
    graph, external = {}, {}
    for name, path in modules.items():
        graph[name], external[name] = imports_of(name, path, modules)
        graph[name].discard(name)
    return graph, external


def layer(module: str) -> int:
    top = module.partition(".")[0]
    if module in ("", "api"):
        return ENTRY
    return LAYERS.get(top, ENTRY)


def cycles(graph: dict) -> list:
    """Every strongly connected group of two or more modules (Tarjan)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def check(graph: dict, external: dict) -> list:
    """Every layering problem of an import graph, one line each."""
    problems = []
    for module in sorted(graph):
        for target in sorted(graph[module]):
            if _is_dev(target):
                problems.append(f"{module or '__init__'} imports {target}: nothing shipped may import dev/")
            elif layer(target) > layer(module):
                problems.append(f"{module or '__init__'} imports {target or '__init__'}: up a layer")
        if layer(module) == 0:
            for name in sorted(external.get(module, ())):
                if name in BLENDER_MODULES and not (name == "mathutils" and module in MATHUTILS_ALLOWED):
                    problems.append(f"{module} imports {name}: core never imports Blender")
    for group in cycles(graph):
        problems.append("import circle: " + " -> ".join(m or "__init__" for m in group))
    return problems


def reachable(graph: dict, start: str) -> set:
    seen, todo = set(), [start]
    while todo:
        v = todo.pop()
        if v in seen:
            continue
        seen.add(v)
        todo.extend(graph.get(v, ()))
    return seen


# -- the package as it is ---------------------------------------------------


def test_the_walk_finds_the_package():
    graph, external = import_graph()
    assert {"", "api", "core.shade", "pipeline.job", "pipeline.lightmap_job", "ui.bake_operator"} <= set(graph)
    assert not any(_is_dev(m) or m.startswith("tests") for m in graph)
    assert "pipeline.job" in graph["pipeline.lightmap_job"]  # relative imports resolve
    assert "numpy" in external["core.shade"]


def test_no_import_points_up_closes_a_circle_or_reaches_dev():
    graph, external = import_graph()
    assert check(graph, external) == []


def test_only_the_bvh_backend_of_core_touches_mathutils():
    _graph, external = import_graph()
    users = {m for m, names in external.items() if "mathutils" in names and layer(m) == 0}
    assert users <= MATHUTILS_ALLOWED


def test_the_walk_from_the_api_to_the_core_visits_each_file_once():
    """From ``api`` every import path runs down the layers without coming
    back to a file (no circle on the way), and reaches the core through the
    pipeline: api -> modal driver -> the jobs -> the job skeleton -> core."""
    graph, _external = import_graph()
    seen = reachable(graph, "api")
    assert {"pipeline.modal_driver", "pipeline.lightmap_job", "pipeline.camera_job", "pipeline.job",
            "pipeline.validation", "core.parallel.point_baker", "core.shade"} <= seen
    sub = {m: graph[m] & seen for m in seen}
    assert cycles(sub) == []
    # Along every edge the layer never rises, so a path cannot return to a
    # layer it left, and without circles it visits each file at most once.
    assert all(layer(t) <= layer(m) for m in sub for t in sub[m])
    # The two jobs know the skeleton, not each other.
    assert "pipeline.camera_job" not in graph["pipeline.lightmap_job"]
    assert "pipeline.lightmap_job" not in graph["pipeline.camera_job"]


# -- the checker fails on bad graphs ------------------------------------------


@pytest.mark.parametrize("graph, external, expect", [
    ({"core.a": {"pipeline.b"}, "pipeline.b": set()}, {}, "up a layer"),
    ({"pipeline.a": {"ui.b"}, "ui.b": set()}, {}, "up a layer"),
    ({"ui.a": {"api"}, "api": set()}, {}, "up a layer"),
    ({"pipeline.a": {"pipeline.b"}, "pipeline.b": {"pipeline.a"}}, {}, "import circle"),
    ({"ui.a": {"ui.b"}, "ui.b": {"ui.c"}, "ui.c": {"ui.a"}}, {}, "import circle"),
    ({"ui.a": {"dev.demo"}}, {}, "dev/"),
    ({"core.a": set()}, {"core.a": {"bpy"}}, "never imports Blender"),
    ({"core.shade": set()}, {"core.shade": {"mathutils"}}, "never imports Blender"),
])
def test_checker_catches(graph, external, expect):
    problems = check(graph, external)
    assert any(expect in p for p in problems), problems


def test_checker_accepts_downward_imports():
    graph = {"api": {"pipeline.a", "ui.b"}, "ui.b": {"pipeline.a"}, "pipeline.a": {"core.c"}, "core.c": set(),
             "core.visibility.bvh": set()}
    assert check(graph, {"core.visibility.bvh": {"mathutils"}, "ui.b": {"bpy"}}) == []


def test_checker_reads_function_level_imports(tmp_path):
    """A circle closed by an import inside a function counts too."""
    (tmp_path / "pipeline").mkdir()
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "pipeline" / "__init__.py").write_text("")
    (tmp_path / "pipeline" / "a.py").write_text("from . import b\n")
    (tmp_path / "pipeline" / "b.py").write_text("def f():\n    from .a import x\n    return x\n")
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "__init__.py").write_text("")
    (tmp_path / "core" / "c.py").write_text("def g():\n    from ..ui.panels import draw\n    import bpy\n")
    graph, external = import_graph(tmp_path)
    problems = check(graph, external)
    assert any("import circle: pipeline.a -> pipeline.b" in p for p in problems), problems
    assert any("core.c imports ui.panels: up a layer" in p for p in problems), problems
    assert any("core.c imports bpy" in p for p in problems), problems
