"""The documentation pages: every measured number comes from a script, and the pages say so.

README.md and the pages under docs/ hold their measured numbers in generated blocks that
``scripts/docs_pages.py`` renders from the JSON the scripts of scripts/ write. These tests run
its check (no simulation: only the JSON files are read), show that the check fails, naming the
page, the block and the line, when a page and its data disagree, and that no measured number
sits hand-written outside a block: every number left in a page's prose is a reference or a
version (:data:`REFERENCE`), an input or a bar by its form (:data:`FORM`), or a parameter, a bar
or a count listed in :data:`NOT_RESULTS` with the page it belongs to.
"""

import datetime
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import docs_pages  # noqa: E402  (scripts/ is not a package)

# --- what a page's prose may hold -----------------------------------------------------------

#: Numbers that are no result in any page: references to the paper's figures, equations and
#: sections, MODEL.md's sections, years of citations and software versions.
REFERENCE = re.compile(
    r"(Figs?\.|eqs?\.|eq\.|§|section|Table A\.|issue|items?) ?\d+(\.\d+)?([–-]\d+)?(, \d+)*"
    r"|\b(19|20)\d\d(/\d{4})?\b"
    r"|Python ≥ \d+\.\d+|4\.[01]\.[01x]|CC BY 4\.0|Apache License 2\.0|H\.264")

#: Numbers that are inputs or bars by their form: exit statuses; a bound after a relational
#: sign (limits, bars, the sign conventions u > 0); a parameter symbol's value (gains,
#: co-contraction, rates, tolerances). A result is never written that way on these pages.
FORM = re.compile(
    r"status \d+( or \d+)?|±\d+ %|\d-sliding|√2|UTF-8|Reha\w+ \d|P24"
    r"|[<>≤≥] ?[-−]?\d+(,\d{3})*(\.\d+)?(e[-+]?\d+)?"
    r"|\b(λ1?|ρ|V_M|ξ(_[qh])?|u_nom|τ[12]|k[12]|K[pid]?|Φ|U_[cr]|m|L1|βL1|I|f|rtol|atol|α)"
    r"( = [A-Za-z_]+)* = [-−]?\d+(,\d{3})*(\.\d+)?(e[-+]?\d+)?")

