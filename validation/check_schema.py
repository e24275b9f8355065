"""Every problem file in problems/ against docs/problem-file.schema.json, checked by an
independent validator (the jsonschema package, draft 2020-12), and files the schema must
refuse (a misspelt key, a wrong type, a value outside an enumeration) refused by it.

The schema is generated from the loader's types (`hexa-mpc schema`); a Rust test keeps the
committed file current. This check is that the generated schema says what the loader
reads: the files the loader accepts pass, and the mistakes it refuses fail.
"""

import copy
import json
import sys
import tomllib
from pathlib import Path

import jsonschema

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    schema = json.loads((ROOT / "docs" / "problem-file.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    files = sorted((ROOT / "problems").rglob("*.toml"))
    bad = 0
    for path in files:
        errors = list(validator.iter_errors(tomllib.loads(path.read_text())))
        for e in errors:
            print(f"check_schema: {path.name}: {'.'.join(map(str, e.path))}: {e.message}")
        bad += bool(errors)

    figure8 = tomllib.loads((ROOT / "problems" / "figure8.toml").read_text())
    mistakes = {
        "a misspelt top-level key": lambda f: f.update(controler={}),
        "a misspelt vehicle key": lambda f: f.setdefault("vehicle", {}).update(mass=4.0),
        "a string for a number": lambda f: f["sim"].update(duration="24"),
        "an unknown trajectory kind": lambda f: f["trajectory"].update(kind="lemniscate"),
        "an unknown solver": lambda f: f.setdefault("controller", {}).update(solver="qpoases"),
        "a two-vector wind": lambda f: f.setdefault("disturbance", {}).update(wind=[1.0, 2.0]),
        "an event with a misspelt key": lambda f: f.update(events=[{"at": 1.0, "rotor": 3}]),
        "an unknown sensor preset": lambda f: f.update(sensors={"preset": "vicon"}),
        "no [sim]": lambda f: f.pop("sim"),
    }
    missed = 0
    for what, change in mistakes.items():
        broken = copy.deepcopy(figure8)
        change(broken)
        if validator.is_valid(broken):
            print(f"check_schema: the schema accepts {what}")
            missed += 1
    print(
        f"check_schema: {len(files) - bad} of {len(files)} problem files valid; "
        f"{len(mistakes) - missed} of {len(mistakes)} mistakes refused"
    )
    return 1 if bad or missed or not files else 0


if __name__ == "__main__":
    sys.exit(main())
