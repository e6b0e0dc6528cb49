"""The one YAML loader of scenario text (files and ``--set`` values): safe, refuses
duplicate keys, and reads YAML 1.2 floats.

PyYAML implements YAML 1.1, where ``1e-9`` and ``1e+308`` (no dot) are strings, so a
scenario saying ``cell: 1e-3`` was refused as "expected a number". YAML 1.2 (what
editors and most other tools read) makes them floats; so does this loader.
"""

from __future__ import annotations

import re

import yaml


class StrictLoader(yaml.SafeLoader):
    """Safe YAML loading that also refuses duplicate keys (safe_load keeps the last silently)."""


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


# YAML 1.2 core schema floats (adds 1e-9, 1E5, .5e3 to YAML 1.1's forms).
_FLOAT_1_2 = re.compile(r"""^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$
                            |^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$""", re.X)
StrictLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
for _first in list("-+0123456789."):
    StrictLoader.yaml_implicit_resolvers[_first] = [
        (tag, rx) for tag, rx in StrictLoader.yaml_implicit_resolvers.get(_first, []) if tag != "tag:yaml.org,2002:float"
    ]
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789."))
