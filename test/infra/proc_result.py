"""The RESULT line a test peer process prints (test/infra/nodes/*.py): its last ``RESULT {json}`` line."""
from __future__ import annotations

import json


def result_of(proc) -> dict:
    for line in reversed(proc.log_text().splitlines()):
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    raise AssertionError(f"{proc.name} printed no RESULT line:\n{proc.log_text()[-3000:]}")
