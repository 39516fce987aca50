"""Generate the README's configuration table from the services' Settings classes (the one source of truth).

`python scripts/settings_table.py` prints the table; `--write` replaces it in README.md between the
`<!-- settings:begin -->` and `<!-- settings:end -->` markers. tests/deploy checks the README is current.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from pydantic.fields import FieldInfo
from pydantic_settings import BaseSettings

SETTINGS = {
    "agent (api and worker)": "tab_agent.config:Settings",
    "vision": "tab_vision.config:Settings",
    "geometry": "tab_geometry.config:Settings",
    "vlm-proxy": "tab_vlm.config:Settings",
    "simulated VLM (test double, not a model)": "tab_sim.vlm.config:SimVLMSettings",
}
README = Path(__file__).resolve().parents[1] / "README.md"
BEGIN, END = "<!-- settings:begin -->", "<!-- settings:end -->"


def _env_name(cls: type[BaseSettings], name: str, field: FieldInfo) -> str:
    alias = field.validation_alias
    if isinstance(alias, str):
        return alias
    return f"{cls.model_config.get('env_prefix', '')}{name}".upper()


def _default(field: FieldInfo) -> str:
    value = field.default_factory() if field.default_factory is not None else field.default  # type: ignore[call-arg]  # ours take no argument
    if isinstance(value, list | tuple):
        value = ",".join(str(v) for v in value)
    text = "" if value is None else str(value)
    return f"`{text}`" if text else "—"


def table() -> str:
    """One Markdown table per service, env var | default | description."""
    seen_shared: set[str] = set()
    out: list[str] = []
    for title, target in SETTINGS.items():
        module, name = target.split(":")
        cls = getattr(importlib.import_module(module), name)
        rows = []
        for field_name, field in cls.model_fields.items():
            env = _env_name(cls, field_name, field)
            if env in seen_shared:
                continue
            if not isinstance(field.validation_alias, str):
                rows.append(f"| `{env}` | {_default(field)} | {(field.description or '').replace('|', '/')} |")
            else:
                seen_shared.add(env)
                rows.insert(0, f"| `{env}` | {_default(field)} | {(field.description or '').replace('|', '/')} |")
        out += [f"**{title}**", "", "| variable | default | meaning |", "|---|---|---|", *rows, ""]
    return "\n".join(out).rstrip() + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--write", action="store_true", help="rewrite the table inside README.md")
    args = parser.parse_args()
    text = table()
    if not args.write:
        print(text, end="")
        return
    readme = README.read_text()
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    README.write_text(f"{head}{BEGIN}\n{text}{END}{tail}")


if __name__ == "__main__":
    main()
