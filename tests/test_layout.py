"""Static checks of the repository layout (DESIGN.md "Layout", docs/ARCHITECTURE.md).

The import rules are checked on the whole import closure: every ``import`` and ``from ... import``
of every module (module level, inside functions, classes, ``if`` and ``try`` blocks alike), relative
imports resolved to module names, ``importlib.import_module("...")``, ``__import__("...")`` and the
Blender side's ``core_module("...")`` read as imports, and project modules followed transitively
(with their parent packages, whose ``__init__`` runs first). Layers, imports going down only:

    watch_blender/ operators/ __init__.py  ->  core/          (shipped; the Blender side may import bpy)
    evaluation/  ->  training/  ->  core/                     (not shipped; torch and scipy live here)
"""

from __future__ import annotations

import ast
import os
import pathlib
import shutil
import sys
import tomllib
from collections import deque
from dataclasses import dataclass, field

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROOT_MODULE = "<root>"  # the repository root's __init__.py: the extension package itself
SHIPPED_PACKAGES = ("core", "watch_blender", "operators")
BLENDER = {"bpy", "bpy_extras", "bmesh", "mathutils", "addon_utils"}
NOT_SHIPPED = {"torch", "onnxscript", "scipy", "training", "evaluation"}
FORBIDDEN_IN_CORE = NOT_SHIPPED | BLENDER
FORBIDDEN_IN_TRAINING = {"evaluation"}  # evaluation imports training, never the reverse
# Walked past: hidden folders (.git, .venv) and __pycache__ anywhere; the root's caches and outputs.
SKIP_TOP_DIRS = {"cache", "build", "dist", "out"}
DYNAMIC_CALLS = {"import_module", "__import__"}
# Imports the checker cannot read (a computed name): only core_module's own, whose every caller
# passes a literal that the checker reads as core.<name>.
ALLOWED_DYNAMIC = {"watch_blender._core"}


# --------------------------------------------------------------------------------------------------
# The checker


@dataclass
class Graph:
    """The project's modules and what each imports (absolute dotted names, with line numbers)."""

    root: pathlib.Path
    files: dict[str, pathlib.Path] = field(default_factory=dict)
    imports: dict[str, list[tuple[str, int]]] = field(default_factory=dict)
    dynamic: dict[str, list[int]] = field(default_factory=dict)  # computed names: cannot be followed
    errors: list[str] = field(default_factory=list)  # relative imports past the top, syntax errors


def project_files(root: pathlib.Path) -> dict[str, pathlib.Path]:
    """{module name: path} of every .py under root outside hidden folders, __pycache__ and the
    root's SKIP_TOP_DIRS."""
    out: dict[str, pathlib.Path] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        rel = pathlib.Path(dirpath).relative_to(root).parts
        skip = {"__pycache__"} | (SKIP_TOP_DIRS if not rel else set())
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d not in skip)
        if not all(p.isidentifier() for p in rel):
            continue
        for name in sorted(filenames):
            if not name.endswith(".py") or not name[:-3].isidentifier():
                continue
            parts = [*rel] if name == "__init__.py" else [*rel, name[:-3]]
            out[".".join(parts) or ROOT_MODULE] = pathlib.Path(dirpath) / name
    return out


def read_imports(path: pathlib.Path, module: str) -> tuple[list[tuple[str, int]], list[int], list[str]]:
    """(imported names, lines of computed dynamic imports, errors) of one module, at every depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    parts = [] if module == ROOT_MODULE else module.split(".")
    package = parts if path.name == "__init__.py" else parts[:-1]
    names: list[tuple[str, int]] = []
    dynamic: list[int] = []
    errors: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base: list[str] = []
            if node.level:
                up = node.level - 1
                if up > len(package):
                    errors.append(f"{module}:{node.lineno}: relative import beyond the top-level package")
                    continue
                base = package[: len(package) - up]
            base += node.module.split(".") if node.module else []
            if base:
                names.append((".".join(base), node.lineno))
            names += [(".".join([*base, a.name]), node.lineno) for a in node.names if a.name != "*"]
        elif isinstance(node, ast.Call):
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if fname not in DYNAMIC_CALLS and fname != "core_module":
                continue
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and not arg.value.startswith("."):
                names.append((("core." if fname == "core_module" else "") + arg.value, node.lineno))
            else:
                dynamic.append(node.lineno)
    return names, dynamic, errors


def build_graph(root: pathlib.Path) -> Graph:
    g = Graph(root, project_files(root))
    for module, path in g.files.items():
        try:
            g.imports[module], g.dynamic[module], errors = read_imports(path, module)
        except SyntaxError as exc:
            g.imports[module], g.dynamic[module], errors = [], [], [f"{module}: {exc}"]
        g.errors += errors
    return g


def resolve(g: Graph, name: str) -> tuple[list[str], str | None]:
    """A dotted name -> (the project modules it runs: its longest module prefix and that module's
    parent packages; the root package is never implied), or ([], its external top-level name)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in g.files:
            return [".".join(parts[:k]) for k in range(1, n + 1) if ".".join(parts[:k]) in g.files], None
    return [], parts[0]


