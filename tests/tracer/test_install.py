"""The install: setup.py's build step for kernel.c, the installed kernel, `rayfarm --version`.

The build step is run as pip's backend runs it (setup.py build_ext, in a copy of the files it
reads), with and without a compiler; the installed kernel is the one pip built for this venv.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from service.cli import main
from tracer import native
from tracer.native import scan

ROOT = Path(__file__).resolve().parents[2]


def test_version_prints_the_installed_distributions_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"rayfarm {importlib.metadata.version('rayfarm')}\n"


def test_installed_kernel_loads_with_embree_4():
    lib = native.load()
    assert isinstance(lib, ctypes.CDLL) and Path(lib._name) == native.LIBRARY
    version = lib.rf_embree_version()
    assert 40000 <= version < 50000
    assert lib.rf_closest.restype is ctypes.c_int64 and len(lib.rf_closest.argtypes) == 11
    v = f"{version // 10000}.{version // 100 % 100}.{version % 100}"
    assert native.describe() == f"native kernel _kernel.so, Embree {v}"
    # built from this kernel.c, trace.c, camera.c and their headers (the source tree's, or the
    # copies the wheel ships beside it), hashed in setup.py's order
    built = (ctypes.c_char * 65).in_dll(lib, "rf_kernel_sha256").value.decode()
    names = ["kernel.c", "trace.c", "camera.c", "shade.c", "embree4.h", "kernel.h", "trace.h"]
    assert [p.name for p in native.kernel_files()] == names
    want = b"".join((native.SOURCE.parent / name).read_bytes() for name in names)
    assert built == native.source_digest() == hashlib.sha256(want).hexdigest()


def test_load_is_one_library_across_threads(monkeypatch):
    monkeypatch.setattr(native, "_lib", None)
    got, start = [], threading.Barrier(6)

    def take():
        start.wait()
        got.append(native.load())

    threads = [threading.Thread(target=take) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 6 and all(lib is got[0] for lib in got)


def _fresh(monkeypatch, **attrs):
    monkeypatch.setattr(native, "_lib", None)
    for name, value in attrs.items():
        monkeypatch.setattr(native, name, value)


def test_missing_kernel_is_an_error_naming_the_fix(monkeypatch, tmp_path):
    _fresh(monkeypatch, LIBRARY=tmp_path / "_kernel.so")
    with pytest.raises(RuntimeError, match=r"is not built: reinstall .*pip install -e \."):
        native.load()
    with pytest.raises(RuntimeError, match="is not built"):  # describe() too: never a fallback
        native.describe()


def test_unloadable_kernel_is_an_error_naming_the_fix(monkeypatch, tmp_path):
    (tmp_path / "_kernel.so").write_bytes(b"not an ELF file")
    _fresh(monkeypatch, LIBRARY=tmp_path / "_kernel.so")
    with pytest.raises(RuntimeError, match=r"does not load \(.*\): reinstall .*pip install -e \."):
        native.load()


def test_kernel_built_from_another_source_is_an_error(monkeypatch, tmp_path):
    """A source tree whose kernel.c changed since the build (no `pip install -e .` since)."""
    changed = tmp_path / "kernel.c"
    changed.write_bytes(native.SOURCE.read_bytes() + b"\n/* edited */\n")
    _fresh(monkeypatch, SOURCE=changed)
    with pytest.raises(RuntimeError, match=r"built from another kernel\.c: reinstall"):
        native.load()


@pytest.mark.parametrize("name", ["trace.c", "camera.c", "shade.c", "kernel.h", "trace.h"])
def test_kernel_built_from_another_unit_or_header_is_an_error(monkeypatch, tmp_path, name):
    """The same for the kernel's other units and headers."""
    changed = tmp_path / name
    changed.write_bytes((native.SOURCE.parent / name).read_bytes() + b"\n/* edited */\n")
    group = "MORE_SOURCES" if name.endswith(".c") else "MORE_HEADERS"
    files = tuple(changed if p.name == name else p for p in getattr(native, group))
    _fresh(monkeypatch, **{group: files})
    with pytest.raises(RuntimeError, match=r"built from another kernel\.c: reinstall"):
        native.load()


