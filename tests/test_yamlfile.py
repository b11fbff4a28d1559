"""core.yamlfile: the C parser (libyaml) and the pure-Python one read alike and refuse alike."""

from pathlib import Path

import pytest
import yaml

import core.yamlfile as yamlfile

REPO = Path(__file__).resolve().parents[1]


class _PythonUniqueKeyLoader(yaml.SafeLoader):
    """The pure-Python parser with core.yamlfile's duplicate-key constructor."""


_PythonUniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, yamlfile._construct_mapping)


def test_the_c_parser_is_used_where_pyyaml_has_libyaml():
    assert issubclass(yamlfile._UniqueKeyLoader, yaml.CSafeLoader) == yaml.__with_libyaml__


@pytest.mark.parametrize("path", sorted((REPO / "scenarios").glob("*.yaml")) + [REPO / "controllers" / "gains.yaml"],
                         ids=lambda p: p.name)
def test_the_shipped_files_read_the_same_with_either_parser(path):
    assert yamlfile.read_yaml(path) == yaml.load(path.read_text(), Loader=_PythonUniqueKeyLoader)


@pytest.mark.parametrize("text", ["a: 1\na: 2\n", "t: {x: 1, x: 2}\n"])
def test_duplicate_keys_are_refused_with_the_line(tmp_path, text):
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    with pytest.raises(yamlfile.YamlFileError, match=r"malformed YAML at line \d+, column \d+: duplicate key 'x'|"
                                                     r"malformed YAML at line 2, column 1: duplicate key 'a'"):
        yamlfile.read_yaml(path)
