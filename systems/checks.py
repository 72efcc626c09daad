"""One clear line for a config value a system cannot use.

Every config dataclass of the project (SegmenterConfig, RegistrationConfig, PlannerConfig, ...)
has a `check_*` function that raises ConfigError naming the field relative to the dataclass;
the scenario checks (diagrams/scenario_checks.py) prefix the path the dataclass has in the
Scenario, so a bad value in a scenario file reads, for example,

    bad.yaml: field 'planner.config.bbox_cost' is 'cheap'; allowed values: area, removals
"""

import math


class ConfigError(ValueError):
    """A config field with a value that cannot be used. `field` is its dotted path."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"field '{field}' {message}")

    def within(self, prefix: str) -> "ConfigError":
        """The same error with the field's path prefixed (the config nested at `prefix`)."""
        return ConfigError(f"{prefix}.{self.field}" if prefix else self.field, self.message)


def require(ok: bool, field: str, value, allowed: str) -> None:
    """Raises ConfigError "field 'f' is <value>; allowed: <allowed>" unless ok."""
    if not ok:
        raise ConfigError(field, f"is {value!r}; allowed: {allowed}")


def choice(cfg, field: str, allowed) -> None:
    value = getattr(cfg, field)
    if value not in allowed:
        raise ConfigError(field, f"is {value!r}; allowed values: {', '.join(map(str, allowed))}")


def at_least(cfg, fields, low: float, strict: bool = False) -> None:
    """Each of `fields` (names) is a finite number >= low (> low with strict)."""
    for f in fields:
        v = getattr(cfg, f)
        ok = isinstance(v, (int, float)) and math.isfinite(v) and (v > low if strict else v >= low)
        require(ok, f, v, f"a number {'>' if strict else '>='} {low}")


def in_range(cfg, field: str, low: float, high: float) -> None:
    v = getattr(cfg, field)
    require(isinstance(v, (int, float)) and low <= v <= high, field, v, f"{low} .. {high}")


def length(cfg, field: str, n: int) -> None:
    v = getattr(cfg, field)
    require(len(v) == n and all(math.isfinite(x) for x in v), field, v, f"{n} finite numbers")