#: Per page, the phrases whose numbers are parameters (inputs, defaults, constants with a
#: source), bars a test or the step metric checks, or counts fixed by the code: not results.
#: Each phrase must occur in its page (test below), so the list cannot go stale.
NOT_RESULTS = {
    "README.md": [
        "the 90 to 50 degree step",             # the picture's alt text: the scenario's steps
        "the step experiment on 32",            # the quick start's input (--n 32)
        "Fourier fit below 6 Hz",               # Winter's recommended cut-off [choice, source]
    ],
    "docs/manual.md": [
        "prints each estimate with its 95 % interval",  # fesmj identify's interval level
        "(default 1e-4 s, the paper's sampling period",
        "130° for 1–4 s, 50° for 6–9 s, 90° otherwise",  # the paper's steps (the reference)
        "(whose rest is 90°)",                        # the paper's rest (MODEL.md section 1)
        "exactly 90° on the paper's knee",            # the same
        "| 12 s |",                                   # scenario durations (inputs)
        "| 30 s |",
        "three components at 0.05, 0.13 and 0.21 Hz, within 30° of the rest",  # its definition
        "knee flexion (+12°",                         # the gait's offset [choice]
        "5 strides after a 2.5 s entry from rest",    # the gait scenario's defaults
        "(which must be after 0 s)",
        "stays within 2°",                            # the settle band (metrics.SETTLE_BAND_DEG)
        "over its last 1.5 s",                        # the hold window (metrics.HOLD_WINDOW_S)
        "(1 ms rows",                                 # the CSVs' row spacing
        "exit status 2,",
        "at most 2,000,000 physics steps (200 s at the default step",  # MAX_PHYSICS_STEPS
        "to about 4 GB",        # its design bound: about 2 kB per step (fesmj.simulate)
        "the 90 to 50 degree step",
        "(15° from above",                            # the side camera's elevation
        "run's 1 ms time",
        "a 12 s run gives 360 frames at 30 fps and speed 1",  # arithmetic of the inputs
        "for 4 s and for 12 s",                       # what render_docs.py renders
        "that 12 s take under 30 MB more than 4 s",   # the render test's bar
        "at most 100,000",                            # fesmj.render.MAX_FRAMES
        "55 min at 30 fps",                           # MAX_FRAMES at the default frame rate
        "the 12 s steps run renders at 640×480 plus a 400 px panel",  # the render defaults
        "all 5 s from rest at 90°",                   # the open-loop scenarios (inputs)
        "(300 µs), stimulator updated every 1 ms",
        "quadriceps 50 mA 0.5–1.5 s, hamstrings 32 mA 2.0–3.0 s, quadriceps 50 mA 3.5–4.5 s",
        "quadriceps 50 mA 0.5–2.5 s",
        "quadriceps ramp 0 → 60 mA over 0.5–4.5 s",
        "(RehaMove 3,",                                # the stimulators the limits come from
        "(RehaStim 2, 130 mA × 500 µs)",
        "the paper's 200 mA",                          # I_max [paper]
        "adds a 1 s external torque step",
        "compares 1 worker, 2 workers",
        "every step settled within 1.5 s, every hold within 1° RMS",  # the step bar (sweep)
        "within about 6 s",                            # the probe's deadline, named after it
        "plus 1 s",
        "default 5;",                                  # fesmj bench --rounds
        "the paper's 12 s step scenario",
        "time on axis 0",
        "(N, 2)",
        "(0 = full extension, 90° = rest",             # the angle convention
        "150° = maximal flexion",
        "becomes 1/f",                                 # the pulse period (one command per pulse)
        "(quadriceps on channel 1, hamstrings on 2)",  # the channel mapping (devices.py)
        ", default 0),",                               # the seed's default (--seed)
        "ScienceMode 2)",                              # the protocol's name
        "default 0, the paper",                        # the EMD's default [paper]
        "the RehaStim 2 at 30 Hz",                     # the clinical profile's settings
        "31 ms EMD",
    ],
    "docs/controllers.md": [
        "min(|u|/u_nom, 1)",                           # the allocation (paper eqs. 11-12)
        "(300 µs)",                                    # stim.pulse_width_us
        "reference, 70 ms",                            # ctrl.feedforward_lead_s [choice]
        "settles every step within 1.5 s",             # the tuning's bar
        "the full 200 mA",                             # I_max
        "set to 0",                                    # the experiment: SIGN_ZERO = 0
    ],
    "docs/parameters.md": [
        "| 0 s (paper); 31 ms in the",                 # the EMD: paper's and the profile's
        "starts 31 ± 3 ms after the stimulus at 90° knee flexion, 67 ± 24 ms at 15°",  # source
        "(0.2° noise, 0.1°, 100 Hz, 2 ms)",            # the sensor profiles (sensors.py)
        "little sample noise; 0.01°, 100 Hz, 20 ms)",
        "| 1000 / 600 N |",                            # F0 [choice]
        "N to hold 50° and",                           # the angles the statics are for
        "N to hold 130°",
        "| 1e4 N/m (= K_s) |",                         # K0 [choice]
        "10–90 % rise",
        "90–10 % in",
        "0.25–1",                                      # the recruitment levels of the timing
        "| 30 /s, 15 /s |",                            # U_c, U_r [choice]
        "from 6 µC (",                                 # recruitment threshold and saturation
        "mA at 300 µs) to 45 µC (",
        "mA at 300 µs);",
        "+U_c for 12 ms after each pulse",             # pulse-train input [choice]
        "| I_max | 200 mA |",
        "max(F_c, 0)",
        "| 0.0962 m |",                                # βL1 of the paper body [MODEL.md §3]
        "(time constant 2 ms)",                        # the joint limit's softness (knee.xml)
        "(I_max for 3 s,",                             # how model_facts.py pushes the limit
        "if a run leaves 0–150°",                      # the joint range
        "times the 12 s",
    ],
    "docs/validation.md": [
        "the required bar is 0.01° and 1e-4",          # the agreement bars
        "every whole degree 0–150°, to",               # the geometry test's grid
        "1e-6 m",                                      # and its tolerance
        "(wrap lost at 90°)",
        "over 5 s at 1e-4 s on each scenario",
        "rest at 90° is an equilibrium",
        "(5000 random states)",
        "every step settles within 1.5 s, every hold",  # the step bar
        "within 1° RMS, currents within [0, I_max]",
        "inside 10–140° are tracked within 3° RMS",
    ],
    "docs/paper.md": [
        "1e-4 s RK4",                                  # the physics step and integrator
        "(the paper: \"about 1 s\")",                  # the paper's words
        "|u| = 1 meaning I_max",                       # the direct reading's saturation
        "condition 10",                                # the paper's finite-time condition
        "the equation (13)",                           # the paper's words
        "inside the 1° bar",
        "over each hold's last",
        "1.5 s):",                                     # the hold window
        "With ξ = 0.2 (and",                           # co-contraction inputs
        "0.3) the antagonist",
        "the 50° step no longer settles",
        "within 1.5 s",                                # the settle bar (after "settles")
        "ξ = 0.45 and 0.5 the loop loses the 50° hold",
        "over the steps' 50–130°",
        "at 45 % of the quadriceps current",           # xi = 0.45
        "(at 50°)",
        "in 0.2 s); the inverse",                      # steps_study.py's window [choice]
        "within 0.2 s",
        "raising V_M to 40",
        "or 80",
        "at 1 kHz instead of 10 kHz",                  # ctrl.period_s 1e-3 vs 1e-4
        "a 70 ms preview",                             # ctrl.feedforward_lead_s
        "rise 10–90 %",
        "0.25–1",
        "a 40–80× faster V_M",
        "knee flexion +12°",                           # the gait's offset
        "joint stops at 0°",
        "the 10° kept for any reference",              # the reference margin [choice]
        "the paper's 12 s steps",
        "grows past 1° RMS",                           # the hold bar
        "A faster V_M (40)",
        "the full 200 mA",
    ],
    "docs/physiology.md": [
        "(1 − μ)(1 − a) / T_rec,   a = α while u_ch > 0, else 0",  # the fatigue law's form
        "with φ = 1 − μ",                              # its state
        "(J Biomech 32:539)",                          # a citation
        "Force–frequency below 20 Hz",                 # the protocols' inputs (frequencies)
        "at 10 Hz the model gives",
        "of the 100 Hz force",
        "the FES range 20–50 Hz only",
        "A 30 Hz train",
        "the paper's 12 ms window",                    # stim.pulse_active_s [choice]
        "At 5 rad/s of shortening",                    # the force-velocity protocol's input
    ],
    "docs/loop.md": [
        "every 1e-4 s physics step",                   # the paper's loop (its inputs)
        "(paper preset, 1e-4 s RK4)",
        "every step settles within",                   # the step bar (fesmj.metrics)
        "1.5 s, every hold's RMS error over its last 1.5 s is at most 1°",
        "settle every step within 1.5 s",              # the tuning's bar (tune_baselines.py)
        "counting as the 12 s of",                     # its never-settled count
    ],
    "docs/speed.md": [
        "(default 5)",                                 # fesmj bench --rounds
        "over the 12 s step",                          # the scenario's 12 s at 1e-4 s
        "scenario's 120 000 steps",
        "The paper's 12 s step scenario",
        "1e-4 s RK4",
        "the 120 000 reference samples",
        "sweep of the 12 s step scenario",
        "alternating 1 and 2 workers",                 # what bench_sweep.py compares
    ],
    "docs/optimal.md": [],  # every number an input in code spans, or generated
    "docs/architecture.md": [],
    "docs/your_controller.md": [
        "±1 is the full current",                       # the allocation's convention (u_nom 1)
    ],
    "docs/index.md": [
        "in under 40 lines",                            # issue 23's bar for the example's size
    ],
    "docs/envs.md": [
        "the paper's 12 s",                            # the steps scenario's length (the task)
        "tracks the 12 s steps",
        "on the full 12 s steps",
        "samples every 20 ms",                         # the controllers' period (an input)
        "settled within 1.5 s (to within 2°) and every hold within 1° RMS",  # the step bar
        "on this 2-core machine",                      # the machine
        "MuJoCo's 4.0 and 4.1 series",                 # versions
    ],
    "docs/clinical_control.md": [
        "at 30 Hz with its 20 ms command latency",     # the clinical profile (inputs)
        "the 31 ms electromechanical delay",
        "ideal loop commands every 10 ms, the runs here every 2 ms",  # the loops' periods
        "(1e-4 s RK4)",                                # the physics step
        "(in the ideal loop the first two sample every 2 ms;",  # the script's choice (an input)
        "every step settled within 1.5 s and every hold's RMS error at most 1°",  # the bar
        "from a pulse period to 100 ms",               # the horizons tried (inputs)
    ],
    "docs/fatigue.md": [
        "the physio knee answers 31 ms late",          # the physio preset's EMD (a parameter)
        "on its 4 cm moment arm",                      # its moment arm (a parameter)
        "already at 30 ms of delay",                   # the loop study's input
        "° for 1–4 s",                                 # the steps' hold times (the task)
        "° for 6–9 s",
        "(the paper's 130°, 50° and 90° on the",       # the paper's steps (its reference)
        "paper's knee; the paper's own 130° is beyond",
        "1e-4 s RK4 step (rows kept every 1 ms)",         # the physics step, record_every
        "short beside the 3 s holds",                     # the holds' length (the task)
        "(1 rested, the preset's",                        # the fitness's bounds (preset)
        "minimum 0.2 exhausted",
        "say 5° RMS",                                     # a bar the page says is unusable
    ],
    "docs/identification.md": [
        "95 %",                                        # the intervals' level (the issue's)
        "everything at a 1 ms step",                   # the study's step (an input)
        "recovered within 5 % and",                    # the recovery bars
        "(within 0.5 % without noise",
        "one that starts at 0, as the paper's",        # the paper's EMD (an input)
        "(exit 130 or 143)",                           # the shell's codes of SIGINT, SIGTERM
        "on a 4 s multisine",                          # the slow test's recording (an input)
        "Q_th within 5 % of the truth",                # the recovery bar
    ],
}