def closure(
    g: Graph, roots: list[str]
) -> tuple[dict[str, tuple[str, int] | None], dict[str, tuple[str, int]]]:
    """The project modules reached from roots ({module: (importer, line) or None for a root}) and the
    external top-level names reached ({name: (importer, line)}), following project modules."""
    reached: dict[str, tuple[str, int] | None] = {}
    external: dict[str, tuple[str, int]] = {}
    queue: deque[str] = deque()
    for r in roots:
        for m in resolve(g, r)[0] if r != ROOT_MODULE else [ROOT_MODULE]:
            if m not in reached:
                reached[m] = None
                queue.append(m)
    while queue:
        module = queue.popleft()
        for name, line in g.imports.get(module, []):
            mods, ext = resolve(g, name)
            if ext is not None:
                external.setdefault(ext, (module, line))
            for m in mods:
                if m not in reached:
                    reached[m] = (module, line)
                    queue.append(m)
    return reached, external


def _chain(reached: dict[str, tuple[str, int] | None], label: str, edge: tuple[str, int] | None) -> str:
    """``label <- importer:line <- its importer:line ...`` back to a root."""
    steps = [label]
    while edge is not None:
        steps.append(f"{edge[0]}:{edge[1]}")
        edge = reached[edge[0]]
    return " <- ".join(steps)


def violations(g: Graph, roots: list[str], forbidden: set[str]) -> list[str]:
    """Every forbidden top-level name (project package or external) reached from roots, with the
    chain of imports that reaches it."""
    reached, external = closure(g, roots)
    out = []
    for module, edge in reached.items():
        if module.split(".")[0] in forbidden:
            out.append(_chain(reached, module, edge))
    for name, edge in external.items():
        if name in forbidden:
            out.append(_chain(reached, name, edge))
    return sorted(out)


def modules_of(g: Graph, *packages: str) -> list[str]:
    return sorted(m for m in g.files if m.split(".")[0] in packages)


def shipped_roots(g: Graph) -> list[str]:
    return [ROOT_MODULE, *modules_of(g, *SHIPPED_PACKAGES)]


# --------------------------------------------------------------------------------------------------
# The rules, on this repository


GRAPH = build_graph(ROOT)


def test_the_graph_reads_every_module():
    assert not GRAPH.errors, GRAPH.errors
    for pkg in (*SHIPPED_PACKAGES, "training", "evaluation"):
        assert f"{pkg}" in GRAPH.files, pkg
    assert ROOT_MODULE in GRAPH.files
    assert "core.training" not in GRAPH.files and "core.evaluation" not in GRAPH.files
    assert not (ROOT / "core" / "training").exists() and not (ROOT / "core" / "evaluation").exists()


def test_core_never_reaches_training_evaluation_blender_torch_or_scipy():
    bad = violations(GRAPH, modules_of(GRAPH, "core"), FORBIDDEN_IN_CORE)
    assert not bad, "core/ reaches:\n" + "\n".join(bad)


def test_nothing_shipped_reaches_torch_scipy_training_or_evaluation():
    bad = violations(GRAPH, shipped_roots(GRAPH), NOT_SHIPPED)
    assert not bad, "the shipped modules reach:\n" + "\n".join(bad)


def test_the_blender_side_never_imports_the_operators():
    """operators -> watch_blender -> core: registration sits with the operators, above both."""
    bad = violations(GRAPH, modules_of(GRAPH, "watch_blender"), {"operators"})
    assert not bad, "watch_blender/ reaches the operators:\n" + "\n".join(bad)


