"""Reading a pipeline: TOML files and presets, `--set` overrides, and the typed build of `schema.py` from raw
tables, which refuses an unknown key by naming the nearest valid one and a wrong type by naming the key, the
type and the value; then every range and section check. Also the config's hash and its changed keys.

A hand-written build rather than pydantic: the schema's dataclasses are what the science takes (frozen into
runs by `dataclasses.asdict`), and the build is short; pydantic would replace the coercion but need as many
lines again to keep these one-line messages, the "did you mean" and partial tables over per-model defaults.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import hashlib
import inspect
import itertools
import json
import math
import textwrap
import tomllib
import types
import typing
from functools import cache
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import tomli_w

from pipelines.config.schema import PipelineConfig, Range
from pipelines.errors import ConfigError


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string literal under each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        is_field = isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
        if is_field and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value).strip()
    return docs


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin is list:
        return f"list of {type_name(get_args(tp)[0])}"
    if dataclasses.is_dataclass(tp):
        return "table"
    return getattr(tp, "__name__", str(tp))


def iter_keys(cls: type = PipelineConfig, prefix: str = "") -> list[tuple[str, str, Any, str]]:
    """Every leaf key as (dotted key, type name, default, doc), for `recon-grasp keys` and suggestions."""
    rows = []
    defaults = cls()
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        tp = _hints(cls)[f.name]
        key = f"{prefix}{f.name}"
        value = getattr(defaults, f.name)
        if dataclasses.is_dataclass(tp):
            rows += iter_keys(tp, key + ".")
        else:
            shown = (
                [dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for v in value]
                if get_origin(tp) is list
                else value
            )
            kind = type_name(tp) + (f", {f.metadata['range']}" if "range" in f.metadata else "")
            rows.append((key, kind, shown, docs.get(f.name, "")))
    return rows


# ---------------------------------------------------------------- building


def _nearest(prefix: str, key: str, valid: list[str]) -> str:
    match = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    if match:
        return f"; did you mean '{prefix}{match[0]}'?"
    return f"; valid keys under '{prefix or '(top level)'}': {', '.join(valid)}"


def _coerce(value: Any, tp: Any, key: str, default: Any = None) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return build(tp, value, key + ".", default)
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{key}: expected one of {type_name(tp)}, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected {type_name(tp)}, got {value!r} ({type(value).__name__})")
        (item,) = get_args(tp)
        return [_coerce(v, item, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin in (types.UnionType, typing.Union):
        raise TypeError(f"unions are not supported in config fields ({key})")
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, int | float) and not isinstance(value, bool),
        str: isinstance(value, str),
    }[tp]
    if not ok:
        raise ConfigError(f"{key}: expected {type_name(tp)}, got {value!r} ({type(value).__name__})")
    if tp is float and not math.isfinite(value):
        raise ConfigError(f"{key}: expected a finite float, got {value!r}")
    return float(value) if tp is float else value


def build(cls: type, raw: dict[str, Any], prefix: str = "", base: Any = None) -> Any:
    """Build dataclass `cls` from a raw TOML table over `base` (default: cls()), rejecting unknown keys and
    wrong types. A partial table keeps the rest of its section's defaults (train.voxelcnn = {epochs = 3}
    keeps VoxelCNN's own learning rate)."""
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in raw:
        if key not in hints:
            raise ConfigError(f"unknown key '{prefix}{key}'{_nearest(prefix, key, names)}")
    base = base if base is not None else cls()
    values = {n: getattr(base, n) for n in names}
    values.update({k: _coerce(v, hints[k], prefix + k, values[k]) for k, v in raw.items()})
    return cls(**values)


def check(cfg: PipelineConfig) -> None:
    """Every field's range first (the sections' own checks are stated in terms of the fields), then each
    section's `check`."""
    for key, value, range_ in _bounded_fields(cfg):
        if not range_.admits(value):
            raise ConfigError(f"{key}: must be {range_}, got {value}")
    for key, section in _sections(cfg):
        if hasattr(section, "check"):
            section.check(key, cfg)


def _sections(obj: Any, key: str = "") -> list[tuple[str, Any]]:
    """Every dataclass in the config tree (list items too), with its dotted key, parents first."""
    out = [(key, obj)] if key else []
    for f in dataclasses.fields(obj):
        value, sub = getattr(obj, f.name), f"{key}.{f.name}" if key else f.name
        items = (
            [(f"{sub}[{i}]", v) for i, v in enumerate(value)] if isinstance(value, list) else [(sub, value)]
        )
        out += [pair for k, v in items if dataclasses.is_dataclass(v) for pair in _sections(v, k)]
    return out


def _bounded_fields(cfg: PipelineConfig) -> list[tuple[str, Any, Range]]:
    return [
        (f"{key}.{f.name}", getattr(section, f.name), f.metadata["range"])
        for key, section in _sections(cfg)
        for f in dataclasses.fields(section)
        if "range" in f.metadata
    ]


# ---------------------------------------------------------------- files and overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """`section.key=value`, the value parsed as TOML, or taken as a bare string when it is not TOML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"--set {text!r}: empty key segment")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return parts, parsed


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    for text in overrides:
        parts, value = parse_override(text)
        table = raw
        for i, part in enumerate(parts[:-1]):
            nxt = table.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {text!r}: '{'.'.join(parts[: i + 1])}' is not a table")
            table = nxt
        table[parts[-1]] = value
    return raw


PRESET_DIR = Path(__file__).parents[1]  # the presets live in pipelines/


def resolve_pipeline_path(path: str | Path | None) -> Path:
    """A pipeline file path, or a preset name ('quickstart', 'paper') found in the installed package."""
    if path is None:
        return PRESET_DIR / "quickstart.toml"
    p = Path(path)
    if p.is_file():
        return p
    preset = PRESET_DIR / f"{p.stem}.toml"
    if p.parent == Path(".") and preset.is_file():
        return preset
    raise ConfigError(f"pipeline file not found: {p}")


def load_pipeline(path: str | Path | None, overrides: list[str] | None = None) -> PipelineConfig:
    """Read a pipeline file (or preset name), apply `--set` overrides and check every key and type."""
    file = resolve_pipeline_path(path)
    try:
        raw = tomllib.loads(file.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"pipeline file {file} is not valid TOML: {err}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"pipeline file {file} cannot be read: {err}") from None
    return from_dict(apply_overrides(raw, overrides or []))


def from_dict(raw: dict[str, Any]) -> PipelineConfig:
    cfg = build(PipelineConfig, raw)
    check(cfg)
    return cfg


def to_dict(cfg: PipelineConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def to_toml(cfg: PipelineConfig) -> str:
    return tomli_w.dumps(to_dict(cfg))


def config_hash(cfg: PipelineConfig) -> str:
    """16 hex digits naming the resolved config: equal configs, equal hashes."""
    blob = json.dumps(to_dict(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def changed_keys(old: PipelineConfig, new: PipelineConfig) -> list[str]:
    a, b = flatten(to_dict(old)), flatten(to_dict(new))
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


def with_overrides(cfg: PipelineConfig, overrides: list[str], sections: tuple[str, ...]) -> PipelineConfig:
    """A run's frozen config with `--set` overrides of the given sections only (say, `train`): the data
    sections stay as the run's shards were made."""
    for text in overrides:
        parts, _ = parse_override(text)
        if parts[0] not in sections:
            raise ConfigError(
                f"--set {text!r}: only {', '.join(s + '.*' for s in sections)} keys can change here; "
                f"the data keys are frozen in the run"
            )
    return from_dict(apply_overrides(to_dict(cfg), overrides))
