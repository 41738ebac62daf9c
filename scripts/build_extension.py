"""Build the installable Blender extension: one zip per platform, with its run-time wheels inside.

    python scripts/build_extension.py --platform linux-x64|windows-x64|macos-arm64|macos-x64|all --out dist/

For each platform: copy the add-on's run-time files into build/extension/<platform>/ (the contents
of watch_blender/, the extension root: its __init__.py, __main__.py and SHIPPED_PACKAGES core/,
addon/, operators/, with core/assets: the default body, the BlazePose ONNX models and the WATCH
model when present), download the wheels Blender does not bundle for that platform and for each
Python that Blender versions use (3.11: Blender 4.2-5.0; 3.13: Blender 5.1+) into cache/wheels/,
write the platform's blender_manifest.toml (watch_blender/blender_manifest.toml plus
``platforms``, ``wheels``), validate it and build dist/watch_blender-<version>-<platform>.zip with
Blender's own extension tool (bundled in bpy). Blender installs only the wheels that match its
platform and Python, so one zip serves 4.2-5.x.

numpy is bundled with Blender and mediapipe is not shipped: the keypoint stage runs the BlazePose
ONNX models on onnxruntime (watch_blender/core/perception/blazepose_onnx.py). Downloads go through
pip and the configured index; wheels already in cache/wheels/ are reused without asking the index,
so a second build runs offline. docs/PACKAGING.md describes the result.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "dist"
DEFAULT_WHEEL_CACHE = ROOT / "cache" / "wheels"
DEFAULT_STAGING = ROOT / "build" / "extension"
PACKAGE = ROOT / "watch_blender"  # the extension root: its contents are the zip's root
BLAZEPOSE_DIR = PACKAGE / "core" / "assets" / "blazepose"
BLAZEPOSE_FILES = ("pose_detection.onnx", "pose_landmark_full.onnx")
WATCH_MODEL = PACKAGE / "core" / "assets" / "watch_small.onnx"

# Python of each Blender line: 4.2-5.0 run 3.11, 5.1+ run 3.13.
PYTHON_VERSIONS = ("3.11", "3.13")

# What the run time imports beyond Blender's bundled Python (which has numpy). Pins match
# requirements.txt. scipy is not shipped: only training and the tests use it.
RUNTIME_WHEELS = {
    "onnxruntime": "1.32.0",
    "opencv-python-headless": "4.11.0.86",
}
IMPORT_NAMES = {"onnxruntime": "onnxruntime", "opencv-python-headless": "cv2"}


@dataclass(frozen=True)
class Platform:
    """A Blender platform name and the pip platform tags whose wheels run there."""

    name: str
    pip_platforms: tuple[str, ...]
    # Pins that have no wheel for this platform, replaced by the nearest release that has one.
    overrides: tuple[tuple[str, str], ...] = ()

    def pins(self) -> dict[str, str]:
        return {**RUNTIME_WHEELS, **dict(self.overrides)}


PLATFORMS: dict[str, Platform] = {
    # Blender 4.2+ needs glibc 2.28; pip does not expand manylinux_2_28 to the legacy
    # manylinux2014 alias that opencv and scipy are tagged with, so all three are named.
    "linux-x64": Platform(
        "linux-x64", ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64")
    ),
    "windows-x64": Platform("windows-x64", ("win_amd64",)),
    # onnxruntime 1.32.0's only macOS wheel is macosx_14_0_arm64; pip accepts older macOS tags too.
    "macos-arm64": Platform("macos-arm64", ("macosx_14_0_arm64",)),
    # onnxruntime stopped publishing x86_64 macOS wheels after 1.23.2 (macosx_13_0_x86_64).
    "macos-x64": Platform("macos-x64", ("macosx_13_0_x86_64",), (("onnxruntime", "1.23.2"),)),
}

# The packages the zip holds, beside the package's __init__.py, __main__.py and the manifest.
# training/ and evaluation/ (torch, scipy, mocap, rendering, harnesses) sit outside watch_blender/
# at the repository's top level and are not shipped.
SHIPPED_PACKAGES = ("core", "addon", "operators")
ROOT_FILES = ("__init__.py", "__main__.py")

_IGNORE_NAMES = {"__pycache__", ".gitignore", ".DS_Store"}
_IGNORE_SUFFIXES = (".pyc", ".pyo", ".tmp")


class BuildError(RuntimeError):
    """A step of the build failed; the message says which and what to do."""


def log(msg: str) -> None:
    print(f"[build_extension] {msg}", flush=True)


# --------------------------------------------------------------------------------------------------
# Blender's extension tool


def blender_ext_tool() -> Path:
    """Path of blender_ext.py inside the installed bpy module (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise BuildError("The bpy module is not installed: run `make setup` (or scripts/setup_env.sh) first.")
    found = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"blender_ext.py not found under {Path(spec.origin).parent}; is bpy 4.2+ installed?")
    return found[-1]


