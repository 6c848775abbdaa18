"""Reading a scene: a path, text, bytes or a dict (JSON, YAML or NFF) into a validated Scene.

Formats are told apart by the suffix, an explicit ``kind``, or the text itself (tracer.loaders.nff
says what looks like NFF). Every problem raises one :class:`SceneError` naming where it is: the
file, the line and column of a syntax error, or the dotted path of a field.
"""

import functools
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .loaders.nff import _without_gc, looks_like_nff, parse_nff_located
from .object_table import ObjectColumns, columns_from_list, raw_polygon_issues
from .scene import OBJECT_TYPES, Scene
from .scene_errors import SceneError, convert_errors

__all__ = ["MAX_DEPTH", "MAX_DOCUMENT_BYTES", "MAX_INT_DIGITS", "load_scene"]

# Bounds on a document's shape, so that no document costs more than its size to read: a scene is
# a few levels deep (objects.3.vertices.2.0 is 5), its integers are image sizes and counts.
MAX_DOCUMENT_BYTES = 64 << 20  # a JSON/YAML/NFF text (the API's upload limit is the same)
MAX_DEPTH = 64  # nested lists/mappings
MAX_INT_DIGITS = 64  # an integer literal's digits (Python refuses int<->str past 4300 digits)


# -- parsing ---------------------------------------------------------------------------------------
@functools.cache
def _yaml_loader() -> type:
    """SafeLoader reading ``1e3`` and ``4.5e1`` as numbers (YAML 1.2), rejecting duplicate keys.
    Made (and yaml imported) on the first YAML scene: JSON and NFF never pay for it."""
    import yaml

    class YamlLoader(yaml.SafeLoader):
        """Anchors and aliases (&a, *a) are refused: a scene never needs them, and aliases of
        aliases expand exponentially (an 820-byte 'billion laughs' built 766 MB); nesting is
        bounded by MAX_DEPTH while composing, before anything is built."""

        def compose_node(self, parent: Any, index: Any) -> Any:
            event = self.peek_event()
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
                raise yaml.composer.ComposerError(
                    None, None, "anchors and aliases (& and *) are not allowed in a scene",
                    event.start_mark,
                )  # fmt: skip
            self._depth = getattr(self, "_depth", 0) + 1
            try:
                if self._depth > MAX_DEPTH:
                    raise yaml.composer.ComposerError(
                        None, None, f"nested more than {MAX_DEPTH} levels deep", event.start_mark
                    )
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_yaml_int(self, node: yaml.ScalarNode) -> Any:
            if sum(c.isdigit() for c in node.value) > MAX_INT_DIGITS:
                return _HugeInt(node.value)
            return super().construct_yaml_int(node)

        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
            seen: set[str] = set()
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.value != "<<":
                    if key_node.value in seen:
                        raise yaml.constructor.ConstructorError(
                            "while constructing a mapping",
                            node.start_mark,
                            f"found duplicate key {key_node.value!r}",
                            key_node.start_mark,
                        )
                    seen.add(key_node.value)
            return super().construct_mapping(node, deep=deep)

    YamlLoader.add_constructor("tag:yaml.org,2002:int", YamlLoader.construct_yaml_int)
    YamlLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return YamlLoader


class _DuplicateKey(ValueError):
    pass


class _HugeInt(str):
    """An integer literal with more than MAX_INT_DIGITS digits, kept as its text until the
    document's walk (_check_shape) reports it at its field."""


def _json_int(text: str) -> int | _HugeInt:
    return _HugeInt(text) if len(text.lstrip("-")) > MAX_INT_DIGITS else int(text)


