"""Turning a POST /jobs body into a scene document and its files, within limits. Pure functions.

A body is (a) a scene document (JSON or YAML), (b) multipart/form-data with a part `scene` (a
document or a zip) and parts `assets` whose filenames are relative paths, or (c) a zip holding one
scene document and the files it references. Every problem raises `ApiError` (400, 413, 415 or
422) whose `errors` say where: the part, the zip entry or the field.

Zips are read defensively: no absolute paths, `..`, backslashes or symlinks; at most
`max_zip_entries` entries; and the unpacked bytes are counted while each entry is read in chunks,
so a zip bomb stops at `max_unpacked_bytes` whatever sizes its headers declare.
"""

from __future__ import annotations

import io
import stat
import zipfile
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import PurePosixPath

from .errors import ApiError, error_at
from .settings import MAX_TILE, PRIORITY

DOC_SUFFIXES = (".json", ".yaml", ".yml", ".nff")
ZIP_SUFFIXES = (".zip",)
JSON_TYPES = ("application/json", "text/json")
YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml")
ZIP_TYPES = ("application/zip", "application/x-zip-compressed", "application/x-zip")
MULTIPART = "multipart/form-data"
ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a local file header, or an empty archive
FORM_FIELDS = ("tile_size", "priority", "name", "progressive")
MAX_NAME = 200
READ_CHUNK = 1 << 20


@dataclass(frozen=True)
class Limits:
    """Upload limits (see Settings)."""

    max_upload_bytes: int = 64 << 20
    max_unpacked_bytes: int = 256 << 20
    max_zip_entries: int = 1000


@dataclass
class Upload:
    """A scene document (bytes) and the files beside it, by relative path. `kind` is "json" or
    "yaml" when the filename or content type says which (parsed strictly as that), else None."""

    doc: bytes
    doc_name: str = "document"
    assets: dict[str, bytes] = field(default_factory=dict)
    kind: str | None = None


@dataclass(frozen=True)
class JobOptions:
    """The optional fields of POST /jobs, checked."""

    tile_size: int
    priority: int = 0
    name: str = ""
    progressive: bool = False


# -- content types and sizes -------------------------------------------------------------------
def media_type(content_type: str | None) -> str:
    """`application/json; charset=utf-8` → `application/json` ('' when absent)."""
    return (content_type or "").split(";", 1)[0].strip().lower()


def doc_kind(filename: str | None, content_type: str | None = None) -> str | None:
    """ "json", "yaml" or "nff" from a document's filename suffix, else its content type; else
    None."""
    suffix = PurePosixPath(filename or "").suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix == ".nff":
        return "nff"
    if suffix in (".yaml", ".yml"):
        return "yaml"
    mtype = media_type(content_type)
    if mtype in JSON_TYPES:
        return "json"
    return "yaml" if mtype in YAML_TYPES else None


def unsupported(what: str) -> ApiError:
    return ApiError(
        415,
        f"unsupported scene format: {what}; send a scene document (.json, .yaml), a .zip, or "
        "multipart/form-data with a part 'scene'",
        [{"loc": "scene", "msg": f"unsupported scene format: {what}"}],
    )


def too_large(limit: int, what: str = "request body") -> ApiError:
    return ApiError(
        413,
        f"{what} is larger than the limit of {limit:,} bytes",
        [{"loc": "body", "msg": f"more than {limit:,} bytes"}],
        limit=limit,
    )


def check_content_length(header: str | None, limit: int) -> None:
    """Reject a declared body size past the limit before reading anything."""
    if header is None:
        return
    try:
        size = int(header)
    except ValueError:
        raise ApiError(400, f"bad Content-Length header {header!r}") from None
    if size > limit:
        raise too_large(limit)


class ByteCounter:
    """Counts bytes as they are read and raises 413 as soon as they pass the limit."""

    def __init__(self, limit: int, what: str = "request body") -> None:
        self.limit, self.what, self.total = limit, what, 0

    def add(self, n: int) -> None:
        self.total += n
        if self.total > self.limit:
            raise too_large(self.limit, self.what)