def run_blender_ext(args: list[str]) -> str:
    """Run blender_ext.py with args; returns its output, BuildError with the output on failure."""
    cmd = [sys.executable, str(blender_ext_tool()), *args]
    p = subprocess.run(cmd, capture_output=True, text=True)
    out = (p.stdout + p.stderr).strip()
    if p.returncode != 0:
        raise BuildError(f"blender_ext {args[0]} failed ({p.returncode}):\n{out}")
    return out


# --------------------------------------------------------------------------------------------------
# Models


def ensure_blazepose_models(model_dir: Path = BLAZEPOSE_DIR) -> list[Path]:
    """The two BlazePose .onnx files, converted from mediapipe's .tflite files when missing."""
    paths = [model_dir / f for f in BLAZEPOSE_FILES]
    if all(p.is_file() for p in paths):
        return paths
    log(f"BlazePose ONNX models missing in {model_dir}: running scripts/convert_blazepose.py")
    p = subprocess.run(
        [sys.executable, "-m", "scripts.convert_blazepose", "--out", str(model_dir)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if p.returncode != 0 or not all(q.is_file() for q in paths):
        raise BuildError(
            "Could not convert the BlazePose models (the build needs mediapipe==0.10.21, tflite and onnx "
            f"in this Python, or WATCH_BLAZEPOSE_TFLITE_DIR):\n{(p.stdout + p.stderr).strip()}"
        )
    return paths


# --------------------------------------------------------------------------------------------------
# Wheels


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def cached_wheel(folder: Path, name: str, version: str) -> Path | None:
    """A wheel of name==version already in folder, else None."""
    for whl in sorted(folder.glob("*.whl")):
        dist, whl_version = whl.name.split("-")[:2]
        if _norm(dist) == _norm(name) and whl_version == version:
            return whl
    return None


def download_wheel(platform: Platform, python: str, name: str, version: str, cache: Path) -> Path:
    """The binary wheel of name==version for platform and python (cached under cache/)."""
    folder = cache / platform.name / f"cp{python.replace('.', '')}"
    folder.mkdir(parents=True, exist_ok=True)
    if (whl := cached_wheel(folder, name, version)) is not None:
        return whl
    cmd = [sys.executable, "-m", "pip", "download", "--only-binary=:all:", "--no-deps", "--implementation", "cp",
           "--python-version", python, "--dest", str(folder), "--quiet"]  # fmt: skip
    for tag in platform.pip_platforms:
        cmd += ["--platform", tag]
    cmd.append(f"{name}=={version}")
    log(f"downloading {name}=={version} for {platform.name} / Python {python}")
    p = subprocess.run(cmd, capture_output=True, text=True)
    whl = cached_wheel(folder, name, version)
    if p.returncode != 0 or whl is None:
        raise BuildError(
            f"pip found no wheel of {name}=={version} for {platform.name} (tags {', '.join(platform.pip_platforms)}), "
            f"Python {python}. Check the network / package index, or pin a release that has one.\n"
            f"{(p.stdout + p.stderr).strip()[-2000:]}"
        )
    return whl


def platform_wheels(
    platform: Platform, cache: Path, pythons: tuple[str, ...] = PYTHON_VERSIONS
) -> list[Path]:
    """Every run-time wheel of the platform, one per Python unless it is the same file (abi3)."""
    out: list[Path] = []
    for name, version in platform.pins().items():
        for py in pythons:
            whl = download_wheel(platform, py, name, version, cache)
            out.append(whl)
            if serves_later_pythons(whl.name):
                break
    return out


def serves_later_pythons(wheel_name: str) -> bool:
    """True for a stable-ABI (abi3) or pure-Python wheel: one file for every later Python."""
    python_tag, abi_tag = wheel_name[: -len(".whl")].split("-")[-3:-1]
    return abi_tag in ("abi3", "none") and python_tag.startswith(("cp3", "py3"))


# --------------------------------------------------------------------------------------------------
# Staging and the manifest


def _ignore(directory: str, names: list[str]) -> set[str]:
    return {n for n in names if n in _IGNORE_NAMES or n.endswith(_IGNORE_SUFFIXES)}


def stage_sources(stage: Path) -> None:
    """Copy the add-on's run-time files into stage/ (which is emptied first)."""
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    for name in ROOT_FILES:
        shutil.copy2(PACKAGE / name, stage / name)
    for pkg in SHIPPED_PACKAGES:
        shutil.copytree(PACKAGE / pkg, stage / pkg, ignore=_ignore)
    for extra in ("LICENSE", "LICENSE.txt", "LICENSE.md"):
        if (ROOT / extra).is_file():
            shutil.copy2(ROOT / extra, stage / extra)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # TOML basic strings use the same escapes for what a manifest holds
    if isinstance(v, list):
        if len(v) <= 3 and all(isinstance(i, str) and len(i) < 40 for i in v):
            return "[" + ", ".join(_toml_value(i) for i in v) + "]"
        return "[\n" + "".join(f"  {_toml_value(i)},\n" for i in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to the manifest")


def toml_dumps(data: dict) -> str:
    """TOML text of a manifest dict: keys, then one [table] per dict value (one level deep)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def platform_manifest(source: dict, platform: Platform, wheels: list[str]) -> dict:
    """The source manifest with the platform, its wheels and a staging-sized exclude list."""
    data = {k: v for k, v in source.items() if not isinstance(v, dict)}
    data["platforms"] = [platform.name]
    data["wheels"] = [f"./wheels/{w}" for w in wheels]
    for k, v in source.items():
        if isinstance(v, dict):
            data[k] = dict(v)
    data["build"] = {"paths_exclude_pattern": ["__pycache__/", "*.pyc", "*.tmp", ".*"]}
    return data


def read_manifest(path: Path = PACKAGE / "blender_manifest.toml") -> dict:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


# --------------------------------------------------------------------------------------------------
# One platform


def zip_name(manifest: dict, platform: str) -> str:
    return f"{manifest['id']}-{manifest['version']}-{platform}.zip"


def build_platform(
    platform: Platform,
    out_dir: Path,
    wheel_cache: Path = DEFAULT_WHEEL_CACHE,
    staging_root: Path = DEFAULT_STAGING,
    pythons: tuple[str, ...] = PYTHON_VERSIONS,
    keep_staging: bool = False,
) -> Path:
    """Stage, validate and build one platform's zip; returns its path."""
    source = read_manifest()
    stage = staging_root / platform.name
    stage_sources(stage)
    wheels = platform_wheels(platform, wheel_cache, pythons)
    (stage / "wheels").mkdir()
    for whl in wheels:
        shutil.copy2(whl, stage / "wheels" / whl.name)
    manifest = platform_manifest(source, platform, [w.name for w in wheels])
    (stage / "blender_manifest.toml").write_text(toml_dumps(manifest))
    run_blender_ext(["validate", str(stage)])
    out_dir.mkdir(parents=True, exist_ok=True)
    zip_path = out_dir / zip_name(manifest, platform.name)
    zip_path.unlink(missing_ok=True)
    run_blender_ext(["build", "--source-dir", str(stage), "--output-filepath", str(zip_path)])
    run_blender_ext(["validate", str(zip_path)])
    if not keep_staging:
        shutil.rmtree(stage)
    return zip_path


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--platform", default="linux-x64", choices=[*PLATFORMS, "all"])
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="folder for the zips (default dist/)")
    ap.add_argument("--wheel-cache", default=str(DEFAULT_WHEEL_CACHE), help="downloaded wheels (reused)")
    ap.add_argument("--staging", default=str(DEFAULT_STAGING), help="staging folder (emptied per platform)")
    ap.add_argument("--python", default=",".join(PYTHON_VERSIONS), help="Python versions to ship wheels for")
    ap.add_argument("--keep-staging", action="store_true", help="keep build/extension/<platform>/")
    ap.add_argument(
        "--require-model",
        action="store_true",
        help="fail when watch_blender/core/assets/watch_small.onnx is missing",
    )
    args = ap.parse_args(argv)
    names = list(PLATFORMS) if args.platform == "all" else [args.platform]
    pythons = tuple(p.strip() for p in args.python.split(",") if p.strip())
    try:
        ensure_blazepose_models()
        if not WATCH_MODEL.is_file():
            msg = f"{WATCH_MODEL.relative_to(ROOT)} is missing: the package will not run the video import"
            if args.require_model:
                raise BuildError(msg + " (export it with `python -m training.export CKPT OUT.onnx`).")
            log("WARNING: " + msg)
        built = []
        for name in names:
            zip_path = build_platform(
                PLATFORMS[name],
                Path(args.out),
                Path(args.wheel_cache),
                Path(args.staging),
                pythons,
                args.keep_staging,
            )
            built.append(zip_path)
            log(f"built {zip_path} ({_mb(zip_path.stat().st_size)})")
    except BuildError as exc:
        print(f"build_extension: {exc}", file=sys.stderr)
        return 1
    for zip_path in built:
        print(f"{zip_path.name}\t{_mb(zip_path.stat().st_size)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
