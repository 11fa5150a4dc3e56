#!/usr/bin/env python3
"""Build the ArmNet Blender extension zip(s) into dist/ and validate them with Blender's own validator.

Run it with the Python of a bpy virtualenv (Blender's builder ships inside the bpy package)::

    .venv-bpy45/bin/python tools/build_extension.py                  # every platform, one zip each
    .venv-bpy45/bin/python tools/build_extension.py --platform linux-x64
    .venv-bpy45/bin/python tools/build_extension.py --validate-only dist/armnet-0.1.0-linux_x64.zip
    .venv-bpy45/bin/python tools/build_extension.py --update-wheels  # re-resolve and rewrite the manifest list

Steps: (1) the armnet wheel is built from this repository (``pip wheel --no-deps``); (2) every other wheel the
manifest lists is downloaded exactly (``pip download --only-binary=:all: --no-deps --platform ... --python-version
...``) into ``build/extension/wheels`` (a cache, not committed); (3) ``blender_addon/`` plus the manifest and the
wheels are staged in ``build/extension/stage``; (4) ``blender_ext.py build --split-platforms`` writes
``dist/armnet-<version>-<platform>.zip``; (5) ``blender_ext.py validate`` checks each zip. Any failure exits
non-zero with the builder's message.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
ADDON_DIR = ROOT / "blender_addon"
BUILD = ROOT / "build" / "extension"
WHEEL_CACHE = BUILD / "wheels"
STAGE = BUILD / "stage"
DIST = ROOT / "dist"

#: Blender platform name -> wheel platform tags accepted for it (the manifest's wheels carry the exact tag).
PLATFORMS = {
    "linux-x64": ("manylinux", "x86_64"),
    "windows-x64": ("win_amd64", ""),
    "macos-arm64": ("macosx", "arm64"),
}
#: The wheel tags used when --update-wheels resolves new versions.
PIP_PLATFORM = {"linux-x64": "manylinux_2_28_x86_64", "windows-x64": "win_amd64", "macos-arm64": "macosx_14_0_arm64"}
PYTHONS = ("3.11", "3.13")
#: The runtime dependencies bundled (numpy comes with Blender; the armnet wheel is built here).
REQUIREMENTS = ("pyserial", "onnxruntime")
NOT_BUNDLED = {"numpy", "armnet"}


class BuildError(RuntimeError):
    pass


def blender_ext_script() -> Path:
    """Blender's extension command-line tool inside the installed bpy package."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("bpy is not installed in this Python: run with .venv-bpy45/bin/python (make bpy-envs)")
    base = Path(list(spec.submodule_search_locations)[0])
    hits = sorted(glob.glob(str(base / "*" / "scripts" / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py")))
    if not hits:
        raise BuildError(f"blender_ext.py not found under {base}")
    return Path(hits[-1])


def parse_wheel_name(filename: str) -> dict:
    stem = filename[:-4]
    parts = stem.split("-")
    if not filename.endswith(".whl") or len(parts) not in (5, 6):
        raise BuildError(f"not a wheel file name: {filename}")
    return {"name": parts[0], "version": parts[1], "python": parts[-3], "abi": parts[-2], "platform": parts[-1]}


def wheel_platforms(platform_tag: str) -> list[str]:
    """The Blender platforms a wheel platform tag serves (all of them for ``any``)."""
    if platform_tag == "any":
        return list(PLATFORMS)
    out = []
    for name, (prefix, arch) in PLATFORMS.items():
        for tag in platform_tag.split("."):
            if tag.startswith(prefix) and (not arch or tag.endswith(arch) or tag.endswith("universal2")):
                out.append(name)
                break
    return out


def manifest_wheels(manifest: dict) -> list[str]:
    wheels = manifest.get("wheels") or []
    return [w.split("/")[-1] for w in wheels]


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise BuildError(f"command failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stdout}\n{proc.stderr}")
    return proc


def build_armnet_wheel(expected: str | None) -> Path:
    out = BUILD / "armnet-wheel"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    shutil.rmtree(ROOT / "build" / "lib", ignore_errors=True)  # setuptools' staging: stale modules would ship
    run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(ROOT)])
    built = sorted(out.glob("armnet-*.whl"))
    if len(built) != 1:
        raise BuildError(f"expected one armnet wheel, found {built}")
    if expected is not None and built[0].name != expected:
        raise BuildError(f"armnet wheel is {built[0].name} but the manifest lists {expected}: "
                         "run tools/build_extension.py --update-wheels")
    return built[0]


def download_wheel(filename: str) -> Path:
    """Download exactly ``filename`` from the package index into the cache (no-op when cached)."""
    target = WHEEL_CACHE / filename
    if target.exists():
        return target
    w = parse_wheel_name(filename)
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--only-binary=:all:", "--no-deps",
           "-d", str(WHEEL_CACHE), f"{w['name']}=={w['version']}"]
    if w["platform"] == "any":
        # Only the pure wheel: with a platform no binary wheel carries, pip picks from the ``any`` wheels alone.
        cmd += ["--platform", "any", "--python-version", "3.11"]
    else:
        py = w["python"]
        m = re.fullmatch(r"cp(\d)(\d+)", py)
        if not m:
            raise BuildError(f"cannot map python tag {py} of {filename}")
        cmd += ["--implementation", "cp", "--python-version", f"{m.group(1)}.{m.group(2)}", "--abi", w["abi"]]
        for tag in w["platform"].split("."):
            cmd += ["--platform", tag]
    run(cmd)
    if not target.exists():
        got = sorted(p.name for p in WHEEL_CACHE.glob(f"{w['name']}-{w['version']}-*.whl"))
        raise BuildError(f"pip did not fetch {filename} (found {got}); run --update-wheels")
    return target


