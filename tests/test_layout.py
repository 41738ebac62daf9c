"""Static checks of the repository layout (DESIGN.md "Layout", docs/ARCHITECTURE.md).

The import rules are checked on the whole import closure: every ``import`` and ``from ... import``
of every module (module level, inside functions, classes, ``if`` and ``try`` blocks alike), relative
imports resolved to module names, ``importlib.import_module("...")`` and ``__import__("...")`` read
as imports, and project modules followed transitively (with their parent packages, whose
``__init__`` runs first). Layers, imports going down only:

    watch_blender/: operators/ -> addon/ -> core/     (shipped, the extension root; addon may import bpy)
    evaluation/ -> training/ -> watch_blender.core    (not shipped; torch and scipy live here)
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
ROOT_MODULE = "watch_blender"  # the extension package (its folder is the zip's root)
CORE, ADDON, OPERATORS = (f"{ROOT_MODULE}.{p}" for p in ("core", "addon", "operators"))
SHIPPED_PACKAGES = (CORE, ADDON, OPERATORS)
BLENDER = {"bpy", "bpy_extras", "bmesh", "mathutils", "addon_utils"}
NOT_SHIPPED = {"torch", "onnxscript", "scipy", "training", "evaluation"}
FORBIDDEN_IN_CORE = NOT_SHIPPED | BLENDER | {ADDON, OPERATORS}
FORBIDDEN_IN_TRAINING = {"evaluation"}  # evaluation imports training, never the reverse
# Walked past: hidden folders (.git, .venv) and __pycache__ anywhere; the root's caches and outputs.
SKIP_TOP_DIRS = {"cache", "build", "dist", "out"}
DYNAMIC_CALLS = {"import_module", "__import__"}
# Shipped modules allowed an import the checker cannot read (a computed name): none, so that the
# rules above see every import the add-on runs.
ALLOWED_DYNAMIC: set[str] = set()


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
            if parts:  # a root __init__.py would make the repository a package: test_no_root_package
                out[".".join(parts)] = pathlib.Path(dirpath) / name
    return out


def read_imports(path: pathlib.Path, module: str) -> tuple[list[tuple[str, int]], list[int], list[str]]:
    """(imported names, lines of computed dynamic imports, errors) of one module, at every depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    parts = module.split(".")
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
            if fname not in DYNAMIC_CALLS:
                continue
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and not arg.value.startswith("."):
                names.append((arg.value, node.lineno))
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
    parent packages), or ([], its external top-level name). The extension package is a parent that
    is never implied: its load imports nothing (test_root_init_imports_no_bpy_at_load) and its
    register() runs only when Blender calls it, so importing watch_blender.core runs no operator."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in g.files:
            mods = [".".join(parts[:k]) for k in range(1, n + 1) if ".".join(parts[:k]) in g.files]
            return [m for m in mods if m != ROOT_MODULE or n == 1], None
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
        for m in resolve(g, r)[0]:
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


def _under(name: str, packages: set[str] | tuple[str, ...]) -> bool:
    """name is one of the dotted packages or inside one ('watch_blender.core.result' is inside
    'watch_blender.core'; 'torch.nn' inside 'torch')."""
    parts = name.split(".")
    return any(".".join(parts[:k]) in packages for k in range(1, len(parts) + 1))


def violations(g: Graph, roots: list[str], forbidden: set[str]) -> list[str]:
    """Every forbidden name (a project package, at any depth, or an external top-level name) reached
    from roots, with the chain of imports that reaches it."""
    reached, external = closure(g, roots)
    out = []
    for module, edge in reached.items():
        if _under(module, forbidden):
            out.append(_chain(reached, module, edge))
    for name, edge in external.items():
        if name in forbidden:
            out.append(_chain(reached, name, edge))
    return sorted(out)


def modules_of(g: Graph, *packages: str) -> list[str]:
    return sorted(m for m in g.files if _under(m, packages))


