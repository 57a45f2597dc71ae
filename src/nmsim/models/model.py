"""The immutable, validated in-memory model (the pinocchio-style "Model").

A :class:`Model` is built only by :func:`nmsim.models.load_model` from a TOML
model file (or the text of one), after validation. Arrays are read-only and in
SI units: kg, m, kg m^2, N, s, rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ANGLE_REFERENCES = ("horizontal", "hanging")


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Model:
    """A planar musculoskeletal chain with Hill-type musculotendon units.

    Attributes (n_s segments, n_j joints, n_m muscles):

    - ``name``; ``gravity`` (m/s^2); ``angle_reference`` ("horizontal": joint
      angles from the horizontal; "hanging": from the downward vertical).
    - segments: ``segment_names``, ``mass`` (kg), ``length`` (m), ``com`` (m, from
      the proximal joint), ``inertia`` (kg m^2, about the centre of mass).
    - joints: ``joint_names``, ``q_rest`` (rad), the posture of (15).
    - muscles: ``muscle_names``, ``fo`` (N), ``lo`` (m), ``ls`` (m), ``Kt`` (-),
      ``tau_a`` (s), ``tau_d`` (s), ``lmt_rest`` (m) of (15).
    - ``moment_arms``: the constant matrix R of (14), n_j x n_m (m).
    - ``source``: the TOML text the model was loaded from; ``path``: its file or
      ``"builtin:NAME"``.
    """

    name: str
    gravity: float
    angle_reference: str
    segment_names: tuple[str, ...]
    mass: np.ndarray
    length: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    joint_names: tuple[str, ...]
    q_rest: np.ndarray
    muscle_names: tuple[str, ...]
    fo: np.ndarray
    lo: np.ndarray
    ls: np.ndarray
    Kt: np.ndarray
    tau_a: np.ndarray
    tau_d: np.ndarray
    lmt_rest: np.ndarray
    moment_arms: np.ndarray
    source: str = field(default="", repr=False)
    path: str = ""

    def __post_init__(self):
        for name in ("mass", "length", "com", "inertia", "q_rest", "fo", "lo", "ls",
                     "Kt", "tau_a", "tau_d", "lmt_rest", "moment_arms"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_muscles(self) -> int:
        return len(self.muscle_names)

    def replace(self, **changes) -> "Model":
        """A copy with some fields changed, re-validated through the loader.

        Muscle parameters accept a scalar (applied to all muscles) or an array.
        ``source`` is regenerated so the copy still round-trips to TOML.

        >>> from nmsim import load_model
        >>> m = load_model("rengifo2010").replace(Kt=30.0)
        >>> float(m.Kt[0])
        30.0
        """
        from nmsim.models.loader import model_from_dict, model_to_dict

        d = model_to_dict(self)
        for key, value in changes.items():
            if key in ("name", "gravity", "angle_reference"):
                d[key] = value
            elif key == "moment_arms":
                d["moment_arms"] = np.asarray(value, dtype=float).tolist()
            elif key in ("fo", "lo", "ls", "Kt", "tau_a", "tau_d", "lmt_rest"):
                vals = np.broadcast_to(np.asarray(value, dtype=float), (self.n_muscles,))
                for mus, v in zip(d["muscles"], vals):
                    mus[key] = float(v)
            elif key in ("mass", "length", "com", "inertia"):
                vals = np.broadcast_to(np.asarray(value, dtype=float), (len(self.segment_names),))
                for seg, v in zip(d["segments"], vals):
                    seg[key] = float(v)
            elif key == "q_rest":
                vals = np.broadcast_to(np.asarray(value, dtype=float), (self.n_joints,))
                for jnt, v in zip(d["joints"], vals):
                    jnt[key] = float(v)
            else:
                raise TypeError(f"Model.replace() got an unexpected field {key!r}")
        return model_from_dict(d, origin=f"{self.path} (modified)")