def _check_shape(data: Any, name: str, objects: ObjectColumns | None = None) -> None:
    """Raise SceneError at the first value nested deeper than MAX_DEPTH or integer longer than
    MAX_INT_DIGITS digits (walked without recursion). With ``objects`` (the columns of
    data["objects"]), only the objects the columns left as given are walked: the others are
    flat numbers already."""
    stack: list[tuple[Any, tuple, int]] = [(data, (), 0)]
    listed = data.get("objects") if objects is not None else None
    while stack:
        value, loc, depth = stack.pop()
        if listed is not None and value is listed and loc == ("objects",):
            stack.extend((v, ("objects", i), depth + 1) for i, v in objects.other)
            continue
        if isinstance(value, _HugeInt):
            where = ".".join(map(str, loc)) or name
            raise SceneError.at(where, f"an integer of {len(value.lstrip('+-'))} digits: at "
                                       f"most {MAX_INT_DIGITS} are allowed")  # fmt: skip
        if isinstance(value, Mapping | list):
            if depth >= MAX_DEPTH:
                where = ".".join(map(str, loc)) or name
                raise SceneError.at(where, f"nested more than {MAX_DEPTH} levels deep")
            items = value.items() if isinstance(value, Mapping) else enumerate(value)
            stack.extend((v, (*loc, k), depth + 1) for k, v in items)


def _json_pairs(pairs: list[tuple[str, Any]]) -> dict:
    """The object's dict; _DuplicateKey naming the first key that repeats. One C-level dict()
    per object: only an object with a repeat is walked key by key."""
    out = dict(pairs)
    if len(out) == len(pairs):
        return out
    seen: set[str] = set()
    for key, _ in pairs:
        if key in seen:
            raise _DuplicateKey(key)
        seen.add(key)
    raise AssertionError("unreachable: fewer keys than pairs without a repeat")