def shipped_roots(g: Graph) -> list[str]:
    return modules_of(g, ROOT_MODULE)


# --------------------------------------------------------------------------------------------------
# The rules, on this repository


GRAPH = build_graph(ROOT)


def test_the_graph_reads_every_module():
    assert not GRAPH.errors, GRAPH.errors
    for pkg in (ROOT_MODULE, *SHIPPED_PACKAGES, "training", "evaluation"):
        assert f"{pkg}" in GRAPH.files, pkg
    for name in ("training", "evaluation"):  # beside the extension package, never inside it
        assert not (ROOT / ROOT_MODULE / name).exists() and not (ROOT / ROOT_MODULE / "core" / name).exists()


def test_no_root_package():
    """The extension root is the package watch_blender/, not the repository: no double layout."""
    assert not (ROOT / "__init__.py").exists() and not (ROOT / "blender_manifest.toml").exists()
    for old in ("core", "operators"):
        assert not (ROOT / old).exists(), f"{old}/ lives in {ROOT_MODULE}/ now"


def test_every_subpackage_of_the_extension_is_shipped():
    subpackages = {f"{ROOT_MODULE}.{p.parent.name}" for p in (ROOT / ROOT_MODULE).glob("*/__init__.py")}
    assert subpackages == set(SHIPPED_PACKAGES)


def test_core_never_reaches_training_evaluation_blender_torch_or_scipy():
    bad = violations(GRAPH, modules_of(GRAPH, CORE), FORBIDDEN_IN_CORE)
    assert not bad, "core/ reaches:\n" + "\n".join(bad)


def test_nothing_shipped_reaches_torch_scipy_training_or_evaluation():
    bad = violations(GRAPH, shipped_roots(GRAPH), NOT_SHIPPED)
    assert not bad, "the shipped modules reach:\n" + "\n".join(bad)


def test_the_blender_side_never_imports_the_operators():
    """operators -> addon -> core: registration sits with the operators, above both."""
    bad = violations(GRAPH, modules_of(GRAPH, ADDON), {OPERATORS})
    assert not bad, "addon/ reaches the operators:\n" + "\n".join(bad)


def _absolute_own_imports(path: pathlib.Path) -> list[int]:
    """Lines of absolute imports of the extension package or of its old top-level names."""
    own = {ROOT_MODULE, "core", "addon", "operators"}
    lines = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            lines += [node.lineno for a in node.names if a.name.split(".")[0] in own]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] in own:
            lines.append(node.lineno)
    return lines


def test_shipped_code_imports_its_own_package_only_relatively():
    """Installed, the package is bl_ext.<repo>.watch_blender: an absolute watch_blender.* (or core.*)
    import would find nothing there, or a second copy."""
    bad = [f"{m}:{n}" for m in shipped_roots(GRAPH) for n in _absolute_own_imports(GRAPH.files[m])]
    assert not bad, bad


def test_training_never_imports_evaluation():
    bad = violations(GRAPH, modules_of(GRAPH, "training"), FORBIDDEN_IN_TRAINING)
    assert not bad, "training/ reaches (evaluation imports training, not the reverse):\n" + "\n".join(bad)


def test_the_closure_follows_what_the_add_on_runs():
    """A checker that follows nothing passes everything: from the package's __init__.py alone
    (whose imports are all inside functions) the walk must reach the operators, the pipeline, the
    network's runner and the Blender modules, through relative and function-level imports."""
    reached, external = closure(GRAPH, [ROOT_MODULE])
    for m in ("operators.registration", "operators.import_video", "addon.job_runner", "core.pipeline",
              "core.model.predict", "core.perception.frontend", "core.result"):  # fmt: skip
        assert f"{ROOT_MODULE}.{m}" in reached, m
    assert {"bpy", "numpy", "cv2", "onnxruntime"} <= set(external)
    core_reached, core_external = closure(GRAPH, modules_of(GRAPH, CORE))
    assert {"numpy", "cv2", "onnxruntime"} <= set(core_external)
    assert not {m for m in core_reached if not _under(m, {CORE})}


