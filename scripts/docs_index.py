"""Writes docs/index.md and the navigation line that opens every page under docs/, or checks them.

    python scripts/docs_index.py --write   # rewrite docs/index.md and every page's first line
    python scripts/docs_index.py --check   # exit 1 where a page or the index differs

:data:`PAGES` is the one list of the documentation's pages, in reading order, each with its
title in the index and what it holds. A page's first line is its navigation: the front page,
the index, the previous and the next page. ``tests/test_docs.py`` runs :func:`differences`, so
a page added under docs/ without an entry here, or an index edited by hand, fails the suite.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (page under docs/, its title in the index, what it holds), in reading order.
PAGES = (
    ("manual.md", "Manual",
     "the command line (every verb, its options, outputs and errors, the stimulator's limits, "
     "`--set` overrides) and the Python API"),
    ("controllers.md", "Controllers",
     "the HOSM law and the baselines, their gains and sources, the co-contraction allocation, "
     "the inverse-model feedforward"),
    ("your_controller.md", "Your own controller",
     "a control law of your own, in your own file or package, run by every verb: writing it in "
     "under 40 lines, its gains, running it on the paper's loop and the clinical one"),
    ("parameters.md", "Parameters and choices",
     "what the paper leaves out and why, the muscle timing the choices imply, known limits"),
    ("validation.md", "Validation",
     "the MuJoCo model against the analytic twin on every scenario, and what the test suite "
     "checks"),
    ("paper.md", "The paper's experiments",
     "Figs. 6-9 reproduced, both readings of the paper's law, every controller on every "
     "scenario, the gait study, robustness to model uncertainty"),
    ("speed.md", "Speed and scale",
     "`fesmj bench`, what is compiled and how it stays bit-identical, how a sweep scales with "
     "workers"),
    ("physiology.md", "Physiology",
     "fatigue and recovery, the passive knee moment, the physio preset and every value's "
     "source, `fesmj validate` against published measurements, and what the model cannot do"),
    ("fatigue.md", "Fatigue study",
     "every controller on the steps repeated for minutes on the physiological knee with muscle "
     "fatigue; what co-contraction does to fatigue"),
    ("identification.md", "Identification",
     "`fesmj identify` and `fesmj record`, the recording format, the fit and its intervals; "
     "which protocol identifies which parameter"),
    ("loop.md", "The patient-like loop",
     "the controllers, each retuned, under each part of a real loop (pulse rate, "
     "quantisation, latency, sensor noise, electromechanical delay) and the clinical profile"),
    ("clinical_control.md", "Control for the clinical loop",
     "an implicit sliding-mode law on a predictor of the twin, stride learning, and the NMPC, "
     "against every earlier controller and the physical limit, and what a wrong model costs "
     "them"),
    ("optimal.md", "The physical limit",
     "`fesmj optimal`, the best stimulation sequence of a loop by optimal control, replayed on "
     "the exact model; the NMPC and its solve times"),
    ("envs.md", "The Gymnasium environment",
     "`fesmj/KneeFES-v0` and its vector env, what an env step is, its speed against "
     "MyoSuite's, installing beside MyoSuite, a PPO example"),
    ("architecture.md", "Architecture",
     "the rooms of the code and their layers, the layout of the tree, where a new piece goes"),
    ("MODEL.md", "The model",
     "the design note: one consistent reading of the paper's equations, section by section"),
)

#: How a navigation line starts (a page's first line that starts so is replaced).
NAV_START = "[fesmj](../README.md) · [Index](index.md)"
INDEX = "index.md"


def nav_line(page: str) -> str:
  """The navigation line of a page of :data:`PAGES` (or of the index)."""
  names = [p for p, _, _ in PAGES]
  if page == INDEX:
    return f"{NAV_START} · Next: [{PAGES[0][1]}]({PAGES[0][0]})"
  k = names.index(page)
  parts = [NAV_START]
  if k > 0:
    parts.append(f"Previous: [{PAGES[k - 1][1]}]({PAGES[k - 1][0]})")
  if k + 1 < len(PAGES):
    parts.append(f"Next: [{PAGES[k + 1][1]}]({PAGES[k + 1][0]})")
  return " · ".join(parts)


def index_text() -> str:
  """docs/index.md as this script writes it."""
  lines = [nav_line(INDEX), "", "# fesmj documentation", "",
           "Every page, in reading order. The [front page](../README.md) has the set-up commands "
           "and a quick start for every verb.", ""]
  lines += [f"- [{title}]({page}): {what}." for page, title, what in PAGES]
  return "\n".join(lines) + "\n\n*Written by `scripts/docs_index.py`; edit the list there.*\n"


def with_nav(page: str, text: str) -> str:
  """A page's text with its navigation line first (replacing the one it has)."""
  body = text.split("\n", 1)[1].lstrip("\n") if text.startswith(NAV_START) else text
  return f"{nav_line(page)}\n\n{body}"


def expected(root: Path = ROOT) -> dict[str, str]:
  """docs/<page> -> the text it should have. A page missing from disk is left out (and
  reported by :func:`differences`)."""
  docs = root / "docs"
  out = {f"docs/{INDEX}": index_text()}
  for page, _, _ in PAGES:
    if (docs / page).is_file():
      out[f"docs/{page}"] = with_nav(page, (docs / page).read_text())
  return out


def differences(root: Path = ROOT) -> list[str]:
  """One message per page whose navigation or content differs from this script's, per page in
  :data:`PAGES` that does not exist, and per page under docs/ that :data:`PAGES` leaves out."""
  problems = []
  listed = {p for p, _, _ in PAGES} | {INDEX}
  for path in sorted((root / "docs").glob("*.md")):
    if path.name not in listed:
      problems.append(f"docs/{path.name}: not in scripts/docs_index.py's PAGES")
  for page, _, _ in PAGES:
    if not (root / "docs" / page).is_file():
      problems.append(f"docs/{page}: listed in PAGES but missing")
  for rel, want in expected(root).items():
    path = root / rel
    have = path.read_text() if path.is_file() else None
    if have != want:
      first = (have or "").split("\n", 1)[0]
      problems.append(f"{rel}: differs from what scripts/docs_index.py writes (its first line: "
                      f"{first!r}; wanted {want.split(chr(10), 1)[0]!r})")
  return problems


def write(root: Path = ROOT) -> list[str]:
  """Writes the index and every page's navigation line; returns the files that changed."""
  changed = []
  for rel, want in expected(root).items():
    path = root / rel
    if not path.is_file() or path.read_text() != want:
      path.write_text(want)
      changed.append(rel)
  return changed


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  mode = parser.add_mutually_exclusive_group(required=True)
  mode.add_argument("--write", action="store_true", help="write the index and the nav lines")
  mode.add_argument("--check", action="store_true", help="exit 1 where a page differs")
  parser.add_argument("--root", type=Path, default=ROOT, help="repository root (default this one)")
  args = parser.parse_args(argv)
  if args.write:
    changed = write(args.root)
    print("rewrote " + (", ".join(changed) if changed else "nothing: every page was current"))
    return 0
  problems = differences(args.root)
  for p in problems:
    print(p, file=sys.stderr)
  if problems:
    print("docs_index: run python scripts/docs_index.py --write", file=sys.stderr)
    return 1
  print("docs_index: the index and every page's navigation agree")
  return 0


if __name__ == "__main__":
  sys.exit(main())
