"""A verb's config flags, derived from its stage config (one place defines a setting and its help).

``@config_options(TrainConfig)`` adds one Typer option per field of the config (nested models
flattened: ``engine.workers`` → ``--engine-workers``) and hands the verb a resolved ``cfg``:
defaults < preset < ``--config`` YAML < flags. Each flag defaults to ``None`` ("not given"), so
an unset flag never overrides the file. A field added to a config appears on its verb with no
second edit; its ``Field(description=...)`` is the help.

Flag names come from the field name (``pretrain_steps`` → ``--pretrain-steps``); ``flags`` keeps a
verb's public spelling where it differs (``engine.address`` → ``--ray-address``). Types come from
the annotation: ``bool`` → ``--x/--no-x`` (``no_copy`` → ``--no-copy/--copy``); ``Literal`` → its
choices in the help (pydantic checks the value, so a bad one is the usual one config line);
``list``/``tuple`` → comma-separated; a union such as ``int | 'auto'`` or a ``dict`` → one YAML value.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
import yaml
from pydantic import BaseModel

from hsr_curate.config import StageConfig, resolve
from hsr_curate.errors import ConfigError

#: the public names of the engine flags (cluster, score, retrieve)
ENGINE_FLAGS = {
    "engine.name": "--engine",
    "engine.workers": "--workers",
    "engine.address": "--ray-address",
    "engine.shard_frames": "--shard-frames",
    "engine.remote_base": "--remote-base",
    "engine.features": "--features",
}
#: engine fields of text-only stages (cluster, score): their jobs embed instructions, nothing else
TEXT_ENGINE_EXCLUDED = {
    "engine.shard_frames": "text jobs are chunked by embedder batches, not frame shards",
    "engine.remote_base": "reads no data files on workers",
    "engine.features": "reads no frame latents",
}
PANEL = "Stage config (flags override --config)"


@dataclass(frozen=True)
class ConfigFlag:
    """One generated option: the config key it sets, its flag and how its text becomes a value."""

    key: str  # dotted: "engine.workers"
    flag: str  # "--workers"
    param: str  # the Python parameter name Typer passes it under
    annotation: Any  # what Typer parses (int, float, str, bool, Path)
    help: str
    convert: Callable[[Any], Any] | None = None  # str -> value (lists, unions, mappings)
    negative: str | None = None  # a bool's "off" flag
    aliases: tuple[str, ...] = ()  # other spellings that set it (encode: --epochs and --vae-epochs)


def _strip_none(tp: Any) -> Any:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else typing.Union[tuple(args)]  # noqa: UP007 - runtime union
    return tp


def _csv(flag: str, item: type) -> Callable[[str], list]:
    def parse(text: str) -> list:
        try:
            return [item(x.strip()) for x in text.split(",") if x.strip()]
        except ValueError as e:
            raise ConfigError(
                f"{flag}: expected a comma-separated list of {item.__name__}, got '{text}'"
            ) from e

    return parse


def _yaml(flag: str, mapping: bool) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"{flag}: not a YAML value: '{text}'") from e
        if mapping and not isinstance(value, dict):
            raise ConfigError(f"{flag}: expected a YAML mapping such as '{{key: 1}}', got '{text}'")
        return value

    return parse


def _choices(tp: Any) -> list[Any]:
    return [v for a in typing.get_args(tp) for v in (_choices(a) if typing.get_origin(a) is Literal else [a])]


def _fmt(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value))
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(value)


def _flag_for(key: str, field: Any, flag: str, obs_defaults: dict[str, Any] | None = None) -> ConfigFlag:
    """How ``field`` (a pydantic FieldInfo) is given on the command line; ``obs_defaults``: the
    field's default per ``obs`` kind where it has its own (``StageConfig.obs_defaults``)."""
    tp = _strip_none(field.annotation)
    origin = typing.get_origin(tp)
    text = (field.description or "").strip()
    convert, annotation, negative = None, str, None
    if tp is bool:
        annotation = bool
        base = flag.removeprefix("--")
        negative = f"--{base.removeprefix('no-')}" if base.startswith("no-") else f"--no-{base}"
    elif tp in (int, float, str, Path):
        annotation = tp
    elif origin is Literal:
        choices = [str(c) for c in _choices(tp)]
        if not all(c in text for c in choices):  # the description may already name them
            text += f" One of: {', '.join(choices)}."
    elif origin in (list, tuple):
        items = {a for a in typing.get_args(tp) if a is not Ellipsis}
        item = items.pop() if len(items) == 1 else None
        if item not in (int, float, str):
            raise TypeError(f"{key}: no command-line form for {field.annotation!r}")
        convert, text = _csv(flag, item), text + " Comma-separated."
    elif origin is dict:
        convert = _yaml(flag, mapping=True)
    elif origin in (typing.Union, types.UnionType):
        convert = _yaml(flag, mapping=False)
    else:
        raise TypeError(f"{key}: no command-line form for {field.annotation!r}")
    default = field.get_default(call_default_factory=True)
    if default is not None and default != {} and default != []:
        text += f" Default: {_fmt(default)}"
        text += "".join(f" ({kind}: {_fmt(v)})" for kind, v in (obs_defaults or {}).items()) + "."
    param = "cfg__" + key.replace(".", "__")
    return ConfigFlag(key, flag, param, annotation, text.strip(), convert, negative)