NUMBER = re.compile(r"(?<![\w.])[-−+]?\d+(?:,\d{3})*(?:\.\d+)?(?:e[-+]?\d+)?")


def _prose(text: str) -> str:
  """A page without what may hold numbers that are not prose: generated blocks, code blocks,
  inline code, HTML comments, link and image targets. Each is blanked to the same length, so
  positions stay those of the page."""
  def blank(m):
    return re.sub(r"[^\n]", " ", m.group(0))
  text = docs_pages.BLOCK.sub(blank, text)
  text = re.sub(r"```.*?```", blank, text, flags=re.S)
  text = re.sub(r"`[^`\n]*`", blank, text)
  text = re.sub(r"<!--.*?-->", blank, text, flags=re.S)
  text = re.sub(r"\]\([^)\s]*\)", blank, text)
  return text


def _unexplained_numbers(page: str, text: str | None = None) -> list[str]:
  """The numbers of a page's prose that neither a generated block nor an allowed phrase holds,
  each as 'page:line: number in ...context...'."""
  text = _prose((ROOT / page).read_text() if text is None else text)
  allowed = [False] * len(text)
  for pattern in [REFERENCE, FORM] + [re.compile(re.escape(p)) for p in NOT_RESULTS[page]]:
    for m in pattern.finditer(text):
      allowed[m.start():m.end()] = [True] * (m.end() - m.start())
  found = []
  for m in NUMBER.finditer(text):
    if not all(allowed[m.start():m.end()]):
      line = text.count("\n", 0, m.start()) + 1
      context = text[max(0, m.start() - 30):m.end() + 20].replace("\n", " ")
      found.append(f"{page}:{line}: {m.group(0)!r} in ...{context}...")
  return found