def test_training_never_imports_evaluation():
    bad = violations(GRAPH, modules_of(GRAPH, "training"), FORBIDDEN_IN_TRAINING)
    assert not bad, "training/ reaches (evaluation imports training, not the reverse):\n" + "\n".join(bad)


def test_the_closure_follows_what_the_add_on_runs():
    """A checker that follows nothing passes everything: from the root __init__.py alone (whose
    imports are all inside functions) the walk must reach the operators, the pipeline, the network's
    runner and the Blender modules, through relative, function-level and core_module imports."""
    reached, external = closure(GRAPH, [ROOT_MODULE])
    for m in ("operators.registration", "operators.import_video", "watch_blender.job_runner",
              "core.pipeline", "core.model.predict", "core.perception.frontend", "core.result"):  # fmt: skip
        assert m in reached, m
    assert {"bpy", "numpy", "cv2", "onnxruntime"} <= set(external)
    core_reached, core_external = closure(GRAPH, modules_of(GRAPH, "core"))
    assert {"numpy", "cv2", "onnxruntime"} <= set(core_external)
    assert not {m for m in core_reached if not m.startswith("core")}


def test_shipped_dynamic_imports_are_only_core_module():
    reached, _ = closure(GRAPH, shipped_roots(GRAPH))
    dynamic = {m for m in reached if GRAPH.dynamic.get(m)}
    assert dynamic <= ALLOWED_DYNAMIC, f"imports of computed names in {sorted(dynamic - ALLOWED_DYNAMIC)}"


def test_training_and_evaluation_are_not_shipped():
    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    excluded = m["build"]["paths_exclude_pattern"]
    assert "/training/" in excluded and "/evaluation/" in excluded
    from scripts import build_extension

    assert set(build_extension.SHIPPED_PACKAGES) == set(SHIPPED_PACKAGES)


# --------------------------------------------------------------------------------------------------
# The checker on planted violations


def _tree(root: pathlib.Path, files: dict[str, str]) -> pathlib.Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


CLEAN = {
    "__init__.py": "def register():\n    from .watch_blender import ui\n",
    "core/__init__.py": "",
    "core/a.py": "import numpy as np\nfrom . import b\n",
    "core/b.py": "def f():\n    from .sub import c\n",
    "core/sub/__init__.py": "",
    "core/sub/c.py": "import json\n",
    "watch_blender/__init__.py": "",
    "watch_blender/ui.py": "import bpy\nfrom core import a\n",
    "operators/__init__.py": "",
    "training/__init__.py": "",
    "training/t.py": "import torch\nimport scipy\nfrom core import a\n",
    "evaluation/__init__.py": "",
    "evaluation/e.py": "from training import t\n",
}


def test_the_checker_passes_a_clean_tree(tmp_path):
    g = build_graph(_tree(tmp_path, CLEAN))
    assert not g.errors
    assert violations(g, modules_of(g, "core"), FORBIDDEN_IN_CORE) == []
    assert violations(g, shipped_roots(g), NOT_SHIPPED) == []
    assert violations(g, modules_of(g, "training"), FORBIDDEN_IN_TRAINING) == []
    reached, external = closure(g, [ROOT_MODULE])
    assert {"watch_blender.ui", "core.a", "core.b", "core.sub.c"} <= set(reached) and "bpy" in external


def test_the_checker_finds_a_function_level_import_two_modules_deep(tmp_path):
    """``import training`` inside a function of core/sub/c.py, reached from core.a only through a
    relative import inside a function of core/b.py."""
    files = {**CLEAN, "core/sub/c.py": "import json\n\ndef late():\n    import training\n"}
    g = build_graph(_tree(tmp_path, files))
    bad = violations(g, modules_of(g, "core"), FORBIDDEN_IN_CORE)
    assert bad and all(v.startswith("training") for v in bad), bad
    assert any("core.sub.c:4" in v for v in bad), bad
    # and from the shipped side, whose only entry is the root's register()
    assert any("core.sub.c:4" in v for v in violations(g, [ROOT_MODULE], NOT_SHIPPED))


