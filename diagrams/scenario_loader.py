"""Reading a scenario: YAML text, a file or a parsed mapping, with `--set` overrides, into a
checked Scenario. The text is parsed strictly (models/strict_yaml.py), the raw mapping checked
field by field against the schema (diagrams/scenario.py; a plug-in's config mapping against
its config_type, diagrams/plugins.py), Drake's `yaml_load_typed` builds the dataclasses, and
`validate_scenario` (diagrams/scenario_checks.py) checks what they mean."""

import logging
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from pile_retrieval.diagrams.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    check_raw,
    expand_camera_noise,
    plugin_config_types,
    promote_ints,
    resolve_object_paths,
    resolve_plugin_names,
)
from pile_retrieval.diagrams.scenario_checks import validate_scenario
from pile_retrieval.models.strict_yaml import YamlError, load_yaml

LOG = logging.getLogger(__name__)


def scenario_from_raw(raw, filename: str = "<string>") -> Scenario:
    """Checks and builds a Scenario from a parsed YAML mapping; errors are ScenarioError
    ('<filename>: ...')."""
    if raw is None:
        raw = {}
    try:
        raw = expand_camera_noise(resolve_plugin_names(raw, filename))
        plugin_types = plugin_config_types(raw)
        check_raw(raw, Scenario, "", plugin_types)
        raw = resolve_object_paths(raw, filename)
        raw, plugin_configs = _plugin_configs(
            promote_ints(raw, Scenario, "", plugin_types), plugin_types
        )
        data = yaml.safe_dump(raw, sort_keys=False)
        scenario = yaml_load_typed(schema=Scenario, data=data, allow_schema_with_no_yaml=True)
        for path, value in plugin_configs.items():
            tp = plugin_types[path]
            cfg = yaml_load_typed(
                schema=tp, data=yaml.safe_dump(value), allow_schema_with_no_yaml=True
            )
            _set_field(scenario, path, cfg)
        for message in validate_scenario(scenario):
            LOG.warning(f"warning: {filename}: {message}")
    except ScenarioError as e:
        raise ScenarioError(f"{filename}: {e}") from None
    except RuntimeError as e:  # yaml_load_typed's own complaint, should the checks miss one
        raise ScenarioError(f"{filename}: {str(e).splitlines()[0]}") from None
    return scenario


def _plugin_configs(raw: dict, plugin_types: dict) -> tuple:
    """(raw without the config mappings at plugin_types' paths, {path: that mapping, {} where
    the raw mapping has none})."""
    out, configs = dict(raw), {}
    for path in plugin_types:
        top, _, key = path.partition(".")
        if key:
            spec = dict(out.get(top) or {})
            configs[path] = spec.pop(key, {})
            out[top] = spec
        else:
            configs[path] = out.pop(top, {})
    return out, configs


def _set_field(scenario: Scenario, path: str, value) -> None:
    """Sets the field at the dotted `path` of `scenario` to `value`."""
    *parents, last = path.split(".")
    node = scenario
    for name in parents:
        node = getattr(node, name)
    setattr(node, last, value)


def load_scenario_text(text: str, filename: str = "<string>", overrides=()) -> Scenario:
    """Parses, overrides (see apply_overrides) and validates a scenario."""
    try:
        raw = load_yaml(text)
    except YamlError as e:
        raise ScenarioError(f"{filename}: {e}") from None
    if overrides:
        if raw is not None and not isinstance(raw, dict):
            raise ScenarioError(f"{filename}: the top level must be a mapping")
        try:
            raw = apply_overrides(expand_camera_noise(raw or {}), overrides)
        except ScenarioError as e:
            raise ScenarioError(f"{filename}: {e}") from None
    return scenario_from_raw(raw, filename)


def load_scenario(path: "str | Path", overrides=()) -> Scenario:
    """Loads models/scenarios/*.yaml (or any path) into a validated Scenario."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read the scenario file ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"{path}: not UTF-8 text (byte 0x{e.object[e.start]:02x} at offset "
            f"{e.start}); save the scenario as UTF-8"
        ) from None
    return load_scenario_text(text, str(path), overrides)
