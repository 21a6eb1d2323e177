"""The README as a reference: its command table is the command line's, its docs map names
files that exist, and it stays short."""

from __future__ import annotations

import re
from pathlib import Path

import typer.main

from hrcd.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _commands() -> dict[str, set[str]]:
    out = {}
    for info in app.registered_commands:
        assert info.callback is not None
        name = info.name or info.callback.__name__.replace("_", "-")
        command = typer.main.get_command_from_info(
            info, pretty_exceptions_short=True, rich_markup_mode=None
        )
        opts = [o for p in command.params for o in (*p.opts, *getattr(p, "secondary_opts", ()))]
        out[name] = {o for o in opts if o.startswith("--")}
    return out


def test_the_command_table_lists_every_command_with_options_it_has() -> None:
    rows = re.findall(r"^\| `hrcd ([a-z-]+)([^`]*)` \|", README, re.M)
    commands = _commands()
    names = [name for name, _ in rows]
    assert sorted(names) == sorted(commands)  # every command, once
    for name, usage in rows:
        unknown = set(re.findall(r"--[a-z-]+", usage)) - commands[name]
        assert not unknown, f"hrcd {name}: {sorted(unknown)}"


def test_the_docs_map_names_files_that_exist_and_every_doc_is_in_it() -> None:
    named = set(re.findall(r"^\| `(docs/[a-z_]+\.md)` \|", README, re.M))
    present = {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")}
    assert named == present


def test_the_readme_is_read_in_minutes() -> None:
    assert len(README.splitlines()) <= 250


def test_every_training_setting_is_in_the_reference_and_its_docstring_is_one_line() -> None:
    import ast
    import dataclasses

    from hrcd.learn.config import TrainConfig

    reference = (ROOT / "docs" / "learning.md").read_text()
    documented = set(re.findall(r"^\| `([a-z_]+)` \| ", reference, re.M))
    fields = {f.name for f in dataclasses.fields(TrainConfig) if f.init}
    assert fields <= documented
    tree = ast.parse((ROOT / "src" / "hrcd" / "learn" / "config.py").read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "TrainConfig")
    for field, doc in zip(cls.body, cls.body[1:], strict=False):
        if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr):
            assert isinstance(doc.value, ast.Constant)
            assert "\n" not in doc.value.value, ast.unparse(field.target)


def test_every_module_and_name_the_docs_cite_exists() -> None:
    """A `hrcd.x.y` in the README or docs/ is a module, or a name in one (the package
    facade's lazily loaded names included)."""
    import importlib
    import pkgutil

    import hrcd

    modules = {m.name for m in pkgutil.walk_packages(hrcd.__path__, "hrcd.")} | {"hrcd"}
    stale = set()
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for cited in set(re.findall(r"`(hrcd(?:\.[A-Za-z_0-9]+)+)", doc.read_text())):
            parts = cited.split(".")
            k = max(i for i in range(1, len(parts) + 1) if ".".join(parts[:i]) in modules)
            obj: object = importlib.import_module(".".join(parts[:k]))
            for name in parts[k:]:
                obj = getattr(obj, name, None)
            if obj is None:
                stale.add(f"{doc.name}: {cited}")
    assert not stale, sorted(stale)
