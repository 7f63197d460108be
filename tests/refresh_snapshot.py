"""The committed JSON-schema snapshot of every wire type: tests/data/schema_snapshot.json.

`tests/test_schemas.py` fails when the code and the snapshot differ, so every wire change shows up as a diff.
After a deliberate schema change, refresh it from the repository root and commit it with the change:

    .venv/bin/python -m tests.refresh_snapshot
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import msgspec

from schemas import WIRE_TYPES

SNAPSHOT = Path(__file__).resolve().parent / "data" / "schema_snapshot.json"


def snapshot_text() -> str:
    refs, components = msgspec.json.schema_components(WIRE_TYPES)
    doc = {"wire_types": list(refs), "$defs": components}
    return json.dumps(doc, indent=2, sort_keys=True) + "\n"


def main() -> int:
    SNAPSHOT.parent.mkdir(parents=True, exist_ok=True)
    SNAPSHOT.write_text(snapshot_text())
    print(f"wrote {SNAPSHOT}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
