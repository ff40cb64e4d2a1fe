"""test/conftest.py puts only the top-level test areas on sys.path; this makes the ecu helpers (ecu_*.py)
importable for the tests of this sub-directory."""
import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
