"""The configuration files that ship with myoarm, by name: `--arm miyabe1997`, `--env B`,
`--motion servo-demo`, `--hardware xm430-pair` (package data in myoarm.configs).

A value names a built-in file when it is one of that kind's names (or `KIND/NAME`, the form
`myoarm configs` lists) and is not the path of an existing file; anything else is a path. So
`--env B` is always the built-in environment and `./B` a file called B.
"""

from __future__ import annotations

import os
from functools import cache
from importlib import resources
from pathlib import Path

from myoarm.host.errors import ConfigError

KINDS = ("arm", "env", "motion", "hardware")
OPTION = {"arm": "--arm", "env": "--env", "motion": "--motion", "hardware": "--hardware"}
_WHAT = {"arm": "arm", "env": "environment", "motion": "motion", "hardware": "hardware file"}

# A plain folder inside the installed package (a clone's configs/ in an editable install).
CONFIG_DIR = Path(str(resources.files("myoarm.configs")))


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"unknown kind of configuration {kind!r}: expected one of {KINDS}")


def builtin_names(kind: str) -> list[str]:
    """The built-in files of `kind`, by name (file stem), sorted."""
    _check_kind(kind)
    return list(_names(kind))


@cache
def _names(kind: str) -> tuple[str, ...]:
    # package data: listed once per process, not at every option that names a config
    return tuple(sorted(p.stem for p in (CONFIG_DIR / kind).glob("*.toml")))


def builtin_file(kind: str, name: str) -> Path:
    """The path of built-in `name` of `kind`; ConfigError listing the names when unknown."""
    _check_kind(kind)
    if name not in builtin_names(kind):
        raise ConfigError(None, OPTION[kind],
                          f"a built-in {_WHAT[kind]} ({', '.join(builtin_names(kind))}) "
                          "or a path to a TOML file", repr(name))
    return CONFIG_DIR / kind / f"{name}.toml"


def builtin_name(kind: str, value: str | os.PathLike[str]) -> str | None:
    """The built-in name `value` stands for (see the module docstring), or None."""
    _check_kind(kind)
    if not isinstance(value, str):
        return None
    name = value.removeprefix(f"{kind}/")
    if name not in _names(kind) or "/" in name:
        return None
    # a bare name is always the built-in; KIND/NAME only when no such file exists
    return name if name == value or not Path(value).exists() else None


def resolve(kind: str, value: str | os.PathLike[str]) -> Path:
    """The file `value` stands for: a built-in one of `kind` by name, else `value` as a path.
    A bare word that is neither a built-in name nor an existing file is refused with the names;
    a missing path is left to the loader, which names it."""
    name = builtin_name(kind, value)
    if name is not None:
        return builtin_file(kind, name)
    path = Path(value)
    if isinstance(value, str) and not path.exists() and os.sep not in value \
            and not value.endswith(".toml"):
        builtin_file(kind, value)  # raises: a typo of a name is likelier than a missing file
    return path


def catalog() -> dict[str, list[str]]:
    """Every built-in file: kind → names."""
    return {kind: builtin_names(kind) for kind in KINDS}
