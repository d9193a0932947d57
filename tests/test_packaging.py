"""Normal and editable installs put hw_models/, compilers/ and reports/ under snnmap."""

import importlib.util
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAPPED = ("snnmap.compilers", "snnmap.hw_models", "snnmap.reports")


def _pip(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    result = _pip("wheel", "--no-deps", "--no-build-isolation", "-w", str(out), str(ROOT), cwd=out)
    if result.returncode != 0:
        pytest.fail(result.stderr[-2000:])
    return next(out.glob("snnmap-*.whl"))


def test_wheel_has_only_the_snnmap_namespace(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"snnmap"}
    for package in MAPPED:
        assert f"{package.replace('.', '/')}/__init__.py" in names
    folders = {"snnmap": "snnmap", "hw_models": "snnmap/hw_models", "compilers": "snnmap/compilers", "reports": "snnmap/reports"}
    for folder, installed in folders.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            path = f"{installed}/{init.relative_to(ROOT / folder).as_posix()}"
            assert path in names, f"{path} is missing from the wheel: list its package in pyproject.toml"


def test_normal_install_imports_the_mapped_packages(wheel, tmp_path):
    target = tmp_path / "site"
    result = _pip("install", "--no-deps", "--target", str(target), str(wheel), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    code = "import importlib.util, " + ", ".join(MAPPED) + "; import snnmap; print(snnmap.__file__); " \
           "print(all(importlib.util.find_spec(n) is None for n in ('compilers', 'hw_models', 'reports')))"
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    location, no_generic_names = out.stdout.split()
    assert location.startswith(str(target)) and no_generic_names == "True"


def test_the_running_install_maps_the_folders():
    """Under an editable install (as the README sets up) the modules resolve to the repo folders."""
    code = "import snnmap.compilers, snnmap.hw_models, snnmap.reports as r, importlib.util as u; " \
           "print(r.__file__); print(u.find_spec('compilers') is None)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path("/"), timeout=120)
    assert out.returncode == 0, out.stderr
    location, no_generic_name = out.stdout.split()
    assert no_generic_name == "True"
    spec = importlib.util.find_spec("snnmap")
    if Path(spec.origin).is_relative_to(ROOT):
        assert Path(location) == ROOT / "reports" / "__init__.py"


def test_wheel_declares_the_apache_license(wheel):
    """PEP 639: the SPDX expression in the metadata and the full license text in the dist-info."""
    archive = zipfile.ZipFile(wheel)
    metadata = archive.read(next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: Apache-2.0" in metadata.splitlines()
    assert "License-File: LICENSE" in metadata.splitlines()
    text = archive.read(next(n for n in archive.namelist() if n.endswith(".dist-info/licenses/LICENSE"))).decode()
    assert text == (ROOT / "LICENSE").read_text() and "Apache License" in text and "Version 2.0, January 2004" in text
