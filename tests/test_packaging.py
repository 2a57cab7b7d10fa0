"""What `pip install .` (a wheel, not the editable install the Makefile makes) ships.

setup.cfg lists the packages by hand, because the repository's top-level ``envs/`` folder is
installed as ``jose_gym.envs``. These tests ask setuptools itself (the ``build_py`` step that
fills the wheel, configured from setup.cfg and pyproject.toml) which files it would ship, and
compare that with what is on disk under ``jose_gym/`` and ``envs/``: every package folder,
every module and every non-Python file must land in the wheel, at its import path. Nothing is
built or installed here; ``make wheel-check`` (.ci/wheel_check.sh) does that.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path, PurePosixPath

import pytest
from setuptools.dist import Distribution

ROOT = Path(__file__).resolve().parents[1]
# Source folder -> import package it is installed as (setup.cfg's package_dir).
SOURCE_ROOTS = {"jose_gym": "jose_gym", "envs": "jose_gym.envs"}


@dataclasses.dataclass(frozen=True)
class Shipped:
    packages: tuple[str, ...]
    package_dirs: dict[str, str]  # import package -> source folder (posix, relative to ROOT)
    package_data: dict[str, list[str]]
    files: dict[str, str]  # source file -> path inside the wheel (both posix, relative)


@pytest.fixture(scope="module")
def shipped() -> Shipped:
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)  # setuptools resolves package_dir and package_data against the cwd
        dist = Distribution(attrs={"script_name": "setup.py"})
        dist.parse_config_files(["setup.cfg", "pyproject.toml"])
        build_py = dist.get_command_obj("build_py")
        build_py.ensure_finalized()
        build_lib = Path(build_py.build_lib)
        files = {
            Path(source).as_posix(): Path(output).relative_to(build_lib).as_posix()
            for output, source in build_py.get_output_mapping().items()
        }
        packages = tuple(dist.packages or ())
        package_dirs = {
            package: Path(build_py.get_package_dir(package)).as_posix() for package in packages
        }
        return Shipped(packages, package_dirs, dict(dist.package_data or {}), files)


def _source_files(suffix_py: bool) -> list[PurePosixPath]:
    """Files under jose_gym/ and envs/ (relative to ROOT): .py ones, or all the others.

    Byte code, __pycache__ folders and dot files (editor and atomic-write temporaries) are
    left out.
    """
    found = []
    for folder in SOURCE_ROOTS:
        for path in sorted((ROOT / folder).rglob("*")):
            rel = PurePosixPath(path.relative_to(ROOT).as_posix())
            if not path.is_file() or "__pycache__" in rel.parts or rel.name.startswith("."):
                continue
            if rel.suffix in {".pyc", ".pyo"}:
                continue
            if (rel.suffix == ".py") == suffix_py:
                found.append(rel)
    return found


def _installed_path(source: PurePosixPath) -> str:
    """Where a source file lands in the wheel: envs/x -> jose_gym/envs/x."""
    top, *rest = source.parts
    return PurePosixPath(*SOURCE_ROOTS[top].split("."), *rest).as_posix()


def test_the_package_list_comes_from_setup_cfg(shipped):
    assert "jose_gym" in shipped.packages
    assert shipped.package_dirs["jose_gym.envs"] == "envs"


def test_every_package_folder_ships(shipped):
    on_disk = set()
    for folder, package in SOURCE_ROOTS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT / folder).parts
            if "__pycache__" not in parts:
                on_disk.add(".".join((package, *parts)))
    missing = sorted(on_disk - set(shipped.packages))
    assert not missing, (
        f"folders with an __init__.py that `pip install .` would not ship: {missing}; "
        "add them to `packages =` in setup.cfg's [options]"
    )


def test_only_jose_gym_packages_ship(shipped):
    """No top-level ``envs``, ``tests`` or ``benchmarks``; each package is a real folder."""
    stray = [p for p in shipped.packages if p != "jose_gym" and not p.startswith("jose_gym.")]
    assert not stray, f"setup.cfg ships packages outside jose_gym: {stray}"
    for package, folder in shipped.package_dirs.items():
        assert (ROOT / folder / "__init__.py").is_file(), f"{package} -> {folder}/ has no __init__"
        expected = _installed_path(PurePosixPath(folder, "__init__.py"))
        assert expected == PurePosixPath(*package.split("."), "__init__.py").as_posix(), (
            f"{package} is built from {folder}/, which is not its place under jose_gym/ or envs/"
        )


def test_every_module_ships_at_its_import_path(shipped):
    """Also catches a folder of modules that lacks an __init__.py (it would not ship)."""
    wrong = {
        str(source): shipped.files.get(source.as_posix())
        for source in _source_files(suffix_py=True)
        if shipped.files.get(source.as_posix()) != _installed_path(source)
    }
    assert not wrong, f"modules missing from the wheel or in the wrong place: {wrong}"


def test_every_data_file_ships(shipped):
    """Each non-Python file under jose_gym/ or envs/ (assets, checkpoints, READMEs)."""
    data_files = _source_files(suffix_py=False)
    assert any(f.suffix == ".xml" for f in data_files)
    assert any(f.suffix == ".pt" for f in data_files)
    wrong = {
        str(source): shipped.files.get(source.as_posix())
        for source in data_files
        if shipped.files.get(source.as_posix()) != _installed_path(source)
    }
    assert not wrong, (
        f"files that `pip install .` would not ship: {sorted(wrong)}; add a pattern for each to "
        "[options.package_data] in setup.cfg (or move the file out of the package)"
    )


def test_every_package_data_pattern_matches_a_file(shipped):
    """A pattern that matches nothing (a renamed folder, a typo) ships nothing, silently."""
    for package, patterns in shipped.package_data.items():
        assert package in shipped.package_dirs, f"package_data for unshipped {package}"
        folder = ROOT / shipped.package_dirs[package]
        for pattern in patterns:  # setuptools globs each pattern in the package's folder
            hits = [path for path in folder.glob(pattern) if path.is_file()]
            assert hits, f"setup.cfg package_data {package}: {pattern!r} matches no file"
