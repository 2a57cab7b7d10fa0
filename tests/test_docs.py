"""The documentation's sources stay complete: every module has an API page, every notebook a line.

The build itself (``make docs``: Sphinx, warnings as errors) runs in CI after the tests; these
checks need no Sphinx and catch what a build would not: a new module or notebook left out.
"""

from __future__ import annotations

import doctest
import importlib
import importlib.util
import pkgutil
import re
from pathlib import Path

import pytest

import jose_gym

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def markdown_docstrings():
    """The docs' docstring extension (docs/_ext/markdown_docstrings.py), imported by path."""
    path = DOCS / "_ext" / "markdown_docstrings.py"
    spec = importlib.util.spec_from_file_location("markdown_docstrings", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def public_modules() -> list[str]:
    """Every importable module of jose_gym whose dotted name has no private part.

    ``jose_gym.envs`` is walked on its own: in the editable install it lives in the top-level
    ``envs/`` folder, outside ``jose_gym.__path__``.
    """
    names = {"jose_gym", "jose_gym.envs"}
    for package in (jose_gym, jose_gym.envs):
        for info in pkgutil.walk_packages(package.__path__, f"{package.__name__}."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                names.add(info.name)
    return sorted(names)


def test_every_public_module_has_an_automodule_on_an_api_page():
    directives = "".join(page.read_text() for page in (DOCS / "api").glob("*.rst"))
    documented = set(re.findall(r"^\.\. automodule:: (\S+)$", directives, flags=re.MULTILINE))
    missing = [name for name in public_modules() if name not in documented]
    assert not missing, f"no docs/api page documents {missing}: add them to one (.. automodule::)"
    pages = {page.stem for page in (DOCS / "api").glob("*.rst")} - {"index"}
    listed = set(re.findall(r"^   (\w+)$", (DOCS / "api" / "index.rst").read_text(), re.M))
    assert pages <= listed, f"docs/api/index.rst lists no {sorted(pages - listed)}"


def public_names(module) -> list[str]:
    """``__all__``, or else the public names a module defines itself (what autodoc shows)."""
    if hasattr(module, "__all__"):
        return [name for name in module.__all__ if not name.startswith("__")]
    return [
        name
        for name, value in vars(module).items()
        if not name.startswith("_") and getattr(value, "__module__", None) == module.__name__
    ]


def automodule_members() -> dict[str, set[str]]:
    """Module name -> the names its ``.. automodule::`` directives in docs/api document."""
    documented: dict[str, set[str]] = {}
    for page in (DOCS / "api").glob("*.rst"):
        blocks = re.findall(r"^\.\. automodule:: (\S+)\n((?:   :.*\n)*)", page.read_text(), re.M)
        for name, options in blocks:
            module = importlib.import_module(name)
            option = dict(re.findall(r"^   :([\w-]+):(.*)$", options, re.M))
            if "no-members" in option:
                names = set()
            elif option.get("members", "").strip():
                names = {n.strip() for n in option["members"].split(",")}
            else:
                names = set(public_names(module))
            names -= {n.strip() for n in option.get("exclude-members", "").split(",")}
            documented.setdefault(name, set()).update(names)
    return documented


def test_every_public_name_is_documented_where_users_import_it_or_where_it_is_defined():
    documented = automodule_members()
    objects = {
        id(getattr(importlib.import_module(module), name))
        for module, names in documented.items()
        for name in names
    }
    missing = [
        f"{module}.{name}"
        for module in public_modules()
        for name in public_names(importlib.import_module(module))
        if not isinstance(getattr(importlib.import_module(module), name), type(jose_gym))
        and id(getattr(importlib.import_module(module), name)) not in objects
    ]
    assert not missing, f"no docs/api page documents {missing}: add them (:members: ...)"


def test_the_tutorials_index_has_one_line_per_notebook():
    index = (ROOT / "tutorials" / "README.md").read_text().splitlines()
    for notebook in sorted((ROOT / "tutorials").glob("*.ipynb")):
        lines = [line for line in index if line.startswith(f"| [`{notebook.name}`]")]
        assert len(lines) == 1, f"tutorials/README.md needs one table line for {notebook.name}"


def test_markdown_docstrings_examples():
    module = markdown_docstrings()
    assert doctest.testmod(module).failed == 0


@pytest.mark.parametrize(
    "lines",
    [
        ["Example::", "", "    | a | b |", "    |---|---|", "    ## not a heading"],
        ["Example:", "    >>> print('| a |\\n|---|')", "    | a |", "    |---|"],
        ["a | b", "no table | here"],
    ],
    ids=["literal-block", "doctest-output", "plain-text"],
)
def test_markdown_docstrings_leave_literal_and_doctest_blocks_alone(lines):
    assert markdown_docstrings().markdown_to_rst(lines) == lines


def test_an_indented_pipe_table_becomes_a_list_table_at_its_indentation():
    lines = [
        "Args:",
        "    x: A table:",
        "",
        "        | k | v |",
        "        |:-|-:|",
        "        | 1 |  |",
    ]
    assert markdown_docstrings().markdown_to_rst(lines) == [
        "Args:",
        "    x: A table:",
        "",
        "        .. list-table::",
        "           :header-rows: 1",
        "",
        "           * - k",
        "             - v",
        "           * - 1",
        "             -",
        "",
    ]
