"""Arithmetic without BLAS (fesmj.exact): the least squares the gait reference is fitted with."""

import math

import numpy as np

from fesmj.exact import fourier_basis, fsum_dot, householder_least_squares


def test_householder_least_squares_recovers_an_exact_solution_and_matches_lstsq():
  rng = np.random.default_rng(4)
  a = rng.normal(size=(40, 7))
  truth = np.array([1.5, -2.25, 0.125, 3.0, -0.5, 7.75, -4.0])  # distinct, so a swap shows
  coef = householder_least_squares(a.tolist(), (a @ truth).tolist())
  assert np.max(np.abs(np.array(coef) - truth)) < 1e-12
  y = rng.normal(size=40)  # inconsistent: the normal equations' solution
  coef = np.array(householder_least_squares(a.tolist(), y.tolist()))
  reference = np.linalg.lstsq(a, y, rcond=None)[0]
  assert np.max(np.abs(coef - reference)) < 1e-12
  assert np.max(np.abs(a.T @ (a @ coef - y))) < 1e-11  # the residual is orthogonal to A


def test_fsum_dot_is_the_correctly_rounded_sum_and_the_basis_its_formula():
  assert fsum_dot([1e16, 1.0, -1e16], [1.0, 1.0, 1.0]) == 1.0  # naive order gives 0.0
  rows = fourier_basis([0.0, 0.3], 2.0, 2)
  w = math.pi
  assert rows[1] == [1.0, math.cos(w * 0.3), math.cos(2 * w * 0.3), math.sin(w * 0.3),
                     math.sin(2 * w * 0.3)]
  assert rows[0] == [1.0, 1.0, 1.0, 0.0, 0.0]
