"""Local execution of a sweep's runs and its interrupts: a pool of spawned worker processes
(a dead worker's unfinished runs retried one per fresh process), ended at once on an error or
a signal; SIGINT and SIGTERM as :class:`SweepInterrupted`, handled only around the sweep.

May use: :mod:`fesmj.sweep.config`, :mod:`fesmj.sweep.runs`, the standard library
(concurrent.futures, multiprocessing, signal).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterable

from fesmj.sweep.config import SweepConfig
from fesmj.sweep.runs import checked_row, failed_row

__all__ = ["SweepInterrupted", "Interrupts", "max_workers", "run_local"]


class SweepInterrupted(KeyboardInterrupt):
  """A sweep ended early by Ctrl-C (SIGINT) or SIGTERM (:mod:`fesmj.sweep`).

  Attributes:
    signal_name: ``"SIGINT"`` or ``"SIGTERM"``.
    summary: the summary written for the runs that had finished, or None when none had (the
      folder was then left as it was).
  """

  def __init__(self, signal_name: str, summary: dict[str, Any] | None = None):
    super().__init__(signal_name)
    self.signal_name = signal_name
    self.summary = summary


class Interrupts:
  """SIGINT and SIGTERM raise :class:`SweepInterrupted` inside the with-block; the previous
  handlers are restored on exit. Python lets only the main thread set handlers, so elsewhere
  this does nothing (and no signal reaches that thread anyway).

  A signal is raised once: the sweep is then ending, and a second Ctrl-C must not cut short the
  ending of the workers or the writing of the results. Inside ``held()``, and after ``hold()``,
  a signal waits in ``pending`` instead, so that a row is never half committed.
  """

  def __init__(self):
    self._previous: dict[int, Any] = {}
    self._holding = False
    self._fired = False
    self.pending: str | None = None

  def __enter__(self) -> "Interrupts":
    if threading.current_thread() is threading.main_thread():
      for signum in (signal.SIGINT, signal.SIGTERM):
        self._previous[signum] = signal.signal(signum, self._handle)
    return self

  def __exit__(self, *exc_info) -> None:
    for signum, handler in self._previous.items():
      # None: a handler set outside Python; the default is the closest one can restore.
      signal.signal(signum, signal.SIG_DFL if handler is None else handler)
    self._previous.clear()

  def _handle(self, signum: int, frame) -> None:
    if self._fired:
      return
    if self._holding:
      self.pending = self.pending or signal.Signals(signum).name
      return
    self._fired = True
    raise SweepInterrupted(signal.Signals(signum).name)

  def hold(self) -> None:
    """From now on a signal waits in ``pending``."""
    self._holding = True

  @contextlib.contextmanager
  def held(self):
    self._holding = True
    try:
      yield
    finally:
      self._holding = False
    if self.pending is not None and not self._fired:
      self._fired = True
      raise SweepInterrupted(self.pending)


def max_workers() -> int:
  """The most local worker processes a sweep takes: the CPUs this process may run on. A run is
  single-threaded and CPU-bound, so more processes than CPUs only slow every run down, and each
  one holds its own MuJoCo, numba and compiled code in memory."""
  try:
    return len(os.sched_getaffinity(0))
  except AttributeError:  # not on Linux
    return os.cpu_count() or 1


def _ignore_sigint() -> None:
  """Worker initializer: a terminal's Ctrl-C reaches the whole process group; the parent alone
  handles it (it cancels the queued runs and terminates the workers)."""
  signal.signal(signal.SIGINT, signal.SIG_IGN)


def _end_pool(pool: ProcessPoolExecutor) -> None:
  """Cancels the runs not started and terminates the worker processes now (the runs they were
  doing are lost), instead of waiting for every queued run as ``shutdown`` does."""
  # ProcessPoolExecutor offers no public way to end its workers before Python 3.14
  # (terminate_workers); its process table is the one handle on them.
  processes = list((getattr(pool, "_processes", None) or {}).values())
  pool.shutdown(wait=False, cancel_futures=True)
  for process in processes:
    process.terminate()
  for process in processes:
    process.join(timeout=5.0)
    if process.is_alive():
      process.kill()
      process.join()


@contextlib.contextmanager
def _pool(workers: int, context):
  """A process pool that is ended at once (``_end_pool``) when the block is left, by an
  exception, an interrupt, the closing of the generator using it, or normally.

  Normally every run submitted has returned its row by then (``run_local`` leaves the block
  only after the last one), so the workers are idle: they are terminated rather than shut down
  gracefully. A graceful shutdown waits for each worker's interpreter to tear down MuJoCo, numba
  and LLVM, about 0.4 s on this machine, all of it after the last run, so serial time that the
  sweep's wall clock pays once whatever the number of workers (issue 22: it was part of where a
  second worker's gain went)."""
  pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_ignore_sigint)
  try:
    yield pool
  finally:
    _end_pool(pool)


def run_local(cfg: SweepConfig, indices: list[int], workers: int,
           run: Callable[[SweepConfig, int], dict[str, Any]]) -> Iterable[dict[str, Any]]:
  import multiprocessing
  context = multiprocessing.get_context("spawn")
  pending = list(indices)
  with _pool(workers, context) as pool:
    futures = {pool.submit(run, cfg, i): i for i in pending}
    try:
      for future in as_completed(futures):
        index = futures[future]
        try:
          row = checked_row(cfg, index, future.result())
        except BrokenProcessPool:
          raise
        except Exception as err:  # the run function raised: that run failed, the sweep goes on
          row = failed_row(cfg, index, err)
        pending.remove(index)
        yield row
    except BrokenProcessPool:
      pass
  # A worker died and took the pool with it: retry what is left one per fresh process, which
  # isolates the run that crashes.
  for index in list(pending):
    with _pool(1, context) as pool:
      try:
        row = checked_row(cfg, index, pool.submit(run, cfg, index).result())
      except BrokenProcessPool:
        row = failed_row(cfg, index, "the worker process died while running this sample")
      except Exception as err:
        row = failed_row(cfg, index, err)
    yield row
