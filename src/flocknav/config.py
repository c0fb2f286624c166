"""TOML configuration files that map one to one onto command options.

A config file is a flat TOML table whose keys are the option names with
underscores (``k_alpha = 10``, ``max_steps = 1000``). Unknown keys and
values of the wrong type are errors, never ignored.
"""

from __future__ import annotations

import math
import re
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

# A configuration is a few lines; anything larger is not one.
MAX_CONFIG_BYTES = 1 << 20


def read_toml(path: str | Path, option: str = "config") -> dict[str, Any]:
    """The TOML table in the regular file ``path`` (at most 1 MiB of UTF-8).

    Devices, FIFOs and folders are refused before they are opened for
    reading (a FIFO would block, ``/dev/zero`` never ends). Raises
    ``ValueError`` with one line naming ``option``, the file and the problem.
    """
    import os
    import stat

    name = repr(str(path))
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{option}: {name} is not a regular file")
        if info.st_size > MAX_CONFIG_BYTES:
            raise ValueError(
                f"{option}: {name} has {info.st_size} bytes, more than the "
                f"{MAX_CONFIG_BYTES} a config may have"
            )
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"{option}: cannot read {name}: {exc.strerror or exc}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ValueError(f"{option}: {name} is larger than {MAX_CONFIG_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{option}: {name} is not a UTF-8 text file (byte {exc.start} is "
            f"0x{raw[exc.start]:02x}); a config is a TOML text file"
        ) from None

    def number(literal: str) -> float:  # 1e400 is refused as on the command line
        value = float(literal)
        if math.isinf(value) and "inf" not in literal:
            line = _line_of(text, literal)
            raise ValueError(
                f"{option}: {name} line {line}: got {literal}, must be a number at most "
                f"{sys.float_info.max:.4g} in magnitude (it would read as inf; write inf for "
                "infinity)"
            )
        return value

    try:
        return tomllib.loads(text, parse_float=number)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{option}: {name} is not valid TOML: {exc}") from None


def _line_of(text: str, literal: str) -> int:
    """The first line holding the number ``literal`` as a value of its own (not in a
    comment, not inside another number); 1 if none is found."""
    token = re.compile(r"(?<![\w.+-])" + re.escape(literal) + r"(?![\w.])")
    for number, line in enumerate(text.splitlines(), start=1):
        if token.search(line.split("#", 1)[0]):
            return number
    return 1


def load_config(path: Path, types: Mapping[str, type]) -> dict[str, Any]:
    """Read ``path`` and check every key against ``types`` (name -> int, float, str, bool).

    Raises ``ValueError`` with one line naming the file and the problem.
    """
    data = read_toml(path)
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
