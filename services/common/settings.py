"""Service settings: a frozen dataclass per service, filled from four layers.

Precedence, later wins: the dataclass defaults, then a settings file
(YAML or JSON, ``--settings FILE`` or ``$HELIPAD_SETTINGS``), then ``HELIPAD_*``
environment variables, then command-line flags.

* File: a mapping. Top-level keys that name fields apply to every service reading
  the file; a mapping under the service's name (``tracker: {...}``) applies to that
  service only and wins over the top level. Other services' sections are ignored;
  an unknown key is an error, so a typo never silently does nothing.
* Environment: ``HELIPAD_<FIELD>`` for every service, ``HELIPAD_<SERVICE>_<FIELD>``
  for one service (wins), e.g. ``HELIPAD_VEHICLE=bebop2``,
  ``HELIPAD_TRACKER_STATUS_PERIOD_S=1``.
* Flags: ``--<field-with-dashes>``, added by :func:`add_settings_args`.

Field types handled: ``bool``, ``int``, ``float``, ``str``, ``X | None`` of those,
and ``tuple[X, ...]`` (comma-separated in the environment and on the command line).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

from schemas.keys import DEFAULT_VEHICLE

ENV_PREFIX = "HELIPAD_"
#: Environment variable naming a settings file (``--settings`` wins over it).
SETTINGS_FILE_ENV = "HELIPAD_SETTINGS"

_TRUE = frozenset({"1", "true", "yes", "on"})
_FALSE = frozenset({"0", "false", "no", "off"})
_SCALARS = (bool, int, float, str)

S = TypeVar("S")


@dataclass(frozen=True)
class ServiceSettings:
    """Settings every service has; a service's own settings subclass this.

    Attributes
    ----------
    vehicle : str
        The ``<vehicle>`` of ``helipad/<vehicle>/...`` keys (docs/architecture.md §2.1).
    log_level : str
        Python logging level name for the service's stderr log.
    status_period_s : float
        Seconds between two status log lines (counters); 0 disables them.
    """

    vehicle: str = DEFAULT_VEHICLE
    log_level: str = "INFO"
    status_period_s: float = 5.0

    def __post_init__(self) -> None:
        if not self.vehicle or "/" in self.vehicle or any(c in self.vehicle for c in "*$?#"):
            raise ValueError(f"vehicle: must be one non-empty key chunk, got {self.vehicle!r}")
        if self.status_period_s < 0:
            raise ValueError(f"status_period_s: must be >= 0, got {self.status_period_s}")


def add_settings_args(parser: argparse.ArgumentParser, settings_cls: type) -> None:
    """Add ``--settings FILE`` and one ``--<field>`` flag per field of ``settings_cls``.

    Flags default to "not given" (``argparse.SUPPRESS``) so a flag only overrides
    the lower layers when it is actually on the command line.
    """
    group = parser.add_argument_group("settings")
    group.add_argument(
        "--settings",
        default=None,
        metavar="FILE",
        help=f"settings file (yaml/json); replaces ${SETTINGS_FILE_ENV}",
    )
    for field, type_ in _field_types(settings_cls).items():
        flag = "--" + field.replace("_", "-")
        default = _default_of(settings_cls, field)
        help_text = f"(default {default!r}; env {ENV_PREFIX}{field.upper()})"
        if type_ is bool:
            group.add_argument(
                flag,
                dest=field,
                default=argparse.SUPPRESS,
                action=argparse.BooleanOptionalAction,
                help=help_text,
            )
        else:
            group.add_argument(
                flag, dest=field, default=argparse.SUPPRESS, metavar=_metavar(type_), help=help_text
            )


def settings_from_args(
    settings_cls: type[S],
    args: argparse.Namespace,
    *,
    service: str,
    env: Mapping[str, str] | None = None,
) -> S:
    """Resolve ``settings_cls`` from parsed flags (see :func:`add_settings_args`).

    Raises
    ------
    ValueError
        Naming the layer and the setting, for an unreadable file, an unknown key or
        a value of the wrong type.
    """
    flags = {f: getattr(args, f) for f in _field_types(settings_cls) if hasattr(args, f)}
    return resolve_settings(
        settings_cls,
        service=service,
        file=getattr(args, "settings", None),
        env=env,
        flags=flags,
    )


def resolve_settings(
    settings_cls: type[S],
    *,
    service: str,
    file: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
) -> S:
    """Fill ``settings_cls`` from defaults < file < ``HELIPAD_*`` env < flags.

    Parameters
    ----------
    settings_cls : type
        A dataclass (frozen, every field with a default).
    service : str
        The service name: selects the file section and ``HELIPAD_<SERVICE>_*``.
    file : path or None
        Settings file; when None, ``env["HELIPAD_SETTINGS"]`` is used if set.
    env : mapping or None
        Environment (default ``os.environ``).
    flags : mapping or None
        Field name -> value given on the command line (strings are parsed).

    Raises
    ------
    ValueError
        Naming the source (file path, variable or flag) and the field.
    """
    return explain_settings(settings_cls, service=service, file=file, env=env, flags=flags)[0]


def explain_settings(
    settings_cls: type[S],
    *,
    service: str,
    file: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
) -> tuple[S, dict[str, str]]:
    """:func:`resolve_settings`, and where each field's value came from.

    Returns
    -------
    (settings, sources)
        ``sources[field]`` is ``"default"``, ``"file PATH"``, ``"env $NAME"`` or
        ``"flag --name"`` (the layer that set it last).
    """
    if not dataclasses.is_dataclass(settings_cls):
        raise ValueError(f"settings_cls: {settings_cls!r} is not a dataclass")
    environ = os.environ if env is None else env
    types_ = _field_types(settings_cls)
    values: dict[str, Any] = {}
    sources = dict.fromkeys(types_, "default")

    path = file if file is not None else environ.get(SETTINGS_FILE_ENV) or None
    if path is not None:
        from_file = _from_file(Path(path), service, types_)
        values.update(from_file)
        sources.update(dict.fromkeys(from_file, f"file {path}"))

    service_prefix = f"{ENV_PREFIX}{service.upper().replace('-', '_')}_"
    for field, type_ in types_.items():
        for name in (ENV_PREFIX + field.upper(), service_prefix + field.upper()):
            if name in environ:
                values[field] = _coerce(environ[name], type_, f"${name}")
                sources[field] = f"env ${name}"

    for field, value in (flags or {}).items():
        flag = "--" + field.replace("_", "-")
        if field not in types_:
            raise ValueError(f"{flag}: unknown setting")
        values[field] = _coerce(value, types_[field], flag)
        sources[field] = f"flag {flag}"

    try:
        return settings_cls(**values), sources
    except ValueError:
        raise
    except TypeError as exc:
        raise ValueError(f"{settings_cls.__name__}: {exc}") from exc


def _from_file(path: Path, service: str, types_: Mapping[str, Any]) -> dict[str, Any]:
    source = str(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"settings file {source!r}: cannot read: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"settings file {source!r}: not valid YAML/JSON: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"settings file {source!r}: top level must be a mapping")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key == service:
            continue
        if key in types_:
            values[key] = _coerce(value, types_[key], f"{source}: {key}")
        elif not isinstance(value, dict):
            raise ValueError(f"settings file {source!r}: unknown setting {key!r}")
    section = data.get(service)
    if section is not None:
        if not isinstance(section, dict):
            raise ValueError(f"settings file {source!r}: section {service!r} must be a mapping")
        for key, value in section.items():
            if key not in types_:
                raise ValueError(f"settings file {source!r}: unknown setting {service}.{key}")
            values[key] = _coerce(value, types_[key], f"{source}: {service}.{key}")
    return values


def _field_types(settings_cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(settings_cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(settings_cls) if f.init}


def _default_of(settings_cls: type, field: str) -> Any:
    for f in dataclasses.fields(settings_cls):
        if f.name == field:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    return None


def _metavar(type_: Any) -> str:
    inner, _ = _unwrap_optional(type_)
    if typing.get_origin(inner) is tuple:
        return "A,B,..."
    return getattr(inner, "__name__", str(inner)).upper()


def _unwrap_optional(type_: Any) -> tuple[Any, bool]:
    if typing.get_origin(type_) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(type_) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return type_, False


def _coerce(value: Any, type_: Any, source: str) -> Any:
    """Convert ``value`` (a string from env/flags, or a YAML value) to ``type_``."""
    inner, optional = _unwrap_optional(type_)
    if optional and (value is None or (isinstance(value, str) and value.lower() in {"", "none"})):
        return None
    if typing.get_origin(inner) is tuple:
        args = typing.get_args(inner)
        if len(args) != 2 or args[1] is not Ellipsis or args[0] not in _SCALARS:
            raise ValueError(f"{source}: unsupported setting type {type_!r}")
        items = value.split(",") if isinstance(value, str) else value
        if not isinstance(items, list | tuple):
            raise ValueError(f"{source}: expected a list, got {value!r}")
        return tuple(
            _scalar(v.strip() if isinstance(v, str) else v, args[0], source) for v in items
        )
    if inner not in _SCALARS:
        raise ValueError(f"{source}: unsupported setting type {type_!r}")
    return _scalar(value, inner, source)


def _scalar(value: Any, type_: type, source: str) -> Any:
    if isinstance(value, str) and type_ is not str:
        text = value.strip().lower()
        if type_ is bool:
            if text in _TRUE:
                return True
            if text in _FALSE:
                return False
            raise ValueError(f"{source}: expected a boolean (true/false), got {value!r}")
        try:
            return type_(text)
        except ValueError:
            raise ValueError(f"{source}: expected {type_.__name__}, got {value!r}") from None
    # YAML values arrive typed: bool is not an int here, an int is a fine float.
    if type_ is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, type_) and not (type_ is int and isinstance(value, bool)):
        return value
    raise ValueError(f"{source}: expected {type_.__name__}, got {value!r}")
