"""The instantaneous force envelope, equation (12) of Rengifo et al. (2010)."""

from __future__ import annotations

import numpy as np
from numba import vectorize

from nmsim.muscle.families import rengifo2010 as _r


@vectorize(["float64(float64, float64)"], cache=True)
def _passive(lbar, vbar):
    return _r.envelope_curves(lbar, vbar)[2]


@vectorize(["float64(float64, float64)"], cache=True)
def _active(lbar, vbar):
    return _r.envelope_curves(lbar, vbar)[3]


def force_envelope(lbar, vbar, fo=1.0, a_min=_r.A_MIN, a_max=1.0):
    """Minimal and maximal achievable tendon force, equation (12).

    ``ft_min = fp(lbar) + a_min fl(lbar) fv(vbar) fo`` and
    ``ft_max = fp(lbar) + a_max fl(lbar) fv(vbar) fo``, in N (or normalized by
    fo when ``fo = 1``, the default). ``lbar`` dimensionless, ``vbar`` in 1/s;
    arrays broadcast. The terms come from the compiled
    :func:`nmsim.muscle.families.rengifo2010.envelope_curves`.

    >>> lo_, hi = force_envelope(1.5, 0.5)
    >>> round(float(lo_), 2), round(float(hi), 2)
    (1.78, 2.19)
    """
    passive, active = _passive(lbar, vbar), _active(lbar, vbar)
    fo = np.asarray(fo, dtype=float)
    return (passive + a_min * active) * fo, (passive + a_max * active) * fo