# -- paths -------------------------------------------------------------------------------------
def safe_relpath(name: str, loc: str) -> str:
    """A relative '/'-separated path that stays inside its folder, normalised ('a/./b' → 'a/b');
    else 400 naming `loc`."""

    def bad(msg: str) -> ApiError:
        return error_at(400, loc, msg)

    if not name or not name.strip():
        raise bad("empty file name")
    if "\x00" in name:
        raise bad("file name contains a NUL character")
    if "\\" in name:
        raise bad(f"backslash in path {name!r}: use '/' as the separator")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise bad(f"absolute path {name!r}: paths must be relative")
    parts = [p for p in name.split("/") if p not in ("", ".")]
    if ".." in parts:
        raise bad(f"path {name!r} leaves its folder ('..' is not allowed)")
    if not parts:
        raise bad(f"bad path {name!r}")
    return "/".join(parts)


# -- zips --------------------------------------------------------------------------------------
def _is_symlink(info: zipfile.ZipInfo) -> bool:
    return stat.S_ISLNK(info.external_attr >> 16)


def _is_junk(name: str) -> bool:
    """Metadata that archivers add (macOS resource forks and folder attributes)."""
    parts = name.split("/")
    return parts[0] == "__MACOSX" or parts[-1].startswith("._") or parts[-1] == ".DS_Store"


def unpack_zip(data: bytes, limits: Limits, loc: str = "zip") -> dict[str, bytes]:
    """The regular files of a zip, {relative path: bytes}, checked entry by entry."""
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as exc:
        raise error_at(400, loc, f"not a valid zip file: {exc}") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > limits.max_zip_entries:
            msg = f"{len(infos):,} entries, more than the {limits.max_zip_entries:,} allowed"
            raise error_at(413, loc, msg)
        files: dict[str, bytes] = {}
        counter = ByteCounter(limits.max_unpacked_bytes, "the unpacked zip")
        for info in infos:
            where = f"{loc}:{info.filename}"
            if _is_symlink(info):
                raise error_at(400, where, "symbolic links are not allowed")
            rel = safe_relpath(info.filename, where)
            if info.is_dir() or _is_junk(rel):
                continue
            if rel in files:
                raise error_at(400, where, "duplicate entry")
            files[rel] = _read_entry(zf, info, counter, where)
    return files


def _read_entry(
    zf: zipfile.ZipFile, info: zipfile.ZipInfo, counter: ByteCounter, where: str
) -> bytes:
    """One entry's bytes, read in chunks and counted (never trusting the declared size)."""
    out = bytearray()
    try:
        with zf.open(info) as f:
            while chunk := f.read(READ_CHUNK):
                counter.total += len(chunk)
                if counter.total > counter.limit:
                    msg = f"the zip unpacks to more than {counter.limit:,} bytes"
                    raise error_at(413, where, msg, limit=counter.limit)
                out += chunk
    except ApiError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        raise error_at(400, where, f"corrupt entry: {exc}") from None
    except (NotImplementedError, RuntimeError) as exc:  # unknown compression, encryption
        raise error_at(400, where, f"cannot read the entry: {exc}") from None
    return bytes(out)


def pick_scene(files: Mapping[str, bytes], loc: str = "zip") -> Upload:
    """The one scene document among the files (the shallowest; several there are ambiguous), with
    the files under its folder as assets, by paths relative to that folder."""
    docs = [p for p in files if p.lower().endswith(DOC_SUFFIXES)]
    if not docs:
        raise error_at(422, loc, "no scene document (.json, .yaml, .yml or .nff) in the zip")
    depth = min(p.count("/") for p in docs)
    top = sorted(p for p in docs if p.count("/") == depth)
    if len(top) > 1:
        msg = f"several scene documents, so which one is the scene is ambiguous: {', '.join(top)}"
        raise error_at(422, loc, msg)
    doc = top[0]
    folder = doc.rsplit("/", 1)[0] + "/" if "/" in doc else ""
    assets = {
        p[len(folder) :]: data for p, data in files.items() if p != doc and p.startswith(folder)
    }
    return Upload(doc=files[doc], doc_name=doc, assets=assets, kind=doc_kind(doc))