def _copy_docs(root: Path) -> None:
  """The pages and every data file into ``root``, laid out as in the repository."""
  for rel in list(docs_pages.PAGES) + list(docs_pages.DATA_FILES.values()):
    (root / rel).parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / rel, root / rel)


# --- the pages agree with their scripts' output ---------------------------------------------

def test_every_generated_block_agrees_with_its_scripts_output():
  assert docs_pages.differences() == []


def test_check_fails_naming_the_page_the_block_and_the_line_and_write_repairs_it(tmp_path,
                                                                                  capsys):
  _copy_docs(tmp_path)
  data = tmp_path / "docs/data/validation.json"
  payload = json.loads(data.read_text())
  payload["results"]["comparisons"][0]["rms_angle_diff_deg"] = 0.0412  # not what was measured
  data.write_text(json.dumps(payload))
  facts = tmp_path / "docs/data/model_facts.json"
  payload = json.loads(facts.read_text())
  payload["results"]["gait"]["period_s"] = 1.25
  facts.write_text(json.dumps(payload))

  assert docs_pages.main(["--check", "--root", str(tmp_path)]) == 1
  err = capsys.readouterr().err
  table = next(line for line in err.splitlines() if "docs/validation.md" in line)
  assert "block 'scripts/compare_all.py: table'" in table and "| 4.1e-02 |" in table
  page = (tmp_path / "docs/validation.md").read_text().split("\n")
  first_row = next(i for i, line in enumerate(page) if line.startswith("| alternating | paper"))
  assert table.startswith(f"docs/validation.md:{first_row + 1}: ")  # the line that differs
  assert f"the page has {page[first_row]!r}" in table
  for page in ("README.md", "docs/manual.md"):  # the stride period is on both pages
    assert any(line.startswith(page + ":") and "value results/gait/period_s" in line
               and "'1.250'" in line for line in err.splitlines()), err
  before = (tmp_path / "docs/paper.md").read_text()

  assert docs_pages.main(["--write", "--root", str(tmp_path)]) == 0
  assert docs_pages.main(["--check", "--root", str(tmp_path)]) == 0
  assert "| 4.1e-02 |" in (tmp_path / "docs/validation.md").read_text()
  assert "-->1.250<!--" in (tmp_path / "README.md").read_text()
  assert (tmp_path / "docs/paper.md").read_text() == before  # its data did not change


