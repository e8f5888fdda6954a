"""The tree shows the architecture: small modules, folders of about a dozen (README,
"Architecture"); the import directions are import-linter's (`make lint`)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gcs", "planner", "sim", "flightmath")
MAX_LINES = 420
"""Lines a module may hold ("about 400")."""
MAX_MODULES = 12
"""Modules a folder may hold, besides __init__ and __main__."""


def modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_module_is_small(path: Path) -> None:
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{path.relative_to(ROOT)} has {lines} lines: split it by concern"


def test_folders_hold_about_a_dozen_modules() -> None:
    folders = {p.parent for p in modules()}
    for folder in sorted(folders):
        own = [p for p in folder.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
        assert len(own) <= MAX_MODULES, (
            f"{folder.relative_to(ROOT)} holds {len(own)} modules: group them in subpackages"
        )


def test_every_folder_is_a_documented_package() -> None:
    for folder in sorted({p.parent for p in modules()}):
        init = folder / "__init__.py"
        assert init.is_file(), f"{folder.relative_to(ROOT)} has no __init__.py"
        assert init.read_text(encoding="utf-8").lstrip().startswith('"""'), (
            f"{init.relative_to(ROOT)} has no docstring saying what the package owns"
        )
