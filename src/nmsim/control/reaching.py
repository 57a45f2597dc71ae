"""Reaching in hand space: a straight minimum-jerk path of a point on the body,
turned into the joint motion the cascade tracks.

The point (a hand, a marker: any point fixed in a frame of the model) moves from
where it is at ``q_start`` by ``displacement`` (m, in the ground frame) along a
straight line with the minimum-jerk profile of Flash and Hogan (1985),
``x(t) = x0 + d (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / move_time``, then holds.
Inverse kinematics turns each sample of that path into the coordinates
(:func:`inverse_kinematics`): damped least squares on the task rows (``axes``,
the ground's x and y for the planar arms), the posture ``q_start`` a secondary task
in the null space where the chain is redundant. The samples become a
:class:`~nmsim.control.trajectory.SampledTrajectory`, which the closed loop
differentiates smoothly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nmsim.errors import OptionValueError


def minimum_jerk(x0, x1, move_time, t):
    """The point's ``(x, xd, xdd)`` (n_t, 3) m, m/s, m/s^2 at times ``t`` (s) along
    the straight minimum-jerk path from ``x0`` to ``x1`` (3,) m in ``move_time`` s
    (Flash and Hogan 1985), at rest at ``x1`` after it."""
    t = np.asarray(t, dtype=float)
    s = np.clip(t / move_time, 0.0, 1.0)[:, None]
    moving = (t < move_time)[:, None]
    d = np.asarray(x1, dtype=float) - np.asarray(x0, dtype=float)
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / move_time
    ddp = (60 * s - 180 * s**2 + 120 * s**3) / move_time**2
    return np.asarray(x0, dtype=float) + d * p, np.where(moving, d * dp, 0.0), np.where(moving, d * ddp, 0.0)


def inverse_kinematics(model, frame, point, targets, q_init, *, axes=(0, 1), posture=None, damping=1e-6,
                       tol=1e-10, null_tol=1e-9, max_iter=300):
    """The coordinates (n_t, n) that put ``point`` (3,) m, fixed in ``frame``, at each
    row of ``targets`` (n_t, 3) m (ground frame; only the components ``axes`` are the
    task), each solve warm started from the last, the first from ``q_init``.

    Each iteration is a damped least-squares step on the task,
    ``dq = J^T (J J^T + damping I)^-1 e`` (J the task rows of
    :meth:`nmsim.Model.point_jacobian`, e the task error, m), plus the step toward
    ``posture`` (default ``q_init``) projected on the task's null space,
    ``(I - J^+ J)(posture - q)``: the solution closest to the posture where the chain is
    redundant. Stops when the task error is below ``tol`` m and the null-space step
    below ``null_tol`` (rad or m); a sample that does not converge in ``max_iter`` iterations (out of
    reach, a singular posture) is an OptionValueError naming it."""
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    axes = list(axes)
    q = np.asarray(q_init, dtype=float).copy()
    post = q.copy() if posture is None else np.asarray(posture, dtype=float)
    n = q.size
    out = np.empty((targets.shape[0], n))
    for k, x in enumerate(targets):
        for it in range(max_iter):
            e = (x - model.point_position(q, frame, point))[axes]
            J = model.point_jacobian(q, frame, point)[axes]
            JJ = J @ J.T
            step = J.T @ np.linalg.solve(JJ + damping * np.eye(len(axes)), e)
            null = post - q
            null = null - J.T @ np.linalg.solve(JJ, J @ null) if n > len(axes) else 0.0 * null
            q = q + step + null
            if np.abs(e).max() < tol and np.abs(null).max() < null_tol:
                break
        else:
            raise OptionValueError(f"inverse kinematics of {frame!r}'s point {list(point)} did not converge at "
                                   f"target {k} ({x.tolist()} m): task error {np.abs(e).max():.2e} m after "
                                   f"{max_iter} iterations (out of reach, or a singular posture)")
        out[k] = q
    return out


@dataclass(frozen=True)
class HandReach:
    """A reach of ``point`` (m, fixed in ``frame``) from where it is at ``q_start``
    (rad or m, one per coordinate) by ``displacement`` (2 or 3 numbers, m, ground frame;
    2: x and y) in ``move_time`` s, then a hold of ``hold_time`` s. ``axes``: the
    ground axes that make the task (default x, y: the plane of motion of the built-in
    arms; give (0, 1, 2) for a 3-D reach)."""

    frame: str
    q_start: tuple
    displacement: tuple
    point: tuple = (0.0, 0.0, 0.0)
    move_time: float = 0.5
    hold_time: float = 0.3
    axes: tuple = (0, 1)

    def __post_init__(self):
        d = np.asarray(self.displacement, dtype=float).ravel()
        if d.size not in (2, 3) or not np.all(np.isfinite(d)):
            raise OptionValueError(f"displacement must be 2 or 3 finite numbers (m), got {self.displacement!r}")
        object.__setattr__(self, "displacement", tuple(float(x) for x in np.pad(d, (0, 3 - d.size))))
        object.__setattr__(self, "q_start", tuple(float(x) for x in np.asarray(self.q_start, dtype=float).ravel()))
        object.__setattr__(self, "point", tuple(float(x) for x in np.asarray(self.point, dtype=float).ravel()))
        for name in ("move_time", "hold_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise OptionValueError(f"{name} must be a finite number >= 0 (s), got {v!r}")
        if not self.move_time > 0:
            raise OptionValueError(f"move_time must be > 0 (s), got {self.move_time!r}")

    @property
    def duration(self) -> float:
        return self.move_time + self.hold_time

    def hand_path(self, model, t):
        """The desired ``(x, xd, xdd)`` (n_t, 3) of the point at times ``t`` (s)."""
        x0 = model.point_position(np.array(self.q_start), self.frame, self.point)
        return minimum_jerk(x0, x0 + np.array(self.displacement), self.move_time, t)

    def trajectory(self, model, rate=200.0):
        """The joint motion (:class:`~nmsim.control.trajectory.SampledTrajectory`) from
        the inverse kinematics of the path sampled at ``rate`` Hz over the reach and hold
        (its quintic spline interpolates the smooth joint path between the samples)."""
        from nmsim.control.trajectory import SampledTrajectory

        if len(self.q_start) != model.n_coordinates:
            raise OptionValueError(f"q_start has {len(self.q_start)} values, model {model.name!r} has "
                                   f"{model.n_coordinates} coordinates ({', '.join(model.coordinate_names)})")
        t = np.arange(int(round(self.duration * rate)) + 1) / rate
        x, _, _ = self.hand_path(model, t)
        q = inverse_kinematics(model, self.frame, self.point, x, self.q_start, axes=self.axes)
        return SampledTrajectory(t, q)

    def describe(self) -> dict:
        return {"kind": "hand reach", "frame": self.frame, "point_m": list(self.point),
                "q_start": list(self.q_start), "displacement_m": list(self.displacement),
                "move_time_s": self.move_time, "hold_time_s": self.hold_time, "axes": list(self.axes)}


def point_path(model, frame, point, q, qdot=None):
    """The path of ``point`` (m, fixed in ``frame``) in ground: positions (..., 3) m at the
    coordinates ``q`` (..., n), and with ``qdot`` the velocities ``J(q) qdot`` (..., 3) m/s;
    NaN where q (or qdot) is not finite (after a run's stop)."""
    q = np.asarray(q, dtype=float)
    pos = np.full(q.shape[:-1] + (3,), np.nan)
    vel = None if qdot is None else np.full_like(pos, np.nan)
    for idx in np.ndindex(q.shape[:-1]):
        if np.all(np.isfinite(q[idx])) and (qdot is None or np.all(np.isfinite(qdot[idx]))):
            pos[idx] = model.point_position(q[idx], frame, point)
            if qdot is not None:
                vel[idx] = model.point_jacobian(q[idx], frame, point) @ qdot[idx]
    return pos if qdot is None else (pos, vel)


def add_hand_variables(ds, model, frame, point, reach=None):
    """Add the point's path to the result ``ds``: ``hand_position`` and ``hand_velocity``
    (time, xyz; m and m/s in ground, from ``q`` and ``J(q) qdot``) and, with ``reach``
    (:class:`HandReach`), the desired ``hand_position_des``."""
    pos, vel = point_path(model, frame, point, ds["q"].values, ds["qdot"].values)
    ds = ds.assign_coords(xyz=np.array(["x", "y", "z"]))
    where = f"point {list(point)} m of {frame!r}"
    ds["hand_position"] = (("time", "xyz"), pos, {"units": "m", "long_name": f"position of {where}, ground frame"})
    ds["hand_velocity"] = (("time", "xyz"), vel, {"units": "m/s", "long_name": f"velocity of {where}, ground frame"})
    if reach is not None:
        ds["hand_position_des"] = (("time", "xyz"), reach.hand_path(model, ds["time"].values)[0],
                                   {"units": "m", "long_name": f"desired position of {where} (minimum jerk)"})
        ds.attrs["reach"] = __import__("json").dumps(reach.describe())
    return ds


def reach(model, reach_spec: HandReach, *, criterion=27, **options):
    """Simulate ``reach_spec`` (:class:`HandReach`) on ``model`` in closed loop
    (:func:`nmsim.simulate`, ``options`` passed on: gains, ``perturbation``, delays, noise)
    over the reach and the hold; the result carries ``hand_position``,
    ``hand_velocity`` and ``hand_position_des`` next to q.

    >>> import nmsim
    >>> from nmsim.control.reaching import HandReach, reach
    >>> r = HandReach("r_ulna_radius_hand", (-0.2, 1.3), (0.0, 0.1), point=(0, -0.23559, 0), move_time=0.5,
    ...               hold_time=0.2)
    >>> ds = reach("arm26", r, criterion=27, kf=40.0)
    >>> bool(abs(ds.hand_position - ds.hand_position_des).sel(xyz=["x", "y"]).max() < 0.005)
    True
    """
    from nmsim.models.loader import load_model
    from nmsim.simulation.api import simulate

    m = load_model(model)
    ds = simulate(m, criterion=criterion, trajectory=reach_spec.trajectory(m), duration=reach_spec.duration,
                  **options)
    return add_hand_variables(ds, m, reach_spec.frame, reach_spec.point, reach_spec)
