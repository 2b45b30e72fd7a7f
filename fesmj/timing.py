"""Timing measured interleaved: variants timed between runs of a reference in the same rounds,
so that a noisy machine moves both sides of each ratio alike (``fesmj bench`` and its
environments' rows).

May use: the standard library.
"""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["Measurement", "interleaved_rounds"]

#: A measurement: each call measures once and returns a time (any unit, the same for a
#: reference and its variants).
Measurement = Callable[[], float]


def interleaved_rounds(groups: dict[str, tuple[Measurement | None, dict[str, Measurement]]],
                       rounds: int) -> dict[str, dict[str, Any]]:
  """Runs ``rounds`` rounds; in each, every group in turn measures its reference, then each
  variant followed by the reference again: ``ref, v1, ref, v2, ..., vk, ref``.

  Args:
    groups: name -> (reference, {variant name: measurement}); a measurement returns a time
      (any unit, the same for the reference and its variants). A group without a reference
      (None) only measures its variants, in the same turn of the round.
    rounds: >= 1.

  Returns:
    name -> ``{"reference": [every reference time, in order], "times": {variant: [one per
    round]}, "ratios": {variant: [one per round]}}``; a variant's ratio in a round is its time
    over the mean of the two reference times measured just before and just after it, so that
    a machine that speeds up or slows down, between rounds or within one, moves both sides of
    the ratio alike. Groups without a reference have no ratios.
  """
  out: dict[str, dict[str, Any]] = {
      name: {"reference": [], "times": {v: [] for v in variants},
             "ratios": {v: [] for v in variants} if reference is not None else {}}
      for name, (reference, variants) in groups.items()}
  for _ in range(rounds):
    for name, (reference, variants) in groups.items():
      record = out[name]
      before = None
      if reference is not None:
        before = reference()
        record["reference"].append(before)
      for variant, measure in variants.items():
        time_taken = measure()
        record["times"][variant].append(time_taken)
        if reference is not None:
          after = reference()
          record["reference"].append(after)
          record["ratios"][variant].append(time_taken / (0.5 * (before + after)))
          before = after
  return out
