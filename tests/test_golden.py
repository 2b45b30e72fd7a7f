"""Every documented output is unchanged, bit for bit, against digests recorded before a change.

``scripts/golden_digests.py --write`` recorded ``tests/data/golden_digests.json`` on the code
whose results are the reference (the versions it ran on are stored beside the digests); this
test reruns each case (``fesmj run`` on both backends and every controller, ``fesmj compare`` on
every scenario, ``fesmj sweep`` with a seed, a ``fesmj render`` still) and compares the CSV,
metrics and image digests.

The digests hold only on the versions they were recorded or verified with; those of ``fesmj
compare`` (``golden.KERNEL_DEPENDENT``: its adaptive reference takes BLAS dot products) only
under the OpenBLAS kernel they were recorded under (``golden.RECORDED_BLAS_CORE``), every other
case's under any kernel. On other conditions the digest check skips, unless
``FESMJ_REQUIRE_GOLDEN=1`` (``.ci/run`` sets it for its runs on the pinned versions of
``.ci/constraints.txt``, with ``OPENBLAS_CORETYPE`` asking for a kernel), which makes a
version or kernel mismatch or a missing OpenGL a failure. The same run is then held to the
version-tolerant golden (``golden_metrics.json``: every number of the case's metrics within
``METRICS_RTOL``), which never skips.
"""

import importlib.util
import json
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("golden_digests", ROOT / "scripts" / "golden_digests.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)
STORED = json.loads(golden.GOLDEN.read_text())
STORED_NUMBERS = json.loads(golden.GOLDEN_METRICS.read_text())
REQUIRE = os.environ.get("FESMJ_REQUIRE_GOLDEN") == "1"


def _skip_or_fail(reason: str):
  if REQUIRE:
    pytest.fail(f"FESMJ_REQUIRE_GOLDEN=1 but {reason}")
  pytest.skip(reason)


def test_every_case_has_a_recorded_digest_and_numbers():
  cases = sorted(golden.CASES)
  assert cases == sorted(k for k in STORED if not k.startswith("_"))
  assert cases == sorted(k for k in STORED_NUMBERS if not k.startswith("_"))
  # Every case but the still frame has numbers to hold on any versions.
  assert all(STORED_NUMBERS[c] for c in cases if not c.startswith("render")), cases


def test_metric_differences_catch_a_change_beyond_the_tolerance():
  stored = {"a": 31.715638892638736, "b": 0.0}
  near = {"a": stored["a"] * (1 + golden.METRICS_RTOL / 10), "b": golden.METRICS_ATOL / 10}
  assert golden.metric_differences(near, stored) == []
  far = {"a": stored["a"] * (1 + golden.METRICS_RTOL * 10), "b": 0.0}
  assert [p.split(":")[0] for p in golden.metric_differences(far, stored)] == ["a"]
  assert golden.metric_differences({"a": stored["a"]}, stored) == ["b: stored 0.0, not computed"]
  nan = {"a": float("nan"), "b": 0.0}
  assert [p.split(":")[0] for p in golden.metric_differences(nan, stored)] == ["a"]


@pytest.mark.parametrize("case", sorted(golden.CASES))
def test_outputs_match_recorded_digests(case):
  if case.startswith("render"):
    from fesmj.errors import GLUnavailable
    from fesmj.render import check_gl
    try:
      check_gl()
    except GLUnavailable as err:
      _skip_or_fail(f"needs offscreen OpenGL: {err}")
  digests, numbers = golden.case_results(case)
  # The version-tolerant golden first: it holds on any versions.
  assert golden.metric_differences(numbers, STORED_NUMBERS[case]) == []
  versions = [golden.conditions(case, v) for v in golden.verified_versions(STORED)]
  here = golden.conditions(case, golden.current_versions())
  if here not in versions:
    _skip_or_fail(f"{case}'s digests hold for {versions}"
                  + (f" (OpenBLAS's kernel: OPENBLAS_CORETYPE={golden.RECORDED_BLAS_CORE})"
                     if case in golden.KERNEL_DEPENDENT else "") + f", this is {here}")
  assert digests == STORED[case]


def test_only_the_adaptive_references_digests_depend_on_the_blas_kernel():
  assert set(golden.KERNEL_DEPENDENT) <= set(golden.CASES)
  assert all(c.startswith("compare-") for c in golden.KERNEL_DEPENDENT)
  versions = {"mujoco": "m", "numpy": "n", "scipy": "s", "openblas_core": "Zen"}
  assert "openblas_core" not in golden.conditions("run-gait-mujoco", versions)
  assert golden.conditions("compare-ramp", versions)["openblas_core"] == "Zen"


def test_the_digests_name_the_blas_kernel_they_hold_under_and_it_is_read():
  """The kernel is part of the conditions (gait's last bits move with it), and this process's
  kernel is read (OpenBLAS answers on Linux, where CI runs)."""
  for versions in golden.verified_versions(STORED):
    assert versions["openblas_core"] == golden.RECORDED_BLAS_CORE, versions
  core = golden.blas_core()
  assert core == golden.current_versions()["openblas_core"]
  if sys.platform.startswith("linux"):  # read from /proc/self/maps: elsewhere "unknown"
    assert core != "unknown"
  if os.environ.get("OPENBLAS_CORETYPE", "").lower() == golden.RECORDED_BLAS_CORE.lower():
    assert core == golden.RECORDED_BLAS_CORE, core  # asked for (as .ci/run does): what runs
