"""Basis functions of the forcing term.

Two families, both normalised in the forcing term (``psi / sum(psi)``):

* Gaussian, for discrete DMPs, on the exponential phase ``x`` in (0, 1]:
  ``psi_i(x) = exp(-h_i (x - c_i)^2)``, centres spaced evenly in *time*
  (``c_i = exp(-alpha_x * i / (K - 1))``).
* von Mises, for rhythmic DMPs, on the periodic phase ``phi`` in [0, 2 pi):
  ``psi_i(phi) = exp(h (cos(phi - c_i) - 1))``, centres ``c_i = 2 pi i / K``
  (report eq. 5, with the ``- 1`` inside the bracket so that ``psi_i(c_i) = 1``).

Widths are set by one number, ``overlap``: the activation of a basis function at
the centre of its neighbour (0.5 by default).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

Array = jnp.ndarray

#: Added to the sum of activations before normalising, so that a phase far from
#: every centre gives a zero forcing term instead of 0/0.
_EPS = 1e-10


def gaussian_centres(n_basis: int, alpha_x: float) -> np.ndarray:
    """Centres in phase of Gaussians spaced evenly in time, shape (n_basis,)."""
    s = np.linspace(0.0, 1.0, n_basis) if n_basis > 1 else np.zeros(1)
    return np.exp(-alpha_x * s)


def gaussian_widths(centres: np.ndarray, overlap: float) -> np.ndarray:
    """Precisions ``h_i`` such that ``psi_i(c_{i+1}) = overlap``, shape (n_basis,)."""
    if centres.size == 1:
        return np.ones(1)
    gaps = np.abs(np.diff(centres))
    gaps = np.append(gaps, gaps[-1])
    return -np.log(overlap) / gaps**2


def von_mises_centres(n_basis: int) -> np.ndarray:
    """Centres ``2 pi i / K`` in [0, 2 pi), shape (n_basis,)."""
    return 2.0 * np.pi * np.arange(n_basis) / n_basis


def von_mises_width(n_basis: int, overlap: float) -> float:
    """Precision ``h`` such that ``psi_i(c_{i+1}) = overlap`` (one ``h`` for all)."""
    if n_basis == 1:
        return 1.0
    return float(-np.log(overlap) / (1.0 - np.cos(2.0 * np.pi / n_basis)))


def gaussian(x: Array, centres: Array, widths: Array) -> Array:
    """Gaussian activations, shape ``x.shape + (n_basis,)``."""
    return jnp.exp(-widths * (x[..., None] - centres) ** 2)


def von_mises(phi: Array, centres: Array, width: float) -> Array:
    """von Mises activations, shape ``phi.shape + (n_basis,)``."""
    return jnp.exp(width * (jnp.cos(phi[..., None] - centres) - 1.0))


def normalise(psi: Array) -> Array:
    """``psi / sum(psi)`` over the last axis (the basis functions)."""
    return psi / (jnp.sum(psi, axis=-1, keepdims=True) + _EPS)
