"""Reading YAML input files safely: no object-constructing tags, no duplicate keys.

Shared by the scenario loader and the controller's gains files, so both refuse the same
inputs with the same words.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


class YamlFileError(ValueError):
    """A YAML file that cannot be read. ``problem`` is one line, without the path."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path, self.problem = str(path), problem
        super().__init__(f"{self.path}: {problem}")


# libyaml's C parser where PyYAML was built with it (the wheels are), else the pure-Python
# one: the same safe constructors either way, the C scanner and parser about 4x faster on
# 100,000 targets (issue 15).
_SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_SafeLoader):
    """The safe loader that refuses duplicate mapping keys instead of keeping the last."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file with the safe, duplicate-refusing loader.

    Raises:
        YamlFileError: a missing or unreadable file, malformed YAML (with line and column).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise YamlFileError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise YamlFileError(path, f"cannot read file ({err.__class__.__name__})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise YamlFileError(path, f"malformed YAML{where}: {problem}") from None
    except ValueError as err:  # PyYAML's own int(): more than sys.get_int_max_str_digits() digits
        raise YamlFileError(path, f"malformed YAML: {_one_line(str(err))}") from None
    except RecursionError:  # thousands of nested brackets exhaust the parser's stack
        raise YamlFileError(path, "malformed YAML: exceeded maximum nesting depth") from None
    except TypeError as err:  # a list or mapping as a mapping key (the duplicate check hashes keys)
        raise YamlFileError(path, f"malformed YAML: {_one_line(str(err))}") from None


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")
