"""The instantaneous force envelope, equation (12) of Rengifo et al. (2010)."""

from __future__ import annotations

import numpy as np

from nmsim.muscle.curves import A_MIN, fl, fp, fv


def force_envelope(lbar, vbar, fo=1.0, a_min=A_MIN, a_max=1.0):
    """Minimal and maximal achievable tendon force, equation (12).

    ``ft_min = fp(lbar) + a_min fl(lbar) fv(vbar) fo`` and
    ``ft_max = fp(lbar) + a_max fl(lbar) fv(vbar) fo``, in N (or normalized by
    fo when ``fo = 1``, the default). ``lbar`` dimensionless, ``vbar`` in 1/s;
    arrays broadcast.

    >>> lo_, hi = force_envelope(1.5, 0.5)
    >>> round(float(lo_), 2), round(float(hi), 2)
    (1.78, 2.19)
    """
    lbar = np.asarray(lbar, dtype=float)
    passive = fp(lbar)
    active = fl(lbar) * fv(vbar)
    fo = np.asarray(fo, dtype=float)
    return (passive + a_min * active) * fo, (passive + a_max * active) * fo


def envelope_center_weight(fbar_min, fbar_max):
    """Shift (26) and weight of (27) from a normalized envelope.

    ``alpha_i = fbar_min + (fbar_max - fbar_min)/2`` and
    ``w_i = 1/(fbar_max - fbar_min)``. Dimensionless.
    """
    fbar_min = np.asarray(fbar_min, dtype=float)
    fbar_max = np.asarray(fbar_max, dtype=float)
    width = fbar_max - fbar_min
    return fbar_min + 0.5 * width, 1.0 / width
