#!/usr/bin/python3
"""Validates JSON files against a JSON Schema with Debian's python3-jsonschema.

    validate_json.py SCHEMA FILE...

Prints one line per violation, "<file>: <JSON pointer>: <message>", and exits 1 when there is
any (2 when the schema itself is invalid or a file is not JSON).
"""
import json
import sys

import jsonschema


def main(argv):
    if len(argv) < 3:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    with open(argv[1], encoding="utf-8") as f:
        schema = json.load(f)
    cls = jsonschema.validators.validator_for(schema)
    try:
        cls.check_schema(schema)
    except jsonschema.exceptions.SchemaError as e:
        print(f"{argv[1]}: invalid schema: {e.message}", file=sys.stderr)
        return 2
    validator = cls(schema)
    bad = 0
    for name in argv[2:]:
        try:
            with open(name, encoding="utf-8") as f:
                doc = json.load(f)
        except (OSError, ValueError) as e:
            print(f"{name}: {e}")
            return 2
        for err in sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path)):
            pointer = "".join("/" + str(p) for p in err.absolute_path)
            print(f"{name}: {pointer or '/'}: {err.message}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