def test_shipped_code_imports_no_computed_names():
    reached, _ = closure(GRAPH, shipped_roots(GRAPH))
    dynamic = {m for m in reached if GRAPH.dynamic.get(m)}
    assert dynamic <= ALLOWED_DYNAMIC, f"imports of computed names in {sorted(dynamic - ALLOWED_DYNAMIC)}"


def test_training_and_evaluation_are_not_shipped():
    """The build stages the package folder's contents alone; training/ and evaluation/ are outside."""
    from scripts import build_extension

    assert build_extension.PACKAGE == ROOT / ROOT_MODULE
    assert {f"{ROOT_MODULE}.{p}" for p in build_extension.SHIPPED_PACKAGES} == set(SHIPPED_PACKAGES)


# --------------------------------------------------------------------------------------------------
# The checker on planted violations


def _tree(root: pathlib.Path, files: dict[str, str]) -> pathlib.Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


CLEAN = {
    "watch_blender/__init__.py": "def register():\n    from .operators import reg\n",
    "watch_blender/core/__init__.py": "",
    "watch_blender/core/a.py": "import numpy as np\nfrom . import b\n",
    "watch_blender/core/b.py": "def f():\n    from .sub import c\n",
    "watch_blender/core/sub/__init__.py": "",
    "watch_blender/core/sub/c.py": "import json\n",
    "watch_blender/addon/__init__.py": "",
    "watch_blender/addon/ui.py": "import bpy\nfrom ..core import a\n",
    "watch_blender/operators/__init__.py": "",
    "watch_blender/operators/reg.py": "from ..addon import ui\n",
    "training/__init__.py": "",
    "training/t.py": "import torch\nimport scipy\nfrom watch_blender.core import a\n",
    "evaluation/__init__.py": "",
    "evaluation/e.py": "from training import t\n",
}


def test_the_checker_passes_a_clean_tree(tmp_path):
    g = build_graph(_tree(tmp_path, CLEAN))
    assert not g.errors
    assert violations(g, modules_of(g, CORE), FORBIDDEN_IN_CORE) == []
    assert violations(g, shipped_roots(g), NOT_SHIPPED) == []
    assert violations(g, modules_of(g, ADDON), {OPERATORS}) == []
    assert violations(g, modules_of(g, "training"), FORBIDDEN_IN_TRAINING) == []
    reached, external = closure(g, [ROOT_MODULE])
    expected = {f"{ROOT_MODULE}.{m}" for m in ("operators.reg", "addon.ui", "core.a", "core.b", "core.sub.c")}
    assert expected <= set(reached) and "bpy" in external


def test_the_checker_finds_a_function_level_import_two_modules_deep(tmp_path):
    """``import training`` inside a function of core/sub/c.py, reached from core.a only through a
    relative import inside a function of core/b.py."""
    files = {**CLEAN, "watch_blender/core/sub/c.py": "import json\n\ndef late():\n    import training\n"}
    g = build_graph(_tree(tmp_path, files))
    bad = violations(g, modules_of(g, CORE), FORBIDDEN_IN_CORE)
    assert bad and all(v.startswith("training") for v in bad), bad
    assert any("core.sub.c:4" in v for v in bad), bad
    # and from the shipped side, whose only entry is the package's register()
    assert any("core.sub.c:4" in v for v in violations(g, [ROOT_MODULE], NOT_SHIPPED))


