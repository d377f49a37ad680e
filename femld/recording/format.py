"""The one compatibility check of stored runs: a recording (``.rrd``) or a checkpoint
(``.npz``) written by a newer femld, or in a newer layout than this femld reads, is refused
with a message that names the file, the version and the fix."""

from __future__ import annotations

import re

from .._version import __version__

__all__ = ["version_tuple", "check_compatible"]


def version_tuple(v: str) -> tuple[int, ...]:
    """Numeric release part of a version string (``"0.1.0rc1"`` -> ``(0, 1, 0)``)."""
    m = re.match(r"\s*v?(\d+(?:\.\d+)*)", str(v))
    if not m:
        return (0,)
    parts = [int(p) for p in m.group(1).split(".")]
    while len(parts) > 1 and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


def check_compatible(
    version: str, fmt: int, max_fmt: int, *, newer: str, layout: str, error: type[Exception]
) -> None:
    """Raise ``error`` when ``version`` is newer than this femld or ``fmt > max_fmt``.

    ``newer`` is the message for a newer writer and ``layout`` the one for a newer layout;
    in both, ``{version}``, ``{fmt}``, ``{max_fmt}`` and ``{this}`` (this femld's version) are
    replaced by their values (plain replacement, so braces in a file name are harmless)."""

    def fill(text: str) -> str:
        for k, v in (("version", version), ("fmt", fmt), ("max_fmt", max_fmt)):
            text = text.replace("{" + k + "}", str(v))
        return text.replace("{this}", __version__)

    if version_tuple(version) > version_tuple(__version__):
        raise error(fill(newer))
    if fmt > max_fmt:
        raise error(fill(layout))