def test_the_checker_finds_every_kind_of_hidden_import(tmp_path):
    cases = {
        "core/b.py": (
            "class K:\n    def m(self):\n        try:\n            import scipy.linalg\n"
            "        except ImportError:\n            pass\n",
            "scipy",
        ),  # fmt: skip
        "core/sub/c.py": ("def f():\n    from ... import evaluation\n", "evaluation"),
        "core/a.py": ("import importlib\nM = importlib.import_module('torch.nn')\n", "torch"),
        "core/__init__.py": ("__import__('mathutils')\n", "mathutils"),
        "watch_blender/ui.py": ("import bpy\n\ndef f():\n    from training.t import x\n", "training"),
        "operators/__init__.py": (
            "def f():\n    from watch_blender._core import core_module\n    return core_module('evil')\n",
            "torch",
        ),  # fmt: skip
    }
    for rel, (text, name) in cases.items():
        root = tmp_path / rel.replace("/", "_")
        extra = {"core/evil.py": "import torch\n", "watch_blender/_core.py": ""}
        g = build_graph(_tree(root, {**CLEAN, **extra, rel: text}))
        forbidden = NOT_SHIPPED if rel.startswith(("watch_blender", "operators")) else FORBIDDEN_IN_CORE
        roots = shipped_roots(g) if forbidden is NOT_SHIPPED else modules_of(g, "core")
        if rel == "operators/__init__.py":
            roots = ["operators"]  # core.evil is reached only through core_module('evil')
        bad = violations(g, roots, forbidden)
        assert any(v.split(" <- ")[0].split(".")[0] == name for v in bad), (rel, bad)


def test_the_checker_finds_training_importing_evaluation(tmp_path):
    files = {**CLEAN, "training/t.py": "def f():\n    from evaluation import e\n"}
    g = build_graph(_tree(tmp_path, files))
    assert violations(g, modules_of(g, "training"), FORBIDDEN_IN_TRAINING)


def test_the_checker_finds_a_violation_planted_in_a_copy_of_this_repository(tmp_path):
    for pkg in SHIPPED_PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "assets"))
    shutil.copy2(ROOT / "__init__.py", tmp_path / "__init__.py")
    g = build_graph(tmp_path)
    assert violations(g, shipped_roots(g), NOT_SHIPPED) == []
    target = tmp_path / "core" / "result.py"
    target.write_text(target.read_text() + "\n\ndef _planted():\n    import training.train\n")
    g = build_graph(tmp_path)
    assert any(v.startswith("training <- core.result:") for v in violations(g, [ROOT_MODULE], NOT_SHIPPED))
    assert any(
        v.startswith("training <- core.result:") for v in violations(g, ["core.pipeline"], FORBIDDEN_IN_CORE)
    )


# --------------------------------------------------------------------------------------------------
# Other layout checks


def _module_level_imports(path: pathlib.Path) -> set[str]:
    """Top-level package names imported at module level (not inside functions or classes)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()

    def visit(nodes):
        for node in nodes:
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
            elif isinstance(node, (ast.If, ast.Try, ast.With)):
                visit(getattr(node, "body", []))
                visit(getattr(node, "orelse", []))
                visit(getattr(node, "finalbody", []))
                for h in getattr(node, "handlers", []):
                    visit(h.body)

    visit(tree.body)
    return names


def test_the_module_level_checker_skips_functions(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import os\ntry:\n    import bpy\nexcept ImportError:\n    pass\ndef f():\n    import torch\n"
    )
    assert _module_level_imports(bad) == {"os", "bpy"}


def test_root_init_imports_no_bpy_at_load():
    """Blender loads the root __init__.py before register(); core stays usable without bpy."""
    assert not _module_level_imports(ROOT / "__init__.py")
    assert {n.split(".")[0] for n, _ in GRAPH.imports[ROOT_MODULE]} == {"operators"}


def test_manifest():
    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert m["schema_version"] == "1.0.0" and m["id"] == "watch_blender" and m["type"] == "add-on"
    assert m["blender_version_min"] == "4.2.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert m["permissions"]["files"]


def test_every_benchmark_and_script_imports():
    """Benchmarks and scripts are not run by the tests, so at least prove their imports resolve.

    One subprocess imports each file by path (their work sits under ``if __name__ == "__main__"``),
    which catches a module or a name that a refactor removed.
    """
    import subprocess

    files = sorted(str(p) for d in ("benchmarks", "scripts") for p in (ROOT / d).glob("*.py"))
    code = (
        "import importlib.util, sys\n"
        "for i, f in enumerate(sys.argv[1:]):\n"
        "    spec = importlib.util.spec_from_file_location(f'_probe_{i}', f)\n"
        "    mod = sys.modules[spec.name] = importlib.util.module_from_spec(spec)\n"
        "    spec.loader.exec_module(mod)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, *files], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