# -- the three kinds of body ---------------------------------------------------------------------
def scene_kind(filename: str | None, content_type: str | None, head: bytes) -> str:
    """'document' or 'zip' for a scene part, from its filename, type or first bytes; else 415."""
    mtype = media_type(content_type)
    suffix = PurePosixPath(filename or "").suffix.lower()
    if suffix in ZIP_SUFFIXES or mtype in ZIP_TYPES:
        return "zip"
    if suffix in DOC_SUFFIXES:
        return "document"
    if suffix:
        raise unsupported(f"{suffix!r} file {filename!r}")
    return "zip" if head.startswith(ZIP_MAGIC) else "document"


def upload_from_body(content_type: str | None, body: bytes, limits: Limits) -> Upload:
    """A whole-body upload: a scene document (JSON/YAML) or a zip."""
    mtype = media_type(content_type)
    if mtype in JSON_TYPES or mtype in YAML_TYPES:
        return Upload(doc=body, kind=doc_kind(None, mtype))
    if mtype in ZIP_TYPES:
        return pick_scene(unpack_zip(body, limits))
    raise unsupported(f"content type {mtype or '(none)'!r}")


@dataclass
class Part:
    """One multipart part: its name, filename (None for a plain field), type and bytes."""

    name: str
    data: bytes
    filename: str | None = None
    content_type: str | None = None


def upload_from_parts(parts: Iterable[Part], limits: Limits) -> tuple[Upload, dict[str, str]]:
    """A multipart upload: (the scene and its assets, the plain form fields)."""
    scene: Part | None = None
    assets: dict[str, bytes] = {}
    fields: dict[str, str] = {}
    for part in parts:
        if part.name == "scene":
            if scene is not None:
                raise error_at(422, "scene", "more than one part 'scene'")
            scene = part
        elif part.name == "assets":
            if part.filename is None:
                msg = "an asset part needs a filename (the file's path relative to the scene)"
                raise error_at(422, "assets", msg)
            rel = safe_relpath(part.filename, f"assets:{part.filename}")
            if rel in assets:
                raise error_at(422, f"assets:{rel}", "the same path was uploaded twice")
            assets[rel] = part.data
        elif part.name in FORM_FIELDS and part.filename is None:
            fields[part.name] = part.data.decode("utf-8", errors="replace")
        else:
            msg = f"unknown part {part.name!r} (expected: scene, assets, {', '.join(FORM_FIELDS)})"
            raise error_at(422, part.name, msg)
    if scene is None:
        raise error_at(422, "scene", "the form has no part 'scene' (a scene document, or a zip)")
    if scene_kind(scene.filename, scene.content_type, scene.data[:4]) == "zip":
        upload = pick_scene(unpack_zip(scene.data, limits, loc="scene"), loc="scene")
        for rel, data in assets.items():
            if rel in upload.assets:
                raise error_at(422, f"assets:{rel}", "both in the zip and an asset part")
            upload.assets[rel] = data
    else:
        kind = doc_kind(scene.filename, scene.content_type)
        upload = Upload(scene.data, scene.filename or "document", assets, kind)
    return upload, fields


# -- options -----------------------------------------------------------------------------------
def _int_field(value: int | str | None, loc: str, lo: int, hi: int, default: int) -> int:
    if value is None or (isinstance(value, str) and not value.strip()):
        return default
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise error_at(422, loc, f"expected an integer, got {value!r}") from None
    if not lo <= n <= hi:
        raise error_at(422, loc, f"must be between {lo} and {hi}, got {n}")
    return n


TRUE, FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def _bool_field(value: bool | int | str | None, loc: str) -> bool:
    if value is None or isinstance(value, bool):
        return bool(value)
    text = str(value).strip().lower()
    if text in TRUE or text in FALSE or not text:
        return text in TRUE
    raise error_at(422, loc, f"expected true or false, got {value!r}")


def parse_options(fields: Mapping[str, bool | int | str | None], default_tile: int) -> JobOptions:
    """tile_size (1..MAX_TILE), priority (PRIORITY), name (at most 200 characters) and
    progressive (true or false)."""
    name = str(fields.get("name") or "").strip()
    if len(name) > MAX_NAME:
        raise error_at(422, "name", f"at most {MAX_NAME} characters, got {len(name)}")
    return JobOptions(
        tile_size=_int_field(fields.get("tile_size"), "tile_size", 1, MAX_TILE, default_tile),
        priority=_int_field(fields.get("priority"), "priority", *PRIORITY, 0),
        name=name,
        progressive=_bool_field(fields.get("progressive"), "progressive"),
    )
