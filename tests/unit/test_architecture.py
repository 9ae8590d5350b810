"""The floors of the tree (docs/architecture.md): the contract imports no service, no service
imports another, only the tooling imports services freely; and every file path the
architecture page names exists."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOOLING = "stack"


def imported(path: Path) -> set[str]:
    """Every module a file imports, at any depth (inside functions too)."""
    tree = ast.parse(path.read_text(), str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def service_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "services" and len(parts) > 1 else None


def test_the_contract_imports_no_service() -> None:
    bad = {
        str(p.relative_to(ROOT)): sorted(m for m in imported(p) if m.split(".")[0] == "services")
        for p in (ROOT / "shared").rglob("*.py")
    }
    assert not {k: v for k, v in bad.items() if v}


def test_no_service_imports_another() -> None:
    bad: dict[str, list[str]] = {}
    for pkg in sorted(p for p in (ROOT / "services").iterdir() if (p / "__init__.py").exists()):
        if pkg.name == TOOLING:
            continue
        for path in pkg.rglob("*.py"):
            others = sorted(
                m for m in imported(path) if service_of(m) not in (None, pkg.name, "__init__")
            )
            if others:
                bad[str(path.relative_to(ROOT))] = others
    assert not bad, bad


def test_every_file_the_architecture_page_names_exists() -> None:
    text = (ROOT / "docs" / "architecture.md").read_text()
    named = set(
        re.findall(r"`((?:shared|services|firmware|mosquitto|tests|docs)/[^`*{}<>]+)`", text)
    )
    assert len(named) > 25, named
    missing = sorted(n for n in named if not (ROOT / n.rstrip("/")).exists())
    assert not missing, missing


def test_the_bus_is_only_started_with_async_with() -> None:
    calls = []
    for base in ("shared", "services", "tests", "benchmarks"):
        for path in (ROOT / base).rglob("*.py"):
            if re.search(r"\b\w*bus\w*\.run\(\)|\bpub\.run\(\)|\bsub\.run\(\)", path.read_text()):
                calls.append(str(path.relative_to(ROOT)))
    assert not calls, calls
