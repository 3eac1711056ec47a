"""The architecture holds: import contracts, one-job modules, every package installed."""

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("bodyshape_app", "model_builder")
#: Past this a module usually has more than one job (issue 11's rule of thumb).
MAX_LINES = 500


def _modules():
    for pkg in PACKAGES:
        yield from sorted((ROOT / pkg).rglob("*.py"))


def test_import_contracts_hold():
    # The contracts live in pyproject.toml ([tool.importlinter]).
    lint = Path(sys.executable).with_name("lint-imports")
    if not lint.exists():
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    res = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "0 broken" in res.stdout


@pytest.mark.parametrize("path", list(_modules()), ids=lambda p: str(p.relative_to(ROOT)))
def test_each_module_says_its_one_job_and_stays_short(path):
    text = path.read_text(encoding="utf-8")
    doc = ast.get_docstring(ast.parse(text))
    if path.name != "__init__.py" or text.strip():
        assert doc and doc.strip().splitlines()[0].strip(), f"{path.name}: no opening docstring"
    assert len(text.splitlines()) <= MAX_LINES, f"{path.name}: {len(text.splitlines())} lines"


def test_every_package_is_installed():
    # An editable install finds any folder; a wheel only the listed packages.
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")}
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"


def _layers(text: str) -> list[set[str]]:
    """``"a → b \\| c"`` -> ``[{"a"}, {"b", "c"}]`` (an ARCHITECTURE.md cell)."""
    return [{name.strip().strip("`").rstrip("/") for name in layer.split("\\|")}
            for layer in text.split("→") if layer.strip()]


def _contract_layers(contracts, container: str) -> list[set[str]] | None:
    for c in contracts:
        if c.get("type") == "layers" and c.get("containers") == [container]:
            return [{n.strip() for n in layer.split("|")} for layer in c["layers"]]
    return None


def test_the_architecture_doc_draws_the_contracts():
    # docs/ARCHITECTURE.md's runtime table is the contracts, read by a person:
    # its layer numbers order the packages as the runtime's contract does, and
    # each package's modules column is that package's contract.
    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"][
        "contracts"]
    doc = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
    section = doc.split("## The runtime, `bodyshape_app/`, in layers", 1)[1].split("\n## ", 1)[0]
    rows = [[cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            for line in section.splitlines() if line.startswith("| ") and line[2:3].isdigit()]
    assert rows, "no layer table in ARCHITECTURE.md"
    by_layer: dict[int, set[str]] = {}
    for number, package, modules, _job in rows:
        name = package.strip("`").rstrip("/")
        by_layer.setdefault(int(number), set()).add(name)
        drawn = _layers(modules)
        folder = ROOT / "bodyshape_app" / name
        if not folder.is_dir():
            assert not drawn and (ROOT / "bodyshape_app" / f"{name}.py").exists(), name
            continue
        on_disk = {p.stem for p in folder.glob("*.py")} - {"__init__", "__main__"}
        assert set().union(*drawn) == on_disk, f"{name}/: the doc lists {drawn}, disk {on_disk}"
        expected = _contract_layers(contracts, f"bodyshape_app.{name}")
        if expected is not None:
            assert drawn == expected, f"{name}/: the doc draws {drawn}, the contract {expected}"
    runtime = _contract_layers(contracts, "bodyshape_app")
    assert [by_layer[n] for n in sorted(by_layer)] == runtime
