"""The README stays true: its configuration table is generated from the settings classes, CI runs its command."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[2]


def _settings_table_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("settings_table", REPO / "scripts" / "settings_table.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_configuration_table_is_current() -> None:
    module = _settings_table_module()
    readme = (REPO / "README.md").read_text()
    current = readme.split(module.BEGIN, 1)[1].split(module.END, 1)[0].strip()
    assert current == module.table().strip(), "run `python scripts/settings_table.py --write`"


def test_every_setting_is_documented() -> None:
    module = _settings_table_module()
    assert "|  |" not in module.table().replace("| — |", ""), "a settings field has no description"


def test_ci_runs_the_readme_test_command() -> None:
    first_lines = (REPO / "README.md").read_text().splitlines()[:6]
    assert any(line.startswith("make test") for line in first_lines)
    assert any(line.startswith("make demo") for line in first_lines)
    ci = [line for line in (REPO / ".ci" / "run").read_text().splitlines() if line and not line.startswith("#")]
    assert ci[-1] == "make test"
