"""Range checks of the frozen ``XConfig`` dataclasses, named by their command-line flags.

Every number in a config must be finite and, unless the config lists it in ``SIGNED``, at least
zero; names in ``POSITIVE`` must be above zero and names in ``SHARES`` within [0, 1]. A config
calls :func:`check_config` from ``__post_init__``, so a bad value never reaches a stage.
"""

from __future__ import annotations

import math
from dataclasses import fields, is_dataclass
from numbers import Real

from siam.errors import ConfigError


def flag(name: str) -> str:
    """The command-line flag of config field ``name``."""
    return "--" + name.replace("_", "-")


def _number_problem(name: str, value, cfg) -> str | None:
    if not math.isfinite(value):
        return f"{flag(name)}: expected a finite number, got {value}"
    if name in getattr(cfg, "POSITIVE", ()) and not value > 0:
        return f"{flag(name)}: expected a number > 0, got {value}"
    if name in getattr(cfg, "SHARES", ()) and not 0 <= value <= 1:
        return f"{flag(name)}: expected a share in [0, 1], got {value}"
    if name not in getattr(cfg, "SIGNED", ()) and value < 0:
        return f"{flag(name)}: expected a number >= 0, got {value}"
    return None


def config_problems(cfg) -> list[str]:
    """What is wrong with the numbers of ``cfg`` (nested configs check themselves)."""
    problems = []
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if is_dataclass(value) or isinstance(value, bool) or value is None:
            continue
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, Real) and not isinstance(v, bool):
                problem = _number_problem(f.name, v, cfg)
                if problem:
                    problems.append(problem)
                    break
    return problems


def check_config(cfg, extra: list[str] | None = None) -> None:
    """Raise one error listing every problem of ``cfg`` (and the caller's ``extra`` ones).

    Raises:
        ConfigError: a number is not finite or out of its range.
    """
    problems = config_problems(cfg) + list(extra or [])
    if problems:
        raise ConfigError(type(cfg), problems)
