"""The one YAML loader of the package: PyYAML's safe loader, reading numbers as people write
them.

PyYAML resolves plain scalars by YAML 1.1, whose floats need a dot and a signed exponent
(``1.0e+12``): ``1e12``, ``2e2``, ``-3E-4``, ``1.5e3`` and ``.5e3`` come back as
strings, so a number field refused them (``expected a number, got '1e12'``). YAML 1.2
(and pydrake's ``yaml_load_typed``, Python, JSON) reads them as floats. `NumberLoader`
adds the YAML 1.2 float forms with an exponent to the safe loader; everything else
resolves as before (``1.0e+12``, ``1_000``, ``.inf``, ``true``; a quoted ``'1e12'`` is a
string). Every place that reads YAML written by a user goes through `load_yaml`: scenario
files, ``--set KEY=VALUE``, tune's ``--space`` files, block specs given as flow mappings
(``'{name: fsmc, params: {kp: 1e3}}'``) or files, fuzzy rule bases (docs/extending.md
"Numbers in YAML"). `dump_flow_yaml` writes a block spec back so that `load_yaml` reads
it equal (a string such as ``'1e3'`` quoted).
"""

from __future__ import annotations

import re
from collections.abc import Collection

import yaml

FLOAT_TAG = "tag:yaml.org,2002:float"
STR_TAG = "tag:yaml.org,2002:str"
# YAML 1.2 core-schema floats with an exponent, the forms YAML 1.1 leaves as strings:
# 1e12, 2E2, -3e-4, +1.5e3, 1.e5, .5e3 (an optional sign, digits with an optional dot or a
# dot and digits, e or E, an optional sign, digits).
EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$")


class NumberLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that also reads YAML 1.2 floats with an exponent as floats."""


NumberLoader.add_implicit_resolver(FLOAT_TAG, EXPONENT_FLOAT, list("-+0123456789."))


class NumberDumper(yaml.SafeDumper):
    """`yaml.SafeDumper` that quotes a string `NumberLoader` would read as a number
    (``'1e3'``), so that what it writes reads back the same."""


NumberDumper.add_implicit_resolver(FLOAT_TAG, EXPONENT_FLOAT, list("-+0123456789."))


def dump_flow_yaml(data: object) -> str:
    """`data` as one line of YAML flow style that `load_yaml` reads back equal
    (a block spec: ``{name: fsmc, params: {kp: 1000.0}, label: '1e3'}``).

    Args:
        data: plain mappings, lists, strings, numbers, booleans.
    """
    text = yaml.dump(
        data, Dumper=NumberDumper, default_flow_style=True, sort_keys=False, width=10**6
    )
    return text.strip()


def _yaml11_typed(value: str) -> bool:
    """Whether YAML 1.1 (`yaml.SafeLoader`) reads the plain scalar `value` as other than text."""
    resolvers = yaml.SafeLoader.yaml_implicit_resolvers.get(value[:1], [])
    return any(regexp.match(value) for _, regexp in resolvers)


def _keep_text(node: yaml.Node, path: str, text_paths: Collection[str]) -> None:
    """Retag as strings the plain scalars at `text_paths` that YAML 1.1 reads as strings."""
    if isinstance(node, yaml.ScalarNode):
        if path in text_paths and node.tag == FLOAT_TAG and not _yaml11_typed(node.value):
            node.tag = STR_TAG
    elif isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode):
                _keep_text(value, f"{path}.{key.value}" if path else str(key.value), text_paths)


def load_yaml(text: str, text_paths: Collection[str] = ()) -> object:
    """Parse YAML `text` like `yaml.safe_load`, with ``1e12``-style numbers as floats.

    A field that holds text (a block's name or label, a scenario's name) keeps what YAML
    1.1 gives: list its dotted path in `text_paths` and ``label: 1e3`` stays the string
    ``'1e3'`` (docs/extending.md "Numbers in YAML").

    Raises `yaml.YAMLError` as `yaml.safe_load` does.

    Args:
        text: the YAML document (a scenario, a ``--set`` value, a space file, ...).
        text_paths: dotted paths of the mappings' text fields (``controller.name``); ""
            is the document itself (a ``--set`` value for a text field).
    """
    loader = NumberLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if text_paths:
            _keep_text(node, "", text_paths)
        return loader.construct_document(node)
    finally:
        loader.dispose()
