"""The metadata contract: model_meta.schema.json beside this file is the one definition of
`public/models/<id>.json`; export.py validates what it writes against it, and src/schema.ts runs the
same checks in the browser. The validator covers the JSON Schema keywords that file uses."""
import json
import re
from functools import lru_cache
from pathlib import Path

SCHEMA_PATH = Path(__file__).with_name("model_meta.schema.json")


class ContractError(ValueError):
    pass


@lru_cache(maxsize=1)
def meta_schema():
    return json.loads(SCHEMA_PATH.read_text())


_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
}


def schema_errors(value, schema, root=None, path="$"):
    """Every way `value` breaks `schema`, as 'path: what' strings (empty when it conforms)."""
    root = root or schema
    if "$ref" in schema:
        node = root
        for part in schema["$ref"].removeprefix("#/").split("/"):
            node = node[part]
        return schema_errors(value, node, root, path)
    if "type" in schema and not _TYPES[schema["type"]](value):
        return [f"{path}: must be of type {schema['type']}, got {type(value).__name__}"]
    errors = []
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{path}: must be one of {schema['enum']}, got {value!r}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            errors.append(f"{path}: must be >= {schema['minimum']}, got {value}")
        if "maximum" in schema and value > schema["maximum"]:
            errors.append(f"{path}: must be <= {schema['maximum']}, got {value}")
    if isinstance(value, str) and "pattern" in schema and not re.search(schema["pattern"], value):
        errors.append(f"{path}: {value!r} does not match {schema['pattern']}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            errors.append(f"{path}: needs at least {schema['minItems']} items, has {len(value)}")
        if len(value) > schema.get("maxItems", len(value)):
            errors.append(f"{path}: allows at most {schema['maxItems']} items, has {len(value)}")
        if "items" in schema:
            for i, item in enumerate(value):
                errors += schema_errors(item, schema["items"], root, f"{path}[{i}]")
    if isinstance(value, dict):
        errors += [f"{path}: missing required key {k!r}" for k in schema.get("required", []) if k not in value]
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                errors += schema_errors(value[key], sub, root, f"{path}.{key}")
    return errors


def validate_meta(meta, where="metadata"):
    """Raise ContractError naming every violation of model_meta.schema.json, plus the checks a
    schema cannot state: one limb length per joint, joint and class indices 0..n-1 in order."""
    errors = schema_errors(meta, meta_schema())
    if not errors:
        if len(meta["limb_lengths"]) != len(meta["joints"]):
            errors.append(f"$.limb_lengths: one entry per joint ({len(meta['joints'])}), got {len(meta['limb_lengths'])}")
        for key in ("joints", "classes"):
            if [e["index"] for e in meta[key]] != list(range(len(meta[key]))):
                errors.append(f"$.{key}: indices must be 0..{len(meta[key]) - 1} in order")
    if errors:
        raise ContractError(f"{where} breaks the metadata contract ({SCHEMA_PATH.name}):\n  " + "\n  ".join(errors))
    return meta
