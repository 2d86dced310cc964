"""Pad profiles from the command line: a built-in name or a YAML file.

A pad file is a flat YAML mapping of ``PadSpec`` fields (what ``save_pad``
writes and ``helipad pad learn`` produces). Every way it can be wrong gives
one ``PadFileError`` (a ``ValueError``) naming the file and the problem.
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from helipad.pad import PROFILES, PadSpec


class PadFileError(ValueError):
    """A pad name or file that cannot be turned into a ``PadSpec``."""


def load_pad(spec: str | os.PathLike[str]) -> PadSpec:
    """The pad named by ``spec``: a built-in profile name, else a YAML file path.

    Raises
    ------
    PadFileError
        Unknown name, missing or unreadable file, bad YAML, not a mapping,
        unknown or missing fields, or values no pad can have.
    """
    text = os.fspath(spec)
    if not text:
        raise PadFileError("pad must be a built-in profile name or a YAML file path, got ''")
    if text in PROFILES:
        return PROFILES[text]
    path = Path(text)
    if not path.exists():
        if path.suffix.lower() in (".yaml", ".yml") or os.sep in text:
            raise PadFileError(f"pad file not found: {text}")
        raise PadFileError(
            f"unknown pad {text!r}: not a built-in profile ({', '.join(sorted(PROFILES))}) "
            "nor an existing file"
        )
    try:
        raw = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PadFileError(f"cannot read pad file {text}: {exc}") from None
    try:
        data = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise PadFileError(f"bad YAML in pad file {text}: {exc}") from None
    if not isinstance(data, dict):
        kind = "empty" if data is None else type(data).__name__
        raise PadFileError(f"pad file {text} must hold a mapping of pad fields, got {kind}")
    try:
        return PadSpec.from_dict(data)
    except ValueError as exc:
        raise PadFileError(f"pad file {text}: {exc}") from None


def save_pad(pad: PadSpec, path: str | os.PathLike[str]) -> None:
    """Write ``pad`` as a YAML pad file that ``load_pad`` reads back unchanged.

    The file is written next to its destination and renamed into place, so
    a crash never leaves a half-written profile.
    """
    if not isinstance(pad, PadSpec):
        raise ValueError(f"pad must be a PadSpec, got {type(pad).__name__}")
    target = Path(path)
    header = (
        f"# helipad pad profile {pad.name!r}: metres and 0-255 grey levels.\n"
        f"# area_ratio = H area / inner-circle area = {pad.area_ratio:.4f}\n"
    )
    body = yaml.safe_dump(pad.to_dict(), sort_keys=False, default_flow_style=False)
    tmp = target.with_name(f".{target.name}.tmp")
    try:
        tmp.write_text(header + body, encoding="utf-8")
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise PadFileError(f"cannot write pad file {target}: {exc}") from None
