"""Every documented output is unchanged, bit for bit, against digests recorded before a change.

``scripts/golden_digests.py --write`` recorded ``tests/data/golden_digests.json`` on the code
whose results are the reference (the versions it ran on are stored beside the digests); this
test reruns each case (``fesmj run`` on both backends and every controller, ``fesmj compare`` on
every scenario, ``fesmj sweep`` with a seed, a ``fesmj render`` still) and compares the CSV,
metrics and image digests.
"""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("golden_digests", ROOT / "scripts" / "golden_digests.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)
STORED = json.loads(golden.GOLDEN.read_text())


def test_every_case_has_a_recorded_digest():
  assert sorted(golden.CASES) == sorted(k for k in STORED if not k.startswith("_"))


@pytest.mark.parametrize("case", sorted(golden.CASES))
def test_outputs_match_recorded_digests(case):
  versions = golden.verified_versions(STORED)
  if golden.current_versions() not in versions:
    pytest.skip(f"digests hold for {versions}, this is {golden.current_versions()}")
  if case.startswith("render"):
    from fesmj.errors import GLUnavailable
    from fesmj.render import check_gl
    try:
      check_gl()
    except GLUnavailable as err:
      pytest.skip(f"needs offscreen OpenGL: {err}")
  assert golden.case_digests(case) == STORED[case]
