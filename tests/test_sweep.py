"""Monte Carlo sweeps: seeded draws, identical results on 1 or 2 workers and on Dask, failed
samples, interrupts (Ctrl-C, SIGTERM: no worker survives, finished runs kept), reruns into a
finished folder, schedulers that do not answer, bad input. Runs are short (1 s of the steps
scenario); faults are injected through ``run_sweep(run=...)`` with the functions of
``tests/sweep_runs.py``."""

import json
import math
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import sweep_runs
from fesmj.cli import main
from fesmj.errors import InputError
from fesmj.sweep import (PARAMETERS, SweepConfig, SweepInterrupted, max_workers, nominal_values,
                         read_runs, run_sweep, sample_parameters)


SHORT = dict(scenario="steps", duration_s=1.0, n=4, uncertainty=0.3, seed=7)
METRICS = ("rms_error_deg", "max_abs_error_deg", "peak_current_q_ma", "charge_h_mc")


def test_draws_are_seeded_uniform_and_within_the_band():
  cfg = SweepConfig(**SHORT)
  nominal = nominal_values(cfg)
  draws = [sample_parameters(cfg, k, nominal)[0] for k in range(200)]
  again = [sample_parameters(cfg, k, nominal)[0] for k in (5, 17)]
  assert again == [draws[5], draws[17]]  # run k's draw depends only on (seed, k)
  for name in PARAMETERS:
    ratios = [d[name] / nominal[name] for d in draws]
    assert min(ratios) >= 0.7 - 1e-12 and max(ratios) <= 1.3 + 1e-12, name
    assert min(ratios) < 0.75 and max(ratios) > 1.25, name  # spans the band
  other = sample_parameters(SweepConfig(**{**SHORT, "seed": 8}), 5, nominal)[0]
  assert other != draws[5]
  exact = sample_parameters(SweepConfig(**{**SHORT, "uncertainty": 0.0}), 3, nominal)[0]
  assert all(exact[name] == nominal[name] for name in PARAMETERS)


def _rows(path):
  return {int(r["run"]): r for r in read_runs(path / "runs.csv")}


def test_one_and_two_workers_give_identical_runs(tmp_path):
  cfg = SweepConfig(**SHORT)
  before = set(multiprocessing.active_children())
  one = run_sweep(cfg, tmp_path / "one", workers=1)
  two = run_sweep(cfg, tmp_path / "two", workers=2)
  # The idle workers are ended when the last row is in (not shut down gracefully): none is
  # left behind, and none was a zombie (active_children joins the ended ones).
  assert not set(multiprocessing.active_children()) - before
  a, b = _rows(tmp_path / "one"), _rows(tmp_path / "two")
  assert sorted(a) == sorted(b) == [0, 1, 2, 3]
  for k in a:
    assert a[k]["status"] == "ok"
    for key in PARAMETERS + METRICS:
      assert a[k][key] == b[k][key], (k, key)
  assert one["ok"] == two["ok"] == 4 and one["rms_error_deg"] == two["rms_error_deg"]
  summary = json.loads((tmp_path / "two" / "summary.json").read_text())
  assert summary["workers"] == 2 and summary["fraction_meeting_bar"] is not None
  assert (tmp_path / "two" / "sweep.png").stat().st_size > 0


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_runs(tmp_path):
  from distributed import LocalCluster
  cfg = SweepConfig(**SHORT)
  run_sweep(cfg, tmp_path / "local", workers=2)
  with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                    dashboard_address=None) as cluster:
    summary = run_sweep(cfg, tmp_path / "dask", scheduler=cluster.scheduler_address)
    worker = next(iter(cluster.scheduler_info["workers"]))  # answers, but is not a scheduler
    with pytest.raises(InputError, match="answered as 'Worker', not as a Dask scheduler"):
      run_sweep(cfg, tmp_path / "worker", scheduler=worker)
  assert summary["scheduler"].startswith("tcp://") and summary["ok"] == 4
  a, b = _rows(tmp_path / "local"), _rows(tmp_path / "dask")
  for k in a:
    for key in PARAMETERS + METRICS:
      assert a[k][key] == b[k][key], (k, key)