def test_the_checker_finds_every_kind_of_hidden_import(tmp_path):
    cases = {
        "core/b.py": (
            "class K:\n    def m(self):\n        try:\n            import scipy.linalg\n"
            "        except ImportError:\n            pass\n",
            "scipy",
        ),  # fmt: skip
        "core/sub/c.py": ("def f():\n    from .... import evaluation\n", "evaluation"),
        "core/a.py": ("import importlib\nM = importlib.import_module('torch.nn')\n", "torch"),
        "core/__init__.py": ("__import__('mathutils')\n", "mathutils"),
        "core/evil.py": ("def f():\n    from ..addon import ui\n", ADDON),  # core never reaches back
        "addon/ui.py": ("import bpy\n\ndef f():\n    from training.t import x\n", "training"),
        "operators/__init__.py": ("def f():\n    from ..core import evil\n", "torch"),
    }
    for rel, (text, name) in cases.items():
        root = tmp_path / rel.replace("/", "_")
        extra = {"watch_blender/core/evil.py": "import torch\n"}
        g = build_graph(_tree(root, {**CLEAN, **extra, f"{ROOT_MODULE}/{rel}": text}))
        forbidden = FORBIDDEN_IN_CORE if rel.startswith("core") else NOT_SHIPPED
        roots = modules_of(g, CORE) if rel.startswith("core") else shipped_roots(g)
        if rel == "operators/__init__.py":
            roots = [OPERATORS]  # core.evil is reached only through this function-level import
        bad = violations(g, roots, forbidden)
        assert any(_under(v.split(" <- ")[0], {name}) for v in bad), (rel, bad)


def test_the_checker_finds_the_blender_side_importing_the_operators(tmp_path):
    files = {
        **CLEAN,
        "watch_blender/addon/ui.py": "import bpy\n\ndef f():\n    from ..operators import reg\n",
    }
    g = build_graph(_tree(tmp_path, files))
    bad = violations(g, modules_of(g, ADDON), {OPERATORS})
    assert any(v.startswith(f"{OPERATORS}.reg <- {ADDON}.ui:4") for v in bad), bad


def test_the_checker_sees_a_computed_import_and_an_absolute_own_import(tmp_path):
    files = {
        **CLEAN,
        "watch_blender/addon/ui.py": "import importlib\n\ndef f(n):\n    return importlib.import_module(n)\n",
        "watch_blender/operators/reg.py": "from watch_blender.addon import ui\n",
    }
    g = build_graph(_tree(tmp_path, files))
    assert g.dynamic[f"{ADDON}.ui"] == [4]
    assert _absolute_own_imports(g.files[f"{OPERATORS}.reg"]) == [1]


def test_the_checker_finds_training_importing_evaluation(tmp_path):
    files = {**CLEAN, "training/t.py": "def f():\n    from evaluation import e\n"}
    g = build_graph(_tree(tmp_path, files))
    assert violations(g, modules_of(g, "training"), FORBIDDEN_IN_TRAINING)


def test_the_checker_finds_a_violation_planted_in_a_copy_of_this_repository(tmp_path):
    ignore = shutil.ignore_patterns("__pycache__", "assets")
    shutil.copytree(ROOT / ROOT_MODULE, tmp_path / ROOT_MODULE, ignore=ignore)
    g = build_graph(tmp_path)
    assert violations(g, shipped_roots(g), NOT_SHIPPED) == []
    target = tmp_path / ROOT_MODULE / "core" / "result.py"
    target.write_text(target.read_text() + "\n\ndef _planted():\n    import training.train\n")
    g = build_graph(tmp_path)
    planted = f"training <- {CORE}.result:"
    assert any(v.startswith(planted) for v in violations(g, [ROOT_MODULE], NOT_SHIPPED))
    assert any(v.startswith(planted) for v in violations(g, [f"{CORE}.pipeline"], FORBIDDEN_IN_CORE))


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
    """Blender loads the package's __init__.py before register(); core stays usable without bpy."""
    assert not _module_level_imports(ROOT / ROOT_MODULE / "__init__.py")
    assert all(_under(n, {OPERATORS}) for n, _ in GRAPH.imports[ROOT_MODULE])


def test_manifest():
    m = tomllib.loads((ROOT / ROOT_MODULE / "blender_manifest.toml").read_text())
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
