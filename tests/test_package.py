"""The wheel carries every data file the package reads (models, grasp points, objects)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "graspd_jax"
DATA_FOLDERS = ("models", "data")
"""Folders of the package whose every file is package data."""


def _data_files() -> set[str]:
    """Every non-Python file under the package's data folders, as wheel names."""
    names = set()
    for folder in DATA_FOLDERS:
        for p in (PACKAGE / folder).rglob("*"):
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc":
                names.add(p.relative_to(REPO).as_posix())
    return names


def test_wheel_contains_package_data(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(PACKAGE, src / "graspd_jax",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--no-index", ".", "-w", str(tmp_path / "dist")],
        cwd=src, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("graspd_jax-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = _data_files()
    for required in ("graspd_jax/models/shadow_hand/shadow_hand.xml",
                     "graspd_jax/models/shadow_hand/grasp_points.json",
                     "graspd_jax/models/shadow_hand/README.md",
                     "graspd_jax/models/shadow_hand/LICENSE",
                     "graspd_jax/data/objects/mug.obj",
                     "graspd_jax/py.typed"):
        assert required in names, required
    from graspd_jax import assets

    bundled = {f"graspd_jax/data/objects/{n}.obj" for n in assets.BUNDLED}
    assert bundled <= names
    assert expected - names == set()  # every data file of the checkout (meshes included)
    python = {p.relative_to(REPO).as_posix() for p in PACKAGE.rglob("*.py")
              if "__pycache__" not in p.parts}
    assert python - names == set()
    entry_points = zipfile.ZipFile(wheel).read(
        next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "graspd-sweep = graspd_jax.sweep:main" in entry_points
