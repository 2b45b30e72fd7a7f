"""Monte Carlo sweeps: seeded draws, identical results on 1 or 2 workers and on Dask, failed
samples, interruption, bad input. Runs are short (1 s of the steps scenario)."""

import json
import math
import time

import pytest

from fesmj.cli import main
from fesmj.errors import InputError
from fesmj.sweep import PARAMETERS, SweepConfig, _nominal, read_runs, run_sweep, sample_parameters

SHORT = dict(scenario="steps", duration_s=1.0, n=4, uncertainty=0.3, seed=7)
METRICS = ("rms_error_deg", "max_abs_error_deg", "peak_current_q_ma", "charge_h_mc")


def test_draws_are_seeded_uniform_and_within_the_band():
  cfg = SweepConfig(**SHORT)
  nominal = _nominal(cfg)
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
  one = run_sweep(cfg, tmp_path / "one", workers=1)
  two = run_sweep(cfg, tmp_path / "two", workers=2)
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
  assert summary["scheduler"].startswith("tcp://") and summary["ok"] == 4
  a, b = _rows(tmp_path / "local"), _rows(tmp_path / "dask")
  for k in a:
    for key in PARAMETERS + METRICS:
      assert a[k][key] == b[k][key], (k, key)


@pytest.mark.parametrize("fault, error", [("raise:1", "RuntimeError: injected fault in run 1"),
                                          ("crash:2", "worker process died")])
def test_a_failing_sample_is_marked_and_the_sweep_completes(tmp_path, monkeypatch, fault, error):
  monkeypatch.setenv("FESMJ_SWEEP_FAULT", fault)
  summary = run_sweep(SweepConfig(**SHORT), tmp_path, workers=2)
  rows = _rows(tmp_path)
  failed = int(fault.split(":")[1])
  assert sorted(rows) == [0, 1, 2, 3]
  assert rows[failed]["status"] == "failed" and error in rows[failed]["error"]
  assert all(rows[k]["status"] == "ok" for k in rows if k != failed)
  assert summary["failed"] == 1 and summary["ok"] == 3


def test_an_interrupted_sweep_keeps_the_finished_runs(tmp_path):
  def interrupt_after_two(done, total):
    if done == 2:
      raise KeyboardInterrupt

  with pytest.raises(KeyboardInterrupt):
    run_sweep(SweepConfig(**SHORT), tmp_path, workers=1, progress=interrupt_after_two)
  assert len(read_runs(tmp_path / "runs.csv")) == 2
  summary = json.loads((tmp_path / "summary.json").read_text())
  assert summary["interrupted"] is True and summary["finished"] == 2


@pytest.mark.parametrize("argv, field", [
    (["--n", "0", "--uncertainty", "0.2"], "--n=0"),
    (["--n", "-3", "--uncertainty", "0.2"], "--n=-3"),
    (["--n", "2", "--uncertainty", "1.0"], "--uncertainty=1.0"),
    (["--n", "2", "--uncertainty", "-0.1"], "--uncertainty=-0.1"),
    (["--n", "2", "--uncertainty", "0.2", "--workers", "0"], "--workers=0"),
    (["--n", "2", "--uncertainty", "0.2", "--controller", "lqr"], "--controller='lqr'"),
    (["--n", "2", "--uncertainty", "0.2", "--backend", "analytic", "--disturbance-nm", "1"],
     "--disturbance-nm=1.0"),
])
def test_sweep_bad_input_is_one_line(tmp_path, capsys, argv, field):
  status = main(["sweep", "steps", *argv, "--out", str(tmp_path / "out")])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1 and field in err[0], err


def test_unreachable_scheduler_fails_fast_and_writes_nothing(tmp_path, capsys):
  start = time.perf_counter()
  status = main(["sweep", "steps", "--n", "2", "--uncertainty", "0.2", "--out",
                 str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9"])
  elapsed = time.perf_counter() - start
  err = capsys.readouterr().err
  assert status == 2 and "--scheduler='tcp://127.0.0.1:9' is not allowed" in err
  assert elapsed < 15.0  # a clear error within seconds, not a hang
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