@pytest.mark.parametrize("run, failed, error", [
    (sweep_runs.raise_in_run_1, 1, "RuntimeError: injected fault in run 1"),
    (sweep_runs.crash_in_run_2, 2, "worker process died"),
    (sweep_runs.nothing_from_run_3, 3, "the run function returned NoneType instead of run 3's")])
def test_a_failing_sample_is_marked_and_the_sweep_completes(tmp_path, run, failed, error):
  summary = run_sweep(SweepConfig(**SHORT), tmp_path, workers=2, run=run)
  rows = _rows(tmp_path)
  assert sorted(rows) == [0, 1, 2, 3]
  assert rows[failed]["status"] == "failed" and error in rows[failed]["error"]
  assert all(rows[k]["status"] == "ok" for k in rows if k != failed)
  assert summary["failed"] == 1 and summary["ok"] == 3


def _pid_dir(tmp_path, monkeypatch):
  folder = tmp_path / "pids"
  folder.mkdir()
  monkeypatch.setenv("FESMJ_TEST_PID_DIR", str(folder))  # inherited by the spawned workers
  return folder


def _alive(pid: int) -> bool:
  """Whether process ``pid`` still runs (a zombie, dead but not yet reaped, does not)."""
  try:
    stat = Path(f"/proc/{pid}/stat").read_text()
  except FileNotFoundError:
    return False
  return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _children(pid: int) -> list[int]:
  kids = []
  for stat in Path("/proc").glob("[0-9]*/stat"):
    try:
      fields = stat.read_text().rsplit(")", 1)[1].split()
    except OSError:
      continue
    if int(fields[1]) == pid:
      kids.append(int(stat.parent.name))
  return kids


def test_ctrl_c_cancels_the_queued_runs_ends_the_workers_and_keeps_the_finished(tmp_path,
                                                                                monkeypatch):
  _pid_dir(tmp_path, monkeypatch)
  before = set(multiprocessing.active_children())

  def interrupt_after_two(done, total):
    if done == 2:
      raise KeyboardInterrupt

  start = time.perf_counter()
  with pytest.raises(SweepInterrupted) as stop:
    run_sweep(SweepConfig(**SHORT), tmp_path / "out", workers=1, progress=interrupt_after_two,
              run=sweep_runs.block_from_run_2)
  # Run 2 blocks for 600 s and run 3 is queued: waiting for them would take that long.
  assert time.perf_counter() - start < 60.0
  assert not set(multiprocessing.active_children()) - before  # the worker was ended
  assert [r["run"] for r in read_runs(tmp_path / "out" / "runs.csv")] == ["0", "1"]
  summary = json.loads((tmp_path / "out" / "summary.json").read_text())
  assert summary["interrupted"] is True and summary["interrupted_by"] == "SIGINT"
  assert summary["finished"] == 2 and stop.value.summary == summary
  assert isinstance(stop.value, KeyboardInterrupt)