def _build_tree(tmp_path: Path) -> Path:
    """The files setup.py's build step reads, copied: the build writes into its source tree."""
    tree = tmp_path / "src"
    (tree / "tracer" / "native").mkdir(parents=True)
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, tree / name)
    for path in (*native.kernel_files(), scan.SOURCE):
        shutil.copy(path, tree / "tracer" / "native" / path.name)
    return tree


def _build(tree: Path, **env) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k != "CC"} | env
    return subprocess.run(
        [sys.executable, "setup.py", "build_ext", "--inplace"],
        cwd=tree, env=full, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("env", "says"),
    [
        ({"CC": "/nonexistent/cc"}, "the C compiler CC='/nonexistent/cc' was not found"),
        ({"PATH": "/nonexistent"}, "there is no C compiler (cc or gcc) on PATH"),
    ],
)
def test_build_without_a_compiler_fails_naming_the_fix(tmp_path, env, says):
    tree = _build_tree(tmp_path)
    res = _build(tree, **env)
    assert res.returncode != 0
    assert says in res.stderr and "apt-get install gcc" in res.stderr, res.stderr[-2000:]
    assert not (tree / "tracer" / "native" / "_kernel.so").exists()


def test_build_compiles_the_kernel_without_linking_embree(tmp_path):
    tree = _build_tree(tmp_path)
    res = _build(tree)
    assert res.returncode == 0, res.stderr[-2000:]
    cmd = next(line for line in res.stdout.splitlines() if "kernel.c" in line and "-o" in line)
    assert "-O2 -std=c11 -fPIC -shared -ffp-contract=off -fno-math-errno" in cmd
    so = tree / "tracer" / "native" / "_kernel.so"
    dynamic = subprocess.run(["readelf", "-d", so], capture_output=True, text=True, check=True)
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[(.+?)\]", dynamic.stdout)
    assert not any("embree" in n for n in needed) and "libc.so.6" in needed
    undefined = subprocess.run(["nm", "-D", "--undefined-only", so], capture_output=True,
                               text=True, check=True).stdout  # fmt: skip
    assert " rtcIntersect1\n" in undefined and " rtcNewDevice\n" in undefined
    # it loads the way the installed one does: libembree4 first, globally, then the kernel
    ctypes.CDLL(str(native.embree_library()), mode=ctypes.RTLD_GLOBAL)
    assert native._declare(ctypes.CDLL(str(so))).rf_embree_version() == (
        native.load().rf_embree_version()
    )


def test_build_compiles_the_nff_scanner_with_its_source_hash(tmp_path):
    tree = _build_tree(tmp_path)
    res = _build(tree)
    assert res.returncode == 0, res.stderr[-2000:]
    cmd = next(line for line in res.stdout.splitlines() if "scan.c" in line and "-o" in line)
    assert "-O2 -std=c11 -fPIC -shared -ffp-contract=off -fno-math-errno" in cmd
    lib = ctypes.CDLL(str(tree / "tracer" / "native" / "_scan.so"))
    built = (ctypes.c_char * 65).in_dll(lib, "rf_scan_sha256").value.decode()
    assert built == hashlib.sha256(scan.SOURCE.read_bytes()).hexdigest()


def test_scanner_built_from_another_source_is_an_error(monkeypatch, tmp_path):
    other = tmp_path / "scan.c"
    other.write_text(scan.SOURCE.read_text() + "\n/* changed */\n")
    monkeypatch.setattr(scan, "SOURCE", other)
    monkeypatch.setattr(scan, "_lib", None)
    with pytest.raises(RuntimeError, match="was built from another scan.c: reinstall rayfarm"):
        scan.load()