def _parse_json(text: str, name: str) -> Any:
    try:
        return json.loads(text, object_pairs_hook=_json_pairs, parse_int=_json_int)
    except RecursionError:  # nesting past Python's stack; MAX_DEPTH is checked after parsing
        raise SceneError.at(
            name, f"invalid JSON: nested more than {MAX_DEPTH} levels deep"
        ) from None
    except json.JSONDecodeError as exc:
        raise SceneError.at(
            name, f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except _DuplicateKey as exc:
        raise SceneError.at(name, f"invalid JSON: duplicate key {exc.args[0]!r}") from None


def _parse_yaml(text: str, name: str) -> Any:
    import yaml

    try:
        return yaml.load(text, Loader=_yaml_loader())  # a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = exc.problem or exc.context or "syntax error"
        raise SceneError.at(name, f"invalid YAML{where}: {what}") from None
    except yaml.YAMLError as exc:
        raise SceneError.at(name, f"invalid YAML: {exc}") from None
    except RecursionError:
        raise SceneError.at(
            name, f"invalid YAML: nested more than {MAX_DEPTH} levels deep"
        ) from None
    except ValueError as exc:  # e.g. a constructor's float('...') or a timestamp out of range
        raise SceneError.at(name, f"invalid YAML: {exc}") from None


def _parse_text(text: str, kind: str | None, name: str) -> Any:
    if kind == "json":
        return _parse_json(text, name)
    if kind == "yaml":
        return _parse_yaml(text, name)
    if text.lstrip().startswith("{"):
        try:
            return _parse_json(text, name)
        except SceneError as json_error:  # maybe a YAML flow mapping
            try:
                return _parse_yaml(text, name)
            except SceneError:
                raise json_error from None
    return _parse_yaml(text, name)


def _decode(data: bytes, name: str) -> str:
    if len(data) > MAX_DOCUMENT_BYTES:
        raise SceneError.at(name, f"the document is larger than {MAX_DOCUMENT_BYTES:,} bytes")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SceneError.at(name, f"not UTF-8 text (bad byte at offset {exc.start})") from None


_SUFFIXES = {".json": "json", ".yaml": "yaml", ".yml": "yaml"}


def _is_path(source: str) -> bool:
    if "\n" in source or source.lstrip().startswith("{"):
        return False
    if Path(source).suffix.lower() in _SUFFIXES:
        return True
    try:
        return Path(source).is_file()
    except (OSError, ValueError):
        return False


def load_scene(
    source: str | os.PathLike[str] | bytes | Mapping[str, Any],
    base_dir: str | os.PathLike[str] | None = None,
    *,
    kind: str | None = None,
) -> Scene:
    """Load and validate a scene-v1 document.

    ``source`` is a path (``.json``, ``.yaml``, ``.yml``, ``.nff``), a dict, or the document itself
    as str or bytes (JSON, YAML or NFF); a str is taken as a path when it is one line ending in one
    of those suffixes or naming an existing file. ``kind`` ('json', 'yaml' or 'nff') overrides the
    suffix or the detection; without it, text is NFF when it starts (after comments) with ``v``
    and ``from``, or with an NFF entity letter and a number (see tracer.loaders.nff). For a path,
    ``base_dir`` defaults to the file's folder. Any problem raises :class:`SceneError`.
    """
    # NFF (tracer.loaders.nff): explicit kind, a .nff suffix, or NFF-looking text
    if kind not in (None, "json", "yaml", "nff"):
        raise ValueError(f"load_scene: kind must be 'json', 'yaml' or 'nff', not {kind!r}")
    relocate = None  # NFF only: adds line numbers to validation errors

    def parse(text: str, text_kind: str | None) -> Any:
        nonlocal relocate
        if len(text) > MAX_DOCUMENT_BYTES:
            raise SceneError.at(
                name, f"the document is longer than {MAX_DOCUMENT_BYTES:,} characters"
            )
        if text_kind == "nff" or (text_kind is None and looks_like_nff(text)):
            doc, relocate = parse_nff_located(text, name)
            return doc
        doc = _without_gc(lambda: _parse_text(text, text_kind, name))
        if isinstance(doc, Mapping) and isinstance(doc.get("objects"), list):
            # the objects as columns once: the shape walk skips them, validation starts from them
            columns = _without_gc(lambda: columns_from_list(doc["objects"]))
            _check_shape(doc, name, columns)
            return {**doc, "objects": columns}
        _check_shape(doc, name)
        return doc

    def nff_path(s: str) -> bool:
        return "\n" not in s and s.strip().lower().endswith(".nff")

    name = "document"
    if isinstance(source, Scene):
        return source if base_dir is None else source.with_base_dir(base_dir)
    if isinstance(source, Mapping):
        data: Any = source
    elif isinstance(source, bytes | bytearray | memoryview):
        data = parse(_decode(bytes(source), name), kind)
    elif isinstance(source, os.PathLike) or (
        isinstance(source, str) and (_is_path(source) or nff_path(source))
    ):
        path = Path(source)
        name = str(path)
        path_kind = kind or ("nff" if path.suffix.lower() == ".nff" else None)
        path_kind = path_kind or _SUFFIXES.get(path.suffix.lower())
        if path_kind is None:
            raise SceneError.at(
                name, "unsupported scene file type (use .json, .yaml, .yml or .nff)"
            )
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise SceneError.at(name, "scene file not found") from None
        except OSError as exc:
            raise SceneError.at(
                name, f"cannot read the scene file: {exc.strerror or exc}"
            ) from None
        data = parse(_decode(raw, name), path_kind)
        if base_dir is None:
            base_dir = path.absolute().parent
    elif isinstance(source, str):
        data = parse(source, kind)
    else:
        raise TypeError(f"load_scene: unsupported source type {type(source).__name__}")

    if not isinstance(data, Mapping):
        got = "an empty document" if data is None else f"a {type(data).__name__}"
        raise SceneError.at(name, f"the scene must be a JSON/YAML object (mapping), got {got}")
    try:
        scene = Scene.model_validate(dict(data))
    except ValidationError as exc:
        errors = convert_errors(exc, Scene, OBJECT_TYPES)
        # the batched polygon checks run after field validation: report them with the rest
        known = {e["loc"] for e in errors}
        errors += [{"loc": loc, "msg": msg} for loc, msg in raw_polygon_issues(data)
                   if loc not in known]  # fmt: skip
        raise SceneError(relocate(errors) if relocate else errors) from None
    if base_dir is not None:
        scene._base_dir = Path(base_dir)
    return scene
