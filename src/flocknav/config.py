"""TOML configuration files that map one to one onto command options.

A config file is a flat TOML table whose keys are the option names with
underscores (``k_alpha = 10``, ``max_steps = 1000``). Unknown keys and
values of the wrong type are errors, never ignored.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def load_config(path: Path, types: Mapping[str, type]) -> dict[str, Any]:
    """Read ``path`` and check every key against ``types`` (name -> int, float, str, bool).

    Raises ``ValueError`` with one line naming the file and the problem.
    """
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"config: cannot read {str(path)!r}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config: {str(path)!r} is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(types))
    if unknown:
        raise ValueError(
            f"config: unknown key {unknown[0]!r} in {str(path)!r}; allowed keys: "
            + ", ".join(sorted(types))
        )
    for key, value in data.items():
        want = types[key]
        ok = isinstance(value, want) and not (want is not bool and isinstance(value, bool))
        if want is float:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok:
            raise ValueError(
                f"config: {key} = {value!r} in {str(path)!r}, must be of type {want.__name__}"
            )
        if want is float:
            data[key] = float(value)
    return data
