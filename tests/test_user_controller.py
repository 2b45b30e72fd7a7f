"""A user's controller runs as fesmj's do (issue 23 item 6): the class of docs/your_controller.md,
written into a temporary folder outside the package, run by ``fesmj run``, ``fesmj sweep`` and
``fesmj list``, its gains declared by the class, recorded in ``config.json`` with its file's
sha256, and found through an installed package's entry point."""

import hashlib
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from cli_errors import one_error_line
from fesmj.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "your_controller.md"


def _example() -> str:
  return re.search(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S).group(1)


@pytest.fixture
def user_folder(tmp_path, monkeypatch):
  """A folder outside the package holding the page's mylaw.py, as the current folder; the
  module and the folder are forgotten afterwards (sys.modules and sys.path are the process's)."""
  folder = tmp_path / "work"
  folder.mkdir()
  (folder / "mylaw.py").write_text(_example())
  monkeypatch.chdir(folder)
  path_before = list(sys.path)
  yield folder
  for name in [m for m in sys.modules if m == "mylaw" or m.startswith("mylaw_pkg")]:
    del sys.modules[name]
  sys.path[:] = path_before


def test_the_pages_example_is_under_40_lines():
  assert len(_example().strip().splitlines()) < 40


def test_the_pages_law_runs_on_the_steps_with_its_gain_and_writes_the_usual_folder(user_folder):
  out = user_folder / "runs" / "mylaw"
  assert main(["run", "steps", "--controller", "mylaw:MyLaw", "--set", "ctrl.gain=2.5",
               "--duration-s", "2", "--out", str(out)]) == 0
  assert {p.name for p in out.iterdir()} >= {"timeseries.csv", "config.json", "run.png",
                                             "metrics.json"}
  series = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
  # The class's law ran, with the gain given: every recorded sample has u = -tanh(2.5 s) (the
  # CSV's 17 significant digits), and the knee moved off rest to follow the 130 deg step.
  assert np.max(np.abs(series["u"] + np.tanh(2.5 * series["s"]))) < 1e-10
  assert series["angle_deg"].max() > 110.0
  metrics = json.loads((out / "metrics.json").read_text())
  assert metrics["controller"] == "mylaw:MyLaw" and math.isfinite(metrics["rms_error_deg"])
  run = json.loads((out / "config.json").read_text())["run"]["controller"]
  source = user_folder / "mylaw.py"
  assert run["name"] == "mylaw:MyLaw" and run["overrides"] == {"gain": "2.5"}
  assert run["source_file"] == str(source.resolve())
  assert run["source_sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()


def test_an_unknown_gain_and_a_gain_out_of_bounds_are_refused_in_one_line(user_folder, capsys):
  line, _ = one_error_line(capsys, ["run", "steps", "--controller", "mylaw:MyLaw", "--set",
                                    "ctrl.gian=2", "--duration-s", "1"])
  assert "ctrl.gian='2'" in line and "gain" in line and "slope_per_s" in line
  line, _ = one_error_line(capsys, ["run", "steps", "--controller", "mylaw:MyLaw", "--set",
                                    "ctrl.gain=-1", "--duration-s", "1"])
  assert "gain" in line and "> 0" in line


@pytest.mark.parametrize("spec, says", [
    ("nosuch:Law", "no module 'nosuch'"),
    ("mylaw:Nope", "no class 'Nope'"),
    ("mylaw:MyGains", "a subclass of controllers.Controller"),
    ("my law", "package.module:Class"),
    ("mylaw:MyLaw:x", "package.module:Class"),
])
def test_a_name_that_is_no_controller_is_refused_in_one_line(user_folder, capsys, spec, says):
  line, _ = one_error_line(capsys, ["run", "steps", "--controller", spec, "--duration-s", "1"])
  assert says in line, line


def test_fesmj_list_shows_the_gains_the_class_declares(user_folder, capsys):
  assert main(["list", "--controller", "mylaw:MyLaw", "--sources"]) == 0
  out = capsys.readouterr().out
  rows = {line.split()[0]: line.split() for line in out.splitlines()[1:]}
  assert rows["ctrl.gain"][1:3] == ["1", "s/rad"] and "tanh" in " ".join(rows["ctrl.gain"])
  assert rows["ctrl.slope_per_s"][1:3] == ["10", "1/s"]


def test_a_rerun_finds_the_class_where_it_was_recorded_and_refuses_a_changed_file(
    user_folder, tmp_path, monkeypatch, capsys):
  out = user_folder / "run"
  assert main(["run", "steps", "--controller", "mylaw:MyLaw", "--duration-s", "1",
               "--out", str(out)]) == 0
  first = (out / "timeseries.csv").read_bytes()
  elsewhere = tmp_path / "elsewhere"
  elsewhere.mkdir()
  monkeypatch.chdir(elsewhere)
  del sys.modules["mylaw"]
  assert main(["run", "--config", str(out / "config.json"), "--out", str(elsewhere / "a")]) == 0
  assert (elsewhere / "a" / "timeseries.csv").read_bytes() == first
  source = user_folder / "mylaw.py"
  source.write_text(source.read_text().replace("tanh(p.gain * s)", "tanh(2 * p.gain * s)"))
  line, _ = one_error_line(capsys, ["run", "--config", str(out / "config.json"), "--out",
                                    str(elsewhere / "b")])
  assert "configured with" in line and "sha256" in line and "mylaw:MyLaw" in line
  assert not (elsewhere / "b").exists()


def test_an_installed_packages_entry_point_names_a_controller(user_folder, tmp_path, capsys):
  """A distribution on sys.path whose entry_points.txt registers ``mylaw`` in the group
  ``fesmj.controllers`` (what ``pip install`` of a package declaring it leaves)."""
  site = tmp_path / "site"
  package = site / "mylaw_pkg"
  package.mkdir(parents=True)
  (package / "__init__.py").write_text("")
  (package / "law.py").write_text(_example())
  info = site / "mylaw_pkg-0.1.dist-info"
  info.mkdir()
  (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mylaw-pkg\nVersion: 0.1\n")
  (info / "entry_points.txt").write_text("[fesmj.controllers]\nmylaw = mylaw_pkg.law:MyLaw\n")
  sys.path.insert(0, str(site))
  out = user_folder / "installed"
  assert main(["run", "steps", "--controller", "mylaw", "--set", "ctrl.gain=3",
               "--duration-s", "1", "--out", str(out)]) == 0
  series = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
  assert np.max(np.abs(series["u"] + np.tanh(3.0 * series["s"]))) < 1e-10


@pytest.mark.slow
def test_slow_a_sweep_runs_the_users_law_in_its_workers(user_folder):
  from fesmj.sweep import read_runs
  out = user_folder / "sweep"
  assert main(["sweep", "steps", "--controller", "mylaw:MyLaw", "--n", "2", "--uncertainty",
               "0.1", "--workers", "2", "--out", str(out)]) == 0
  rows = read_runs(out / "runs.csv")
  assert [r["status"] for r in rows] == ["ok", "ok"]
  assert all(math.isfinite(float(r["rms_error_deg"])) for r in rows)
