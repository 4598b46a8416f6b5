"""The report's toy signal (section IV.A) in closed form.

``y*(t) = sin(2 pi t) + 0.25 cos(4 pi t + 0.77) + 0.1 sin(6 pi t + 3.0)``, period 1 s.
"""

from __future__ import annotations

import jax.numpy as jnp

#: Period of the toy signal, seconds.
PERIOD = 1.0
#: DMP time scale whose limit cycle has the toy's period (tau dphi = 1: T = 2 pi tau).
TAU = PERIOD / (2.0 * jnp.pi)
#: The report's value; under tau dphi = 1 it gives a 1.2265 s period (see README).
REPORT_TAU = 0.1952

_TERMS = ((1.0, 2 * jnp.pi, 0.0, "sin"), (0.25, 4 * jnp.pi, 0.77, "cos"),
          (0.1, 6 * jnp.pi, 3.0, "sin"))


def toy_signal(t):
    """Position, velocity and acceleration of y*(t); each shaped like ``t``."""
    t = jnp.asarray(t)
    y = yd = ydd = jnp.zeros_like(t)
    for a, w, p, kind in _TERMS:
        phase = w * t + p
        s, c = jnp.sin(phase), jnp.cos(phase)
        if kind == "sin":
            y, yd, ydd = y + a * s, yd + a * w * c, ydd - a * w**2 * s
        else:
            y, yd, ydd = y + a * c, yd - a * w * s, ydd - a * w**2 * c
    return y, yd, ydd