def update_wheels() -> list[str]:
    """Resolve the current dependency wheels for every platform and Python and rewrite the manifest list."""
    tmp = BUILD / "resolve"
    shutil.rmtree(tmp, ignore_errors=True)
    names: set[str] = set()
    for plat, tag in PIP_PLATFORM.items():
        for py in PYTHONS:
            d = tmp / f"{plat}-{py}"
            run([sys.executable, "-m", "pip", "download", "-q", "--only-binary=:all:", "--platform", tag,
                 "--python-version", py, "--implementation", "cp", "-d", str(d), *REQUIREMENTS])
            for p in d.glob("*.whl"):
                if parse_wheel_name(p.name)["name"].lower() not in NOT_BUNDLED:
                    names.add(p.name)
    # A pure wheel of a package makes its platform wheels redundant (Blender would install both).
    pure = {parse_wheel_name(n)["name"] for n in names if parse_wheel_name(n)["platform"] == "any"}
    names = {n for n in names if parse_wheel_name(n)["platform"] == "any" or parse_wheel_name(n)["name"] not in pure}
    armnet = build_armnet_wheel(None).name
    ordered = [armnet] + sorted(names, key=lambda n: (parse_wheel_name(n)["platform"] != "any", n))
    text = MANIFEST.read_text()
    block = "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in ordered) + "]"
    text, count = re.subn(r"^wheels = \[.*?^\]", block, text, flags=re.S | re.M)
    if count != 1:
        raise BuildError("could not find the wheels list in blender_manifest.toml")
    MANIFEST.write_text(text)
    return ordered


def staged_manifest_text(text: str, platforms: list[str], wheels: list[str]) -> str:
    block = "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in wheels) + "]"
    text, n1 = re.subn(r"^wheels = \[.*?^\]", block, text, flags=re.S | re.M)
    plats = "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]"
    text, n2 = re.subn(r"^platforms = \[.*?\]", plats, text, flags=re.S | re.M)
    if n1 != 1 or n2 != 1:
        raise BuildError("could not rewrite wheels/platforms of the staged manifest")
    return text


def validate(zip_or_dir: Path, script: Path) -> str:
    proc = run([sys.executable, str(script), "validate", str(zip_or_dir)])
    return (proc.stdout + proc.stderr).strip()


def build(platforms: list[str] | None = None, verbose: bool = True) -> list[Path]:
    script = blender_ext_script()
    text = MANIFEST.read_text()
    manifest = tomllib.loads(text)
    all_platforms = list(manifest.get("platforms") or PLATFORMS)
    platforms = platforms or all_platforms
    for p in platforms:
        if p not in all_platforms:
            raise BuildError(f"unknown platform {p}; the manifest lists {all_platforms}")
    wheels = manifest_wheels(manifest)
    armnet_listed = [w for w in wheels if w.startswith("armnet-")]
    if len(armnet_listed) != 1:
        raise BuildError("the manifest must list exactly one armnet wheel")
    selected = [w for w in wheels if set(wheel_platforms(parse_wheel_name(w)["platform"])) & set(platforms)]
    WHEEL_CACHE.mkdir(parents=True, exist_ok=True)
    if verbose:
        print(f"building armnet wheel; fetching {len(selected) - 1} dependency wheels", flush=True)
    armnet_whl = build_armnet_wheel(armnet_listed[0])
    sources = {armnet_whl.name: armnet_whl}
    for w in selected:
        if w != armnet_whl.name:
            sources[w] = download_wheel(w)

    shutil.rmtree(STAGE, ignore_errors=True)
    shutil.copytree(ADDON_DIR, STAGE, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (STAGE / "wheels").mkdir()
    for name, src in sources.items():
        shutil.copy2(src, STAGE / "wheels" / name)
    (STAGE / "blender_manifest.toml").write_text(staged_manifest_text(text, platforms, selected))

    DIST.mkdir(exist_ok=True)
    version = manifest["version"]
    for old in DIST.glob(f"{manifest['id']}-{version}*.zip"):
        if any(old.name.endswith(f"-{p.replace('-', '_')}.zip") for p in platforms) or len(platforms) > 1:
            old.unlink()
    run([sys.executable, str(script), "build", "--source-dir", str(STAGE), "--output-dir", str(DIST),
         "--split-platforms"])
    zips = [DIST / f"{manifest['id']}-{version}-{p.replace('-', '_')}.zip" for p in platforms]
    for z in zips:
        if not z.exists():
            raise BuildError(f"the builder did not write {z.name}: found {sorted(x.name for x in DIST.iterdir())}")
        msg = validate(z, script)
        if verbose:
            print(f"{z.relative_to(ROOT)}: {z.stat().st_size / 1e6:.1f} MB; validate: {msg or 'ok'}", flush=True)
    return zips


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--platform", action="append", choices=list(PLATFORMS),
                    help="build only this platform (repeatable); default: every platform in the manifest")
    ap.add_argument("--validate-only", nargs="+", metavar="ZIP", help="only run Blender's validator on these")
    ap.add_argument("--update-wheels", action="store_true", help="re-resolve dependency wheels, rewrite manifest")
    args = ap.parse_args(argv)
    try:
        if args.validate_only:
            script = blender_ext_script()
            for z in args.validate_only:
                print(f"{z}: {validate(Path(z), script) or 'ok'}")
            return 0
        if args.update_wheels:
            for n in update_wheels():
                print(n)
            return 0
        build(args.platform)
    except BuildError as exc:
        print(f"build_extension: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
