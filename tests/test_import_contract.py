"""The import contract (pyproject.toml ``[tool.importlinter]``, docs/CONVENTIONS.md "Packages") holds, and
breaking it fails.

Why import-linter and not an AST walk of our own: the contract is declared once, next to the packages'
list, in a well-kept tool's terms (layers, forbidden imports), and the tool follows every import
(function-level and ``TYPE_CHECKING`` ones included) through the whole graph, indirect chains too.

The check runs ``lint-imports`` in a child process (``importlinter.cli.lint_imports``, the function the
console script calls) so that it reads the repository's own files, not whatever this test session has
imported; a failure shows import-linter's report of the broken contract.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
CONFIG = PYPROJECT["tool"]["importlinter"]
PACKAGES = CONFIG["root_packages"]
CONTRACTS = {c["id"]: c["name"] for c in CONFIG["contracts"]}
RUN = ("import sys; from importlinter.cli import lint_imports; "
       "sys.exit(lint_imports(no_cache=True, no_logo=True))")


def lint_imports(cwd: Path) -> subprocess.CompletedProcess[str]:
    """import-linter on the packages under ``cwd`` with the contract in ``cwd/pyproject.toml``."""
    env = {**os.environ, "COLUMNS": "200"}  # the report wraps long lines at the terminal's width
    return subprocess.run([sys.executable, "-c", RUN], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120, check=False)


def says(report: str, text: str) -> bool:
    """Whether ``report`` contains ``text``, whatever the line wrapping of either."""
    return "".join(text.split()) in "".join(report.split())


def test_the_packages_keep_the_import_contract() -> None:
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    for name in CONTRACTS.values():
        assert says(result.stdout, f"{name} KEPT"), result.stdout


def test_the_contract_names_every_package() -> None:
    """A new top-level package must take its place in the layers (or it would be checked by nothing)."""
    installed = PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]
    assert sorted(p.removesuffix("*") for p in installed) == sorted(PACKAGES)


@pytest.fixture
def copy_of_the_packages(tmp_path: Path) -> Path:
    """The project's packages and pyproject.toml in a folder of their own, free to be broken."""
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.toml", "*.dbc", "*.md"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


# (file, the line added to it, the contract it breaks, the arrow the report must name)
VIOLATIONS = [
    ("dbc/names.py", "import host.app", "layers", "dbc.names -> host.app"),
    ("dbc/schema.py", "from host.errors import ConfigError", "layers", "dbc.schema -> host.errors"),
    ("umarm_errors/__init__.py", "import dbc.names", "layers", "umarm_errors -> dbc.names"),
    ("umarm_config/__init__.py", "import dbc.names", "layers", "umarm_config -> dbc.names"),
    ("umarm_config/__init__.py", "import host.config", "layers", "umarm_config -> host.config"),
    ("host/scheduler.py", "import bench.wire", "layers", "host.scheduler -> bench.wire"),
    ("plant/chambers.py", "import node_emulator.bank", "layers", "plant.chambers -> node_emulator.bank"),
    ("bench/wire.py", "import tools.bus_budget", "layers", "bench.wire -> tools.bus_budget"),
    ("tools/cli.py", "import benchmarks.wakeup", "layers", "tools.cli -> benchmarks.wakeup"),
    ("host/model/__init__.py", "import host.controller", "model-is-self-contained",
     "host.model -> host.controller"),
    ("node_emulator/valve.py", "import host.supervision", "node-emulator-takes-only-the-model-of-host",
     "node_emulator.valve -> host.supervision"),
    ("plant/mjcf.py", "import host.controller", "plant-takes-model-pose-format-geometry-of-host",
     "plant.mjcf -> host.controller"),
]


@pytest.mark.parametrize(("path", "line", "contract", "arrow"), VIOLATIONS,
                         ids=[v[3].replace(" ", "") for v in VIOLATIONS])
def test_a_forbidden_import_breaks_the_contract(copy_of_the_packages: Path, path: str, line: str,
                                                contract: str, arrow: str) -> None:
    module = copy_of_the_packages / path
    module.write_text(module.read_text(encoding="utf-8") + f"\n{line}  # noqa\n", encoding="utf-8")
    result = lint_imports(copy_of_the_packages)
    assert result.returncode == 1, result.stdout + result.stderr
    assert says(result.stdout, f"{CONTRACTS[contract]} BROKEN"), result.stdout
    assert says(result.stdout, arrow), result.stdout


HOST_WITHOUT_THE_BENCH = """
import importlib, pkgutil, sys
for name in ("mujoco", "rerun", "matplotlib"):
    sys.modules[name] = None  # import fails, as where they are not installed
import dbc, host, umarm_errors
for package in (dbc, host, umarm_errors):
    for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        importlib.import_module(info.name)
from tools.cli import main
sys.argv = ["umarm", "host", "--help"]
main()
"""


def test_the_host_imports_without_mujoco_rerun_or_matplotlib() -> None:
    """Every module of host/ and dbc/ and ``umarm host --help`` work without the plant's and the plots'
    libraries (docs/deploy.md: rerun is still needed for the ``.rrd`` recording, ``[logging] rrd``)."""
    result = subprocess.run([sys.executable, "-c", HOST_WITHOUT_THE_BENCH], cwd=ROOT, capture_output=True,
                            text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "usage: umarm host" in result.stdout
