"""The whole chain's joint arrays from the moving joints' samples: the one scatter that the
inverse-dynamics kernels (rnea.py, rnea3d.py) and the estimator's kernel share."""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def scatter_moving(theta, thetad, thetadd, moving, q, qd, qdd):
    """One sample's moving-joint values into the whole chain's arrays (fixed joints keep
    theirs)."""
    for j in range(moving.shape[0]):
        theta[moving[j]] = q[j]
        thetad[moving[j]] = qd[j]
        thetadd[moving[j]] = qdd[j]
