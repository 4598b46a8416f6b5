"""Basis functions: centres, widths from the overlap, normalisation."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxdmp.dmp import basis


@pytest.mark.parametrize("overlap", [0.1, 0.5, 0.9])
def test_each_gaussian_has_the_overlap_at_its_neighbours_centre(overlap):
    c = basis.gaussian_centres(10, np.log(100.0))
    h = basis.gaussian_widths(c, overlap)
    psi = np.asarray(basis.gaussian(jnp.asarray(c[1:]), jnp.asarray(c), jnp.asarray(h)))
    np.testing.assert_allclose(psi[np.arange(9), np.arange(9)], overlap, rtol=1e-5)
    np.testing.assert_allclose(np.diag(np.asarray(basis.gaussian(
        jnp.asarray(c), jnp.asarray(c), jnp.asarray(h)))), 1.0)


def test_gaussian_centres_are_evenly_spaced_in_time():
    alpha_x = np.log(100.0)
    c = basis.gaussian_centres(5, alpha_x)
    t = -np.log(c) / alpha_x  # x(t) = exp(-alpha_x t), tau = 1
    np.testing.assert_allclose(t, np.linspace(0.0, 1.0, 5), atol=1e-12)
    assert c[0] == 1.0 and np.isclose(c[-1], 0.01)


@pytest.mark.parametrize("overlap", [0.2, 0.5])
def test_von_mises_is_periodic_with_the_overlap_between_neighbours(overlap):
    k = 8
    c = basis.von_mises_centres(k)
    h = basis.von_mises_width(k, overlap)
    np.testing.assert_allclose(c, 2 * np.pi * np.arange(k) / k)
    psi = np.asarray(basis.von_mises(jnp.asarray(c[1:2]), jnp.asarray(c), h))[0]
    np.testing.assert_allclose(psi[0], overlap, rtol=1e-5)
    phi = jnp.linspace(0.0, 2 * np.pi, 7)
    np.testing.assert_allclose(basis.von_mises(phi, c, h), basis.von_mises(phi + 2 * np.pi, c, h),
                               atol=1e-5)


def test_normalise_sums_to_one_and_is_zero_far_from_every_centre():
    psi = jnp.asarray([[0.2, 0.3, 0.5], [1e-3, 0.0, 1e-3], [0.0, 0.0, 0.0]])
    out = np.asarray(basis.normalise(psi))
    np.testing.assert_allclose(out[:2].sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(out[2], 0.0)  # no 0/0