def test_check_refuses_a_block_without_data_or_its_end_marker(tmp_path):
  _copy_docs(tmp_path)
  (tmp_path / "docs/data/bench.json").unlink()
  speed = tmp_path / "docs/speed.md"
  problems = docs_pages.differences(tmp_path)
  assert any(p.startswith("docs/speed.md:") and "docs/data/bench.json is missing: run python "
             "scripts/bench_docs.py" in p for p in problems), problems
  study = tmp_path / "docs/data/steps_study.json"
  payload = json.loads(study.read_text())
  del payload["results"]["gait_demand"]  # a page asks for what its script no longer writes
  study.write_text(json.dumps(payload))
  assert any(p.startswith("docs/paper.md:") and "scripts/steps_study.py" in p
             and "no key 'gait_demand'" in p for p in docs_pages.differences(tmp_path))
  speed.write_text(speed.read_text() + "\n<!-- begin generated: scripts/bench_docs.py: table -->\n")
  assert "docs/speed.md: a begin marker without its end marker" in "\n".join(
      docs_pages.differences(tmp_path))
  with pytest.raises(docs_pages.DocsError):  # --write leaves every page as it was
    docs_pages.write(tmp_path)


def test_every_block_names_a_script_that_exists_and_wrote_its_data():
  for page in docs_pages.PAGES:
    for m in docs_pages.blocks((ROOT / page).read_text()):
      script = m["script"]
      assert (ROOT / script).is_file(), (page, script)
      data = json.loads((ROOT / docs_pages.DATA_FILES[script]).read_text())
      assert data["script"] == script, (page, script, data["script"])


def test_every_json_under_docs_names_its_script_command_date_and_versions():
  """Every number file of the pages says who wrote it, how, when and on which versions
  (scripts/_docs_data.py write_data), so that a reader can rerun it and know what it ran on."""
  found = sorted((ROOT / "docs").rglob("*.json"))
  assert {p.relative_to(ROOT).as_posix() for p in found} >= set(docs_pages.DATA_FILES.values())
  for path in found:
    data = json.loads(path.read_text())
    where = path.relative_to(ROOT).as_posix()
    assert isinstance(data, dict) and {"script", "command", "written", "fesmj", "results"} \
        <= set(data), where
    assert (ROOT / data["script"]).is_file() and data["command"].startswith(
        f"python {data['script']}"), (where, data["script"], data["command"])
    datetime.date.fromisoformat(data["written"])
    versions = data["machine_at_start"]
    assert {"python", "mujoco", "numpy"} <= set(versions), (where, versions)


def test_script_written_tables_are_those_of_their_json():
  """reproduce_paper.py and robustness.py also write their tables as Markdown: the same
  formatter over the JSON gives the same table, so the JSON and the tables are of one run."""
  for md, script, name in (("docs/figures/controller_table.md", "scripts/reproduce_paper.py",
                            "controller_table"),
                           ("docs/figures/gait_study.md", "scripts/reproduce_paper.py",
                            "gait_table"),
                           ("docs/figures/readings_table.md", "scripts/reproduce_paper.py",
                            "readings_table"),
                           ("docs/figures/robustness/robustness.md", "scripts/robustness.py",
                            "table")):
    assert docs_pages.render_block(script, name).strip() == (ROOT / md).read_text().strip(), md


# --- no measured number outside a block -----------------------------------------------------

@pytest.mark.parametrize("page", docs_pages.PAGES)
def test_no_measured_number_is_hand_written_outside_a_generated_block(page):
  assert _unexplained_numbers(page) == []


def test_a_hand_written_result_is_found():
  text = (ROOT / "docs/paper.md").read_text()
  found = _unexplained_numbers("docs/paper.md", text + "\nThe gait misses by 31.7° RMS.\n")
  assert len(found) == 1 and "'31.7'" in found[0]
  block = re.search(r"<!-- begin generated: [^>]*-->(.*?)<!-- end generated -->", text)
  moved = text.replace(block.group(0), block.group(1), 1)  # its number, out of its block
  assert len(_unexplained_numbers("docs/paper.md", moved)) >= 1