_DRIVER = """
import sys
import sweep_runs
from fesmj.sweep import SweepConfig, SweepInterrupted, run_sweep
cfg = SweepConfig(scenario="steps", duration_s=1.0, n=6, uncertainty=0.3, seed=7)
try:
  run_sweep(cfg, sys.argv[1], workers=2, plot=False, run=sweep_runs.block_from_run_1)
except SweepInterrupted as stop:
  print(stop.signal_name, stop.summary["finished"], flush=True)
  sys.exit(5)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists() or max_workers() < 2,
                    reason="reads processes from /proc; needs 2 CPUs")
@pytest.mark.parametrize("signum, to_group", [(signal.SIGTERM, False), (signal.SIGINT, True)])
def test_sigterm_and_ctrl_c_leave_no_worker_process_alive(tmp_path, monkeypatch, signum,
                                                          to_group):
  """SIGTERM to the sweep's process (as ``kill`` sends it), or SIGINT to its whole process
  group (as a terminal's Ctrl-C): the sweep ends within seconds, its workers with it, and the
  finished run stays."""
  pids = _pid_dir(tmp_path, monkeypatch)
  out = tmp_path / "out"
  env = dict(os.environ, PYTHONPATH=os.pathsep.join(
      [str(Path(sweep_runs.__file__).parent)] + sys.path))
  driver = subprocess.Popen([sys.executable, "-c", _DRIVER, str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
  try:
    deadline = time.monotonic() + 120.0
    while not (len(list(pids.glob("*.pid"))) == 2 and (out / "runs.csv").exists()):
      assert driver.poll() is None and time.monotonic() < deadline, driver.communicate()
      time.sleep(0.1)
    workers = [int(p.read_text()) for p in pids.glob("*.pid")]  # both blocked in a run
    children = _children(driver.pid)
    assert set(workers) <= set(children)
    if to_group:
      os.killpg(driver.pid, signum)
    else:
      driver.send_signal(signum)
    out_text, err_text = driver.communicate(timeout=30.0)
  finally:
    if driver.poll() is None:
      os.killpg(driver.pid, signal.SIGKILL)
  assert driver.returncode == 5 and out_text.split() == [signum.name, "1"], (out_text, err_text)
  assert "Traceback" not in err_text, err_text
  # The sweep joined its workers before it exited; its other children (multiprocessing's
  # resource tracker) end once they see it gone.
  assert not [pid for pid in workers if _alive(pid)]
  deadline = time.monotonic() + 10.0
  while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
    time.sleep(0.1)
  survivors = {pid: Path(f"/proc/{pid}/cmdline").read_bytes()[:120] for pid in children
               if _alive(pid)}
  assert not survivors, survivors
  assert [r["run"] for r in read_runs(out / "runs.csv")] == ["0"]
  summary = json.loads((out / "summary.json").read_text())
  assert summary["interrupted_by"] == signum.name and summary["finished"] == 1


def test_cli_reports_an_interrupted_sweep_in_one_line(tmp_path, capsys, monkeypatch):
  import fesmj.sweep

  def stopped(*args, **kwargs):
    raise SweepInterrupted("SIGTERM", {"finished": 3})

  monkeypatch.setattr(fesmj.sweep, "run_sweep", stopped)
  status = main(["sweep", "steps", "--n", "5", "--uncertainty", "0.2", "--json", "--out",
                 str(tmp_path / "out")])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 143 and len(err) == 1, err
  assert "interrupted (SIGTERM)" in err[0] and "3 finished of 5 runs" in err[0]


def _folder_bytes(folder):
  return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_rerun_keeps_the_previous_sweep_until_its_first_run_finishes(tmp_path, monkeypatch):
  pids = _pid_dir(tmp_path, monkeypatch)
  out = tmp_path / "out"
  cfg = SweepConfig(**{**SHORT, "n": 3})
  run_sweep(cfg, out, run=sweep_runs.quick_row)  # a finished sweep: runs.csv, summary, plot
  finished = _folder_bytes(out)
  assert set(finished) == {"runs.csv", "summary.json", "sweep.png"}
  seen_while_running = {}

  def interrupt_when_run_0_blocks():
    deadline = time.monotonic() + 120.0
    while not (pids / "run0.pid").exists() and time.monotonic() < deadline:
      time.sleep(0.05)
    seen_while_running.update(_folder_bytes(out))
    os.kill(os.getpid(), signal.SIGINT)

  threading.Thread(target=interrupt_when_run_0_blocks, daemon=True).start()
  rerun = SweepConfig(**{**SHORT, "n": 2, "seed": 8})
  with pytest.raises(SweepInterrupted) as stop:
    run_sweep(rerun, out, run=sweep_runs.block_from_run_0)
  assert stop.value.summary is None and stop.value.signal_name == "SIGINT"
  # While the rerun ran, and after it was interrupted before any result, the folder held the
  # previous sweep unchanged (the new rows went to a hidden partial file, now removed).
  assert {k: v for k, v in seen_while_running.items() if not k.startswith(".")} == finished
  assert _folder_bytes(out) == finished
  # A rerun that finishes replaces all three.
  summary = run_sweep(rerun, out, run=sweep_runs.quick_row, plot=False)
  assert summary["seed"] == 8 and set(_folder_bytes(out)) == {"runs.csv", "summary.json"}
  assert [r["note"] for r in read_runs(out / "runs.csv")] == ["quick 8"] * 2


@pytest.mark.parametrize("argv, field", [
    (["--n", "0", "--uncertainty", "0.2"], "--n=0"),
    (["--n", "-3", "--uncertainty", "0.2"], "--n=-3"),
    (["--n", "2", "--uncertainty", "1.0"], "--uncertainty=1.0"),
    (["--n", "2", "--uncertainty", "-0.1"], "--uncertainty=-0.1"),
    (["--n", "2", "--uncertainty", "0.2", "--workers", "0"], "--workers=0"),
    (["--n", "2", "--uncertainty", "0.2", "--workers", "100000"], "--workers=100000"),
    (["--n", "2", "--uncertainty", "0.2", "--workers", str(max_workers() + 1)],
     f"--workers={max_workers() + 1}"),
    (["--n", "2", "--uncertainty", "0.2", "--controller", "lqr"], "--controller='lqr'"),
    (["--n", "2", "--uncertainty", "0.2", "--backend", "analytic", "--disturbance-nm", "1"],
     "--disturbance-nm=1.0"),
])
def test_sweep_bad_input_is_one_line(tmp_path, capsys, argv, field):
  status = main(["sweep", "steps", *argv, "--out", str(tmp_path / "out")])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1 and field in err[0], err


class _Server:
  """A TCP server on 127.0.0.1 that accepts every connection and then either never answers
  (``silent``) or answers what it reads with an HTTP response (``http``)."""

  def __init__(self, kind: str):
    self.kind = kind
    self.sock = socket.create_server(("127.0.0.1", 0))
    self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
    self.accepted = 0
    self._held = []
    threading.Thread(target=self._serve, daemon=True).start()

  def _serve(self):
    while True:
      try:
        conn, _ = self.sock.accept()
      except OSError:  # closed
        return
      self.accepted += 1
      self._held.append(conn)
      if self.kind == "http":
        conn.settimeout(2.0)
        try:
          conn.recv(65536)
          conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: 13\r\n"
                       b"\r\n<html></html>")
        except OSError:
          pass

  def close(self):
    self.sock.close()
    for conn in self._held:
      conn.close()


@pytest.mark.parametrize("kind", ["nothing listening", "silent", "http"])
def test_a_scheduler_that_is_not_one_fails_fast_in_one_line_and_writes_nothing(tmp_path, capsys,
                                                                               kind):
  """Nothing on the port; a server that accepts and never answers (distributed's own client
  waits for its handshake forever); a web server (its answer read as Dask frames asked numpy
  for exbibytes): each a one-line error naming --scheduler within seconds."""
  server = None if kind == "nothing listening" else _Server(kind)
  address = "tcp://127.0.0.1:9" if server is None else server.address
  try:
    start = time.perf_counter()
    status = main(["sweep", "steps", "--n", "2", "--uncertainty", "0.2", "--out",
                   str(tmp_path / "out"), "--scheduler", address])
    elapsed = time.perf_counter() - start
  finally:
    if server is not None:
      server.close()
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1, err
  assert f"--scheduler={address!r} is not allowed" in err[0]
  assert elapsed < 15.0  # a clear error within seconds (the deadline is 6 s), not a hang
  assert server is None or server.accepted >= 1  # it did reach the server
  assert not (tmp_path / "out").exists()


def test_sweep_config_validates_directly():
  with pytest.raises(InputError, match="--uncertainty"):
    SweepConfig(uncertainty=math.nan)


def test_torque_disturbance_moves_the_knee_only_while_it_acts():
  from fesmj.tracking import run_tracking
  calm = run_tracking("steps", duration_s=2.0, record_every=10)
  pushed = run_tracking("steps", duration_s=2.0, record_every=10,
                        disturbance={"onset_frac": 0.2, "torque_nm": 3.0})  # 0.2 s to 1.2 s
  t = calm.sim.time_s
  d = pushed.sim.angle_deg - calm.sim.angle_deg
  assert abs(d[t <= 0.2]).max() == 0.0  # identical before the onset
  assert d[(t > 0.2) & (t < 1.2)].max() > 1.0  # a flexing torque flexes the knee


@pytest.mark.parametrize("key, value", [("ctrl.xi_q", "7"), ("ctrl.pulse_width_us", "250"),
                                        ("scenario.strides", "2")])
def test_bad_controller_or_scenario_override_fails_before_any_run(tmp_path, capsys, key, value):
  out = tmp_path / "sweep"
  assert main(["sweep", "steps", "--n", "2", "--uncertainty", "0.1", "--out", str(out),
               "--set", f"{key}={value}"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and key in err[0]
  assert not (out / "runs.csv").exists()


@pytest.mark.parametrize("argv, field", [
    (["--duration-s", "1e9"], "duration_s=1000000000.0 is not allowed: at most 2,000,000 physics"),
    (["--set", "ctrl.period_s=1e-12"], "ctrl.period_s=1e-12 is not allowed: an integer multiple"),
    (["--set", "scenario.duration_s=1e9"], "scenario.duration_s='1e9' is not allowed: at most "
     "2,000,000 physics"),
    (["--set", "joint.range_min_deg=100"], "joint.range_min_deg=100.0 is not allowed: at most 90"),
    (["--backend", "mujuco"], "backend='mujuco' is not allowed"),
])
def test_bad_input_is_one_line_before_any_run_and_a_finished_sweep_stays(tmp_path, capsys, argv,
                                                                         field):
  """What fesmj run refuses, a sweep refuses too, before any run and before its folder changes
  (it used to record every run as failed, exit 0, and replace the finished sweep's rows)."""
  out = tmp_path / "sweep"
  run_sweep(SweepConfig(**{**SHORT, "n": 2}), out, run=sweep_runs.quick_row)
  finished = _folder_bytes(out)
  status = main(["sweep", "steps", "--uncertainty", "0.1", "--n", "2", *argv, "--out", str(out)])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1 and field in err[0], err
  assert _folder_bytes(out) == finished
  assert main(["sweep", "steps", "--uncertainty", "0.1", "--n", "2", *argv, "--out",
               str(tmp_path / "new")]) == 2
  capsys.readouterr()
  assert not (tmp_path / "new").exists()


_HOLDER = """
import sys
import sweep_runs
from fesmj.sweep import SweepConfig, SweepInterrupted, run_sweep
cfg = SweepConfig(scenario="steps", duration_s=1.0, n=8, uncertainty=0.3, seed=1)
try:
  run_sweep(cfg, sys.argv[1], workers=1, plot=False, run=sweep_runs.block_from_run_1)
except SweepInterrupted as stop:
  print(stop.signal_name, stop.summary["finished"], flush=True)
  sys.exit(5)
"""

QUICK_RUN = ["run", "steps", "--controller", "pid", "--backend", "analytic", "--duration-s", "0.3",
             "--no-plots"]


def test_a_sweep_locks_its_folder_so_a_second_sweep_or_a_run_is_refused(tmp_path, monkeypatch,
                                                                         capsys):
  """While a sweep (in a second process) runs into a folder, a second sweep and a run into it
  are refused in one line and change nothing; the first sweep keeps its runs and summary."""
  pids = _pid_dir(tmp_path, monkeypatch)
  out = tmp_path / "swc"
  env = dict(os.environ, PYTHONPATH=os.pathsep.join(
      [str(Path(sweep_runs.__file__).parent)] + sys.path))
  first = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
  try:
    deadline = time.monotonic() + 120.0
    while not ((pids / "run1.pid").exists() and (out / "runs.csv").exists()):
      assert first.poll() is None and time.monotonic() < deadline, first.communicate()
      time.sleep(0.1)
    during = _folder_bytes(out)
    for argv in (["sweep", "steps", "--n", "2", "--seed", "2", "--uncertainty", "0.1",
                  "--duration-s", "0.3"], QUICK_RUN):
      status = main(argv + ["--out", str(out)])
      err = capsys.readouterr().err.strip().splitlines()
      assert status == 2 and len(err) == 1, err
      assert f"--out='{out}' is not allowed: a folder no other fesmj is using" in err[0], err
      assert _folder_bytes(out) == during
    first.send_signal(signal.SIGTERM)
    out_text, err_text = first.communicate(timeout=60.0)
  finally:
    if first.poll() is None:
      os.killpg(first.pid, signal.SIGKILL)
  assert first.returncode == 5 and out_text.split() == ["SIGTERM", "1"], (out_text, err_text)
  assert [r["run"] for r in read_runs(out / "runs.csv")] == ["0"]
  summary = json.loads((out / "summary.json").read_text())
  assert summary["seed"] == 1 and summary["n"] == 8 and summary["finished"] == 1


def test_a_sweep_and_a_run_never_share_a_folder(tmp_path, capsys):
  """A sweep into a run folder is refused (it wrote its files beside the run's), a run into a
  sweep folder too, each saying what the folder holds; fesmj recognises a sweep's files as its
  own, and still refuses a file it did not write in a sweep folder."""
  run_dir = tmp_path / "run"
  assert main(QUICK_RUN + ["--out", str(run_dir)]) == 0
  run_files = _folder_bytes(run_dir)
  status = main(["sweep", "steps", "--n", "2", "--uncertainty", "0.1", "--duration-s", "0.3",
                 "--out", str(run_dir)])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1, err
  assert "it holds a fesmj run result: config.json, metrics.json, timeseries.csv" \
      in err[0] and _folder_bytes(run_dir) == run_files
  sweep_dir = tmp_path / "sweep"
  run_sweep(SweepConfig(**{**SHORT, "n": 2}), sweep_dir, run=sweep_runs.quick_row)
  sweep_files = _folder_bytes(sweep_dir)
  status = main(QUICK_RUN + ["--out", str(sweep_dir)])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1, err
  assert "it holds a fesmj sweep: runs.csv, summary.json, sweep.png" in err[0], err
  assert "did not write" not in err[0] and _folder_bytes(sweep_dir) == sweep_files
  # A rerun of the sweep into its own folder is fine; a foreign file in it is refused.
  run_sweep(SweepConfig(**{**SHORT, "n": 2, "seed": 9}), sweep_dir, run=sweep_runs.quick_row)
  assert [r["note"] for r in read_runs(sweep_dir / "runs.csv")] == ["quick 9"] * 2
  (sweep_dir / "notes.txt").write_text("mine")
  with pytest.raises(InputError, match="it holds notes.txt, which fesmj did not write"):
    run_sweep(SweepConfig(**{**SHORT, "n": 2}), sweep_dir, run=sweep_runs.quick_row)
  assert (sweep_dir / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("controller", ["implicit_smc", "hosm"])
def test_a_sweeps_controller_is_told_the_nominal_patient_and_the_drawn_one_only_under_oracle(
    controller):
  # Each run's drawn plant and stimulation drive the knee; the controller's model (its twin's
  # plant) and the stimulation it is built with are the nominal ones, unless --oracle.
  import dataclasses

  from fesmj.sweep import sample_parameters
  from fesmj.tracking import prepare_run
  overrides = (("model.joint.damping_nms", "0.31"),) if controller == "implicit_smc" else ()
  cfg = SweepConfig(scenario="steps", n=3, uncertainty=0.2, seed=5, controller=controller,
                    preset="physio", duration_s=1.0, overrides=overrides)
  nominal = cfg.run_config()
  nominal_model = nominal.model if nominal.model is not None else nominal.plant
  for k in range(3):
    values = sample_parameters(cfg, k, nominal_values(cfg))[0]
    told = prepare_run(cfg.run_config(values))
    oracle = prepare_run(dataclasses.replace(cfg, oracle=True).run_config(values))
    assert told.plant.params == oracle.plant.params != nominal.plant  # the drawn patient
    assert told.stim == oracle.stim != nominal.stimulation
    assert told.controller.context.stim == nominal.stimulation
    assert oracle.controller.context.stim == oracle.stim
    if controller == "implicit_smc":  # a model-based law: its model is the nominal knee
      assert told.controller.context.plant == nominal_model
      assert told.controller.context.plant.joint.damping_nms == 0.31
      assert oracle.controller.context.plant == oracle.plant.params.with_overrides(
          {"joint.damping_nms": "0.31"})
