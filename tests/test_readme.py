"""The README's set-up commands and the manual's examples run and say what the code does.

The README is the front page (its two set-up commands first, which .ci/run runs); the Python and
command-line examples live in docs/manual.md, and run here as written there.
"""

import pathlib
import re
import runpy

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
MANUAL = ROOT / "docs" / "manual.md"


def _blocks(lang, page=README):
  return re.findall(rf"```{lang}\n(.*?)```", page.read_text(), flags=re.S)


def test_readme_starts_with_the_two_setup_commands():
  fenced = re.findall(r"```(\w*)\n(.*?)```", README.read_text(), flags=re.S)
  # The first two fenced blocks of the page, whatever follows them (.ci/run runs these two).
  (lang0, first), (lang1, second) = fenced[:2]
  assert lang0 == lang1 == "bash"
  assert "pip install ." in first and "fesmj run" in first
  assert "pip install -e '.[test]'" in second and "pytest" in second


def test_manual_python_example_runs(tmp_path, capsys):
  script = tmp_path / "example.py"
  script.write_text(_blocks("python", MANUAL)[0])
  runpy.run_path(str(script), run_name="__main__")
  out = capsys.readouterr().out
  match = re.search(r"lowest flexion ([\d.]+) deg, peak quadriceps force (\d+) N, "
                    r"max \|MuJoCo - twin\| ([\d.e+-]+) deg", out)
  assert match, out
  assert float(match.group(1)) < 60 and int(match.group(2)) > 300
  assert float(match.group(3)) < 1e-10


def test_manual_closed_loop_example_runs(tmp_path, capsys):
  script = tmp_path / "closed_loop.py"
  script.write_text(_blocks("python", MANUAL)[1])
  runpy.run_path(str(script), run_name="__main__")
  out = capsys.readouterr().out
  match = re.search(r"angle at 2.5 s ([\d.]+) deg, peak hamstrings current (\d+) mA", out)
  assert match, out
  assert abs(float(match.group(1)) - 120.0) < 2.0 and 20 < int(match.group(2)) <= 200


def test_manual_run_error_example_is_what_the_cli_prints(capsys):
  from fesmj.cli import main
  text = MANUAL.read_text()
  expected = re.search(r"\$ fesmj run --set ctrl.period_s=1.5e-4\n(.*)\n", text).group(1)
  assert main(["run", "--set", "ctrl.period_s=1.5e-4"]) == 2
  assert capsys.readouterr().err.strip() == expected


def test_manual_error_example_is_what_the_cli_prints(capsys):
  from fesmj.cli import main
  text = MANUAL.read_text()
  expected = re.search(r"\$ fesmj compare --set body.mass_kg=-1\n(.*)\n", text).group(1)
  assert main(["compare", "--set", "body.mass_kg=-1"]) == 2
  assert capsys.readouterr().err.strip() == expected


def test_the_layout_section_matches_the_tree():
  """Every module and package of fesmj is named in docs/architecture.md's layout, and every path
  it names exists (a module listed inside its package's line counts)."""
  root = pathlib.Path(__file__).resolve().parents[1]
  text = (root / "docs" / "architecture.md").read_text()
  section = text[text.index("## Layout"):]
  block = section[section.index("```text"):section.index("```", section.index("```text") + 7)]
  named: set[str] = set()
  package = None
  for line in block.splitlines()[1:]:
    first = line.split("  ")[0].strip() if not line.startswith(" ") else ""
    if first:
      package = first if first.endswith("/") else None
      named.update(p.strip() for p in first.split(","))
    words = re.findall(r"[\w./]+\.py", line)
    for word in words:
      named.add(word if "/" in word or package is None else package + word)
  for path in sorted(named):
    if path.startswith(("fesmj", "controllers", "models", "scripts", "docs", "tests")):
      assert (root / path).exists(), f"the architecture's layout names {path}, which does not exist"
  for module in sorted((root / "fesmj").rglob("*.py")):
    rel = module.relative_to(root).as_posix()
    if "__pycache__" in rel or module.name in ("__init__.py", "__main__.py") and rel != "fesmj/__init__.py":
      continue
    assert rel in named, f"{rel} is not in docs/architecture.md's layout section"
