"""What a user installs: the version in one place, the typing marker, the licence, the
optional plotting extra, the `slow` marker's selection, and the docs' list of public names."""

from __future__ import annotations

import importlib
import inspect
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import dockhomotopy as dh
from dockhomotopy import cli

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_version_is_written_once():
    project = PYPROJECT["project"]
    assert "version" not in project and "version" in project["dynamic"]
    attr = PYPROJECT["tool"]["setuptools"]["dynamic"]["version"]["attr"]
    module, name = attr.rsplit(".", 1)
    assert getattr(importlib.import_module(module), name) == dh.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+([ab]|rc)?\d*(\.dev\d+)?", dh.__version__)
    # No other file of the package spells the version out.
    spelled = [
        p.relative_to(ROOT)
        for p in (ROOT / "dockhomotopy").rglob("*.py")
        if p.name != "_version.py" and f'"{dh.__version__}"' in p.read_text(encoding="utf-8")
    ]
    assert not spelled, spelled


def test_typing_marker_and_licence_ship():
    assert (ROOT / "dockhomotopy" / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["dockhomotopy"]
    assert PYPROJECT["project"]["license"] == "MIT"
    licence = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert licence.startswith("MIT License") and "the dockhomotopy developers" in licence


def test_core_imports_without_matplotlib():
    # A fresh interpreter in which `import matplotlib` fails, as where the extra is missing.
    code = textwrap.dedent(
        """
        import sys
        sys.modules["matplotlib"] = None
        import dockhomotopy, dockhomotopy.cli
        try:
            import dockhomotopy.plot
        except ImportError as e:
            print(e)
        """
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert "pip install 'dockhomotopy[plot]'" in run.stdout


@pytest.fixture
def without_matplotlib(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "dockhomotopy.plot", raising=False)
    monkeypatch.delitem(vars(dh), "plot", raising=False)  # dh.plot is imported lazily


@pytest.mark.parametrize(
    "argv",
    [
        ["solve", "--example", "1", "--anchors", "4", "--plot", "{tmp}/arm.png"],
        [
            "sweep",
            "--beta",
            "0:10:10",
            "--anchors",
            "4",
            "--out",
            "{tmp}/s.csv",
            "--plot",
            "{tmp}/s.png",
        ],
        ["reproduce", "--out", "{tmp}/results"],
    ],
    ids=["solve", "sweep", "reproduce"],
)
def test_commands_that_plot_say_what_is_missing(argv, without_matplotlib, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'dockhomotopy[plot]'" in err, err
    assert not any(tmp_path.iterdir())  # refused before any work


def _load_docs_hook():
    spec = importlib.util.spec_from_file_location("_docs_hooks", ROOT / "docs" / "_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    return hooks


def test_docs_list_every_public_name():
    hooks = _load_docs_hook()
    listed = [name for name, _ in hooks.public_names(ROOT / "dockhomotopy" / "__init__.py")]
    public = {n for n, v in vars(dh).items() if not n.startswith("_") and not inspect.ismodule(v)}
    assert len(listed) == len(set(listed))
    assert set(listed) == public
    # Every group has a page with its marker.
    pages = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "docs").rglob("*.md"))
    for group in set(hooks.GROUPS.values()) | {hooks.CATCH_ALL}:
        assert f"<!-- public-api: {group} -->" in pages, group


# Plugins that the inner runs need not load (hypothesis' re-imports itself every run: 1.5 s).
_QUIET = ("-p", "no:hypothesispytest", "-p", "no:benchmark", "-p", "no:cacheprovider")
_SELECTION = """
import pytest

def test_fast():
    pass

@pytest.mark.slow
def test_slow():
    pass
"""


@pytest.mark.parametrize(
    "args, ran",
    [([], {"test_fast"}), (["--all"], {"test_fast", "test_slow"}), (["-m", "slow"], {"test_slow"})],
)
def test_slow_tests_run_with_all(pytester, args, ran):
    pytester.makeconftest((ROOT / "tests" / "conftest.py").read_text(encoding="utf-8"))
    pytester.makepyfile(test_selection=_SELECTION)
    result = pytester.runpytest(*_QUIET, "--strict-markers", "-v", *args)
    passed = set(re.findall(r"::(test_\w+) PASSED", result.stdout.str()))
    assert passed == ran, result.stdout.str()


def test_a_slow_test_named_by_its_node_id_runs(pytester):
    pytester.makeconftest((ROOT / "tests" / "conftest.py").read_text(encoding="utf-8"))
    pytester.makepyfile(test_selection=_SELECTION)
    result = pytester.runpytest(*_QUIET, "--strict-markers", "-v", "test_selection.py::test_slow")
    assert re.findall(r"::(test_\w+) PASSED", result.stdout.str()) == ["test_slow"]


def test_the_command_line_and_the_plots_use_only_the_public_api():
    # Layers stay apart: `cli.py` and `plot.py` are consumers of `dockhomotopy`'s public
    # names, never of its private modules.
    import ast

    package = Path(__file__).resolve().parents[1] / "dockhomotopy"
    for name in ("cli.py", "plot.py"):
        tree = ast.parse((package / name).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module != "__future__":
                parts = (node.module or "").split(".") + [a.name for a in node.names]
                private = any(p.startswith("_") for p in parts)
                assert not private, f"{name}:{node.lineno} imports a private name"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    assert "._" not in alias.name, f"{name}:{node.lineno} imports {alias.name}"
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                if node.value.id == "dh" and node.attr.startswith("_"):
                    assert node.attr.startswith("__"), f"{name}:{node.lineno} uses dh.{node.attr}"


def test_reproduce_names_its_files():
    import dockhomotopy as dh

    names = dh.ReproduceReport.filenames()
    assert names[:2] == ["results.json", "results.md"] and len(names) == 7
    assert dh.ReproduceReport.ZERO_CURVE_FILENAME in names
    animated = dh.ReproduceReport.filenames(animate=True)
    assert animated[:7] == names and len(animated) == 11
    assert all(n.startswith("docking_") and n.endswith(".gif") for n in animated[7:])
