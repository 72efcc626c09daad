"""Strict YAML: the parser of the files a user writes (scenarios, object specs).

`load_yaml` reads YAML as yaml.safe_load does, but refuses a key given twice in one mapping
(PyYAML keeps the last: a second `target:` further down a file would silently win), and turns
every way text can fail to parse into one YamlError line. `short_repr` quotes a value a user
wrote in such a line.
"""

import reprlib

import yaml

_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlong, _REPR.maxlist, _REPR.maxdict = 60, 60, 40, 6, 4


class YamlError(ValueError):
    """Text that is not valid YAML (or gives a key twice in one mapping); the message is one
    line, "not valid YAML: ...", for the caller to prefix with the file's name."""


def short_repr(value) -> str:
    """repr of a value a user wrote, cut short (a message stays one readable line)."""
    return _REPR.repr(value)


class UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping, naming both lines."""

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"key {key!r} is given twice (lines {seen[key]} and {line})",
                        key_node.start_mark,
                    )
                seen[key] = line
            except TypeError:  # an unhashable key: the schema checks refuse it later
                continue
        return super().construct_mapping(node, deep)


def load_yaml(text: str):
    """The data of YAML `text` (None for an empty one); raises YamlError."""
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise YamlError(f"not valid YAML: {' '.join(str(e).split())}") from None
    except (ValueError, RecursionError) as e:  # a 5000-digit number, lists nested 1000 deep
        raise YamlError(
            f"not valid YAML: {type(e).__name__}: {' '.join(str(e).split())[:200]}"
        ) from None