def config_flags(
    cls: type[StageConfig],
    flags: dict[str, str | tuple[str, ...]] | None = None,
    exclude: dict[str, str] | None = None,
) -> list[ConfigFlag]:
    """Every leaf field of ``cls`` as a flag, nested models flattened, minus ``exclude`` (key → why).

    A ``flags`` value may be a tuple: its first name is the flag (help, error lines), the others
    aliases, so a verb's own spelling and the field's can both work."""
    flags, exclude = flags or {}, exclude or {}
    out: list[ConfigFlag] = []
    seen: set[str] = set()

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, field in model.model_fields.items():
            key = prefix + name
            seen.add(key)
            if name == "section" or key in exclude:
                continue
            sub = _strip_none(field.annotation)
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                walk(sub, key + ".")
                continue
            names = flags.get(key, "--" + key.replace(".", "-").replace("_", "-"))
            first, *more = (names,) if isinstance(names, str) else names
            by_obs = {kind: t[key] for kind, t in cls.obs_defaults.items() if key in t}
            spec = _flag_for(key, field, first, by_obs)
            if more and spec.negative:
                raise TypeError(f"{key}: a bool flag takes no alias")
            out.append(dataclasses.replace(spec, aliases=tuple(more)))

    walk(cls, "")
    unknown = (set(flags) - {f.key for f in out} - set(exclude)) | (set(exclude) - seen)
    if unknown:  # a renamed or removed field: fail at import, not silently
        raise TypeError(f"{cls.__name__}: flags for unknown fields {sorted(unknown)}")
    return out


def _option(f: ConfigFlag) -> Any:
    names = (f"{f.flag}/{f.negative}",) if f.negative else (f.flag, *f.aliases)
    return Annotated[f.annotation | None, typer.Option(*names, help=f.help, rich_help_panel=PANEL)]


def config_options(
    cls: type[StageConfig],
    flags: dict[str, str | tuple[str, ...]] | None = None,
    exclude: dict[str, str] | None = None,
    preset: Callable[[dict[str, Any]], dict[str, Any] | None] | None = None,
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a verb that takes ``cfg`` (and a ``config: Path | None`` option): Typer sees the
    verb's own options plus one per config field; the verb gets the resolved ``cfg``.

    ``preset(kwargs)`` returns the preset layer from the verb's own options (bench ``--preset``).
    The generated flags are on ``verb.config_flags`` and the exclusions, with why, on
    ``verb.config_excluded`` (tests check that every field is one or the other).
    """
    specs = config_flags(cls, flags, exclude)

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        hints = typing.get_type_hints(fn, include_extras=True)
        own = [p.replace(annotation=hints[p.name]) for p in inspect.signature(fn).parameters.values()]
        own = [p for p in own if p.name != "cfg"]
        taken = {n for p in own for n in _names(p.annotation)}
        clash = taken & {n for f in specs for n in (f.flag, f.negative, *f.aliases) if n}
        if clash:
            raise TypeError(f"{fn.__name__}: verb options {sorted(clash)} shadow config flags")
        gen = [
            inspect.Parameter(f.param, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=_option(f))
            for f in specs
        ]

        names = {f.key: f.flag for f in specs}

        @functools.wraps(fn)
        def verb(**kwargs: Any) -> Any:
            overrides = {}
            for f in specs:
                value = kwargs.pop(f.param)
                if value is not None and f.convert is not None:
                    value = f.convert(value)
                overrides[f.key] = value
            base = preset(kwargs) if preset is not None else None
            cfg = resolve(cls, kwargs.get("config"), preset=base, flag_names=names, **overrides)
            return fn(cfg=cfg, **kwargs)

        params = own + gen
        verb.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        verb.__annotations__ = {p.name: p.annotation for p in params}
        del verb.__wrapped__  # Typer must read the signature above, not the verb's
        verb.config_flags = {f.key: f.flag for f in specs}  # type: ignore[attr-defined]
        verb.config_excluded = dict(exclude or {})  # type: ignore[attr-defined]
        return verb

    return wrap


def _names(annotation: Any) -> list[str]:
    """The option names a verb's own ``Annotated[..., typer.Option("--x")]`` parameter declares."""
    for meta in getattr(annotation, "__metadata__", ()):
        # inside Annotated, Typer reads the first positional (``default``) as a declaration too
        first = [meta.default] if isinstance(getattr(meta, "default", None), str) else []
        decls = [*first, *(getattr(meta, "param_decls", None) or ())]
        return [n for d in decls for n in d.split("/") if n.startswith("-")]
    return []
