"""The repository's own rules, checked on the code as it is: the layering of the packages (no
import cycle, imports inside functions counted; the tracer imports neither the farm nor the
service), files of at most 600 lines, and documentation whose links a clone can follow."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("tracer", "worker", "service")
MAX_LINES = 600


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules `name` imports anywhere in its file (functions included)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:  # `from x import y` names a module or a name in x
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports(name, path, set(mods)) for name, path in mods.items()}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_checker_sees_a_cycle_through_an_import_inside_a_function(tmp_path):
    """The checker itself: two modules, one importing the other at the top and the other
    importing back inside a function, make a cycle."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("from pkg import b\n")
    b.write_text("def f():\n    from pkg import a\n")
    known = {"pkg.a", "pkg.b"}
    g = {"pkg.a": imports("pkg.a", a, known), "pkg.b": imports("pkg.b", b, known)}
    assert cycles(g) == [["pkg.a", "pkg.b"]]


def test_no_import_cycle_and_the_tracer_stands_alone():
    g = graph()
    assert len(g) > 40 and "tracer.hits" in g["tracer.native.hits"]  # the graph is real
    assert cycles(g) == []
    reach = {m: deps for m, deps in g.items() if m.startswith("tracer")}
    assert not [(m, d) for m, deps in reach.items() for d in deps if not d.startswith("tracer")]


SOURCE_SUFFIXES = (".py", ".js", ".c", ".h", ".lua", ".css", ".html")


def source_files() -> list[Path]:
    """Every source file of the checkout (tests, bench and the dashboard's too), not .venv."""
    skip = {".venv", ".git", "build", "node_modules", "artifacts"}
    return [p for p in sorted(ROOT.rglob("*")) if p.suffix in SOURCE_SUFFIXES and p.is_file()
            and not skip.intersection(p.relative_to(ROOT).parts)]  # fmt: skip


def test_no_source_file_over_600_lines():
    """The package modules, and the tests, benchmarks, kernel, scripts and dashboard too."""
    files = source_files()
    assert {p.relative_to(ROOT).as_posix() for p in files} >= {
        "tracer/native/kernel.c", "service/dashboard/jobview.js", "tests/conftest.py",
        "worker/lua/commit.lua"}  # fmt: skip
    long = {
        str(p.relative_to(ROOT)): n
        for p in files
        if (n := len(p.read_text(encoding="utf-8", errors="replace").splitlines())) > MAX_LINES
    }
    assert long == {}


LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_every_documentation_link_stays_in_the_repository():
    """README.md and docs/*.md link only to files of this repository (a clone has no
    ../shared), and every relative link names a file that exists."""
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = []
    for page in pages:
        for target in LINK.findall(page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+://|mailto:|#", target):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            if not path.is_relative_to(ROOT) or not path.exists():
                bad.append(f"{page.name}: {target}")
    assert len(pages) >= 5 and bad == []
