"""Input checks shared by the configuration dataclasses (no heavy imports: the command line uses them)."""

from __future__ import annotations


def require_ints(prefix: str, config, lows: dict[str, int]) -> None:
    """Raise ValueError naming `prefix.field` unless each field is an int (not a bool) >= its lower bound."""
    for name, low in lows.items():
        value = getattr(config, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ValueError(f"{prefix}.{name} must be an integer >= {low}, got {value!r}")