@pytest.mark.parametrize("page", docs_pages.PAGES)
def test_every_allowed_phrase_is_on_its_page(page):
  text = _prose((ROOT / page).read_text())
  assert [p for p in NOT_RESULTS[page] if p not in text] == []


# --- the pages render as Markdown and their links resolve ----------------------------------

@pytest.mark.parametrize("page", docs_pages.PAGES)
def test_a_value_never_starts_a_line_and_a_table_always_does(page):
  """A line that starts with an HTML comment opens a raw-HTML block in Markdown (CommonMark,
  HTML block type 2), which would break the paragraph a value sits in; a table's markers sit
  on lines of their own."""
  text = (ROOT / page).read_text()
  for m in docs_pages.blocks(text):
    line_start = text.rfind("\n", 0, m.start()) + 1
    at_line_start = text[line_start:m.start()].strip() == ""
    table = m["body"].startswith("\n")
    assert at_line_start == table, (page, m["spec"])


def _slug(heading: str) -> str:
  """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
  return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@pytest.mark.parametrize("page", docs_pages.PAGES)
def test_every_relative_link_resolves(page):
  text = re.sub(r"```.*?```", "", (ROOT / page).read_text(), flags=re.S)
  for target in re.findall(r"\]\(([^)\s]+)\)", text):
    if re.match(r"[a-z]+://", target):
      continue
    path, _, anchor = target.partition("#")
    file = (ROOT / page).parent / path if path else ROOT / page
    assert file.exists(), (page, target)
    if anchor and file.suffix == ".md":
      headings = re.findall(r"^#+ (.*)$", file.read_text(), flags=re.M)
      assert anchor in {_slug(h) for h in headings}, (page, target)


def test_the_front_page_has_a_quick_start_for_every_verb_and_links_the_index(capsys):
  from fesmj.cli import main
  assert main(["--help"]) == 0
  verbs = set(re.search(r"\{([\w,]+)\}", capsys.readouterr().out).group(1).split(","))
  assert {"run", "compare", "render", "sweep", "bench", "list"} <= verbs
  text = (ROOT / "README.md").read_text()
  quick = text[text.index("## Quick start"):text.index("## Documentation")]
  assert verbs == set(re.findall(r"^- `fesmj (\w+)", quick, flags=re.M))
  assert "](docs/index.md)" in text
  assert len(re.findall(r"!\[", text)) == 1  # one picture
  for section in ("## Data", "## License"):
    assert section in text


def test_the_front_page_is_at_most_12_kb():
  assert len((ROOT / "README.md").read_bytes()) <= 12_000


def test_the_index_and_every_pages_navigation_are_the_scripts():
  import docs_index
  assert docs_index.differences() == []
  index = (ROOT / "docs" / "index.md").read_text()
  for page in sorted((ROOT / "docs").glob("*.md")):
    if page.name != "index.md":
      assert f"]({page.name})" in index, page.name
      assert "](index.md)" in page.read_text().split("\n", 1)[0], page.name


def test_the_index_check_names_a_page_left_out_and_a_hand_edited_line(tmp_path):
  import docs_index
  shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns("data",
                                                                                 "figures"))
  (tmp_path / "docs" / "extra.md").write_text("# An extra page\n")
  manual = tmp_path / "docs" / "manual.md"
  manual.write_text("edited\n" + manual.read_text().split("\n", 1)[1])
  problems = docs_index.differences(tmp_path)
  assert any(p.startswith("docs/extra.md: not in") for p in problems), problems
  assert any(p.startswith("docs/manual.md: differs") and "'edited'" in p for p in problems)
  (tmp_path / "docs" / "extra.md").unlink()
  docs_index.write(tmp_path)
  assert docs_index.differences(tmp_path) == []


def test_no_page_cites_a_file_the_repository_does_not_hold():
  """A path written in code style or as a link, with ../ leaving the page's own tree, resolves
  inside the repository."""
  for page in ["README.md"] + [f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")]:
    text = (ROOT / page).read_text()
    for target in re.findall(r"`(\.\./[^`\s]+)`|\]\((\.\./[^)\s#]+)", text):
      rel = next(t for t in target if t)
      assert ((ROOT / page).parent / rel).resolve().is_relative_to(ROOT), (page, rel)
      assert ((ROOT / page).parent / rel).exists(), (page, rel)
