"""The packed forms the compiled kernel reads (pinocchio's Model/Data split).

- :class:`PackedModel`: one immutable model as a NamedTuple of arrays: the
  skeleton (the joint tree :class:`nmsim.skeleton.tree.Tree` and the map from
  the independent coordinates to its coordinates,
  :class:`nmsim.skeleton.reduction.Reduction`), the paths
  (:class:`nmsim.geometry.paths.PathTable`), the muscle table (one row of
  family parameters per muscle, :meth:`MuscleFamily.packed_row
  <nmsim.muscle.families.base.MuscleFamily.packed_row>`, padded with zeros to
  the longest row of the model's own muscles), the family code of each
  muscle (:data:`nmsim.muscle.families.dispatch.FAMILY_CODES`) and the box of
  joint angles where the paths are valid.
- :class:`PackedSettings`: the run options the kernel needs.
- :class:`Outputs`: the preallocated result arrays, with a leading run axis
  (a single run is a batch of one), named as the Dataset's variables.
- :class:`Work`: the per-run workspace, allocated once before the time loop.

Nothing here is laid out by hand: every index comes from a tuple of names.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from nmsim.control.force_sharing.criteria import N_STATE
from nmsim.control.force_sharing.qp import qp_work_size
from nmsim.control.inner_loop import INNER_MODE_CODES
from nmsim.io.limits import ALWAYS_RECORDED, OUTPUT_DTYPES, OUTPUT_SHAPES, output_bytes  # noqa: F401
from nmsim.muscle.families import FAMILIES
from nmsim.muscle.families.dispatch import FAMILY_CODES, LS
from nmsim.simulation.perturbation import P_WIDTH, perturbation_work_size
from nmsim.simulation.settings import runaway_limits
from nmsim.skeleton.forces import pack_actuators, pack_forces, pack_path_forces
from nmsim.skeleton.reduction import reduction_workspace_size


class PackedModel(NamedTuple):
    """``tree`` and ``red`` (the skeleton in its independent coordinates q, the
    kernel's coordinates), ``paths`` (lmt(q), R(q)), ``mus`` (n_muscles x the
    model's widest row, float64, SI units), ``family`` (n_muscles int64 family codes),
    ``path_box`` (n_joints x 2, rad or m: the paths' validity box, +-inf if none),
    ``forces`` (the generalized-force elements, :func:`nmsim.skeleton.forces.pack_forces`;
    no rows if the model has none), ``runaway`` (n_joints x 2: the ``|q|``, ``|qd|``
    limits of each coordinate by its unit, :func:`nmsim.simulation.settings.runaway_limits`),
    ``actuators`` (the ideal actuators, :func:`nmsim.skeleton.forces.pack_actuators`),
    ``fpaths`` and ``fpath_table`` (the path forces' paths, a
    :class:`nmsim.geometry.paths.PathTable` of their rows, and their parameters,
    :func:`nmsim.skeleton.forces.pack_path_forces`; no rows if the model has none),
    ``loads`` (n_grid x n_loads x 9: each external load's force N, point m and torque N m
    at the run's substep times g h, :func:`pack_loads`; no rows without loads) and
    ``load_info`` (n_loads x 3: tree body, point in ground (1) or in the body's M frame
    (0), force and torque in the body's M frame (1) or in ground (0)), and ``perturb``
    (the perturbations the controller does not know,
    :func:`nmsim.simulation.perturbation.pack_perturbations`; no rows without)."""

    tree: object
    red: object
    paths: object
    mus: np.ndarray
    family: np.ndarray
    path_box: np.ndarray
    forces: np.ndarray
    runaway: np.ndarray
    actuators: np.ndarray
    loads: np.ndarray
    load_info: np.ndarray
    perturb: np.ndarray
    fpaths: object
    fpath_table: np.ndarray


#: Scalar run options, in the order of :attr:`PackedSettings.scalars`.
SCALARS = ("kf", "dt_control", "substeps", "save_every", "inner_mode", "start_moving", "envelope", "reserve_cover",
           "sensory_delay_ticks", "force_delay_ticks", "motor_noise", "sensory_noise_q", "sensory_noise_qdot",
           "seed")
(KF, DT_CONTROL, SUBSTEPS, SAVE_EVERY, INNER_MODE, START_MOVING, ENVELOPE, RESERVE_COVER, SENSORY_DELAY,
 FORCE_DELAY, MOTOR_NOISE, NOISE_Q, NOISE_QDOT, SEED) = (SCALARS.index(k) for k in SCALARS)
#: Codes of the ``envelope`` scalar, in the order of :data:`nmsim.simulation.settings.ENVELOPE_MODES`.
ENVELOPE_INSTANTANEOUS, ENVELOPE_REACHABLE = 0.0, 1.0


class PackedSettings(NamedTuple):
    """``kp`` (1/s^2) and ``kd`` (1/s) per joint, ``scalars`` (see :data:`SCALARS`)
    and the criterion's ``crit_params``."""

    kp: np.ndarray
    kd: np.ndarray
    scalars: np.ndarray
    crit_params: np.ndarray


# The result variables, their per-tick shapes and dtypes: one table, in nmsim.io.limits,
# which also sizes them (output_bytes) for the memory guard.
class Outputs(NamedTuple):
    """The kernel's result arrays, each (n_runs, n_saved, ...); see :data:`OUTPUT_SHAPES`."""

    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    q_des: np.ndarray
    qdot_des: np.ndarray
    torque_des: np.ndarray
    torque: np.ndarray
    force_des: np.ndarray
    force: np.ndarray
    force_min: np.ndarray
    force_max: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    fiber_length_norm: np.ndarray
    fiber_velocity_norm: np.ndarray
    lmt: np.ndarray
    moment_arm: np.ndarray
    actuator_force: np.ndarray
    qp_status: np.ndarray
    step_flags: np.ndarray


assert Outputs._fields == tuple(OUTPUT_SHAPES)


def recorded_variables(models, variables=None):
    """The output names the kernel records for runs of ``models`` (None: all):
    ``variables`` (None: every one), less the per-tick ``moment_arm`` when
    every model's paths are constant (the Dataset stores R once)."""
    if all(m.constant_paths for m in models):
        return (set(OUTPUT_SHAPES) if variables is None else set(variables)) - {"moment_arm"}
    return None if variables is None else set(variables)


def allocate_outputs(n_runs, n_save, n_joints, n_muscles, keep=None, n_actuators=0) -> Outputs:
    """Uninitialised :class:`Outputs` for ``n_runs`` runs of ``n_save`` kept
    ticks; with ``keep`` (names of :data:`OUTPUT_SHAPES`), the other variables
    get no rows and the kernel does not record them (:data:`ALWAYS_RECORDED`
    always are). Their size is :func:`output_bytes` of the same arguments."""
    dims = {"": (), "j": (n_joints,), "m": (n_muscles,), "jm": (n_joints, n_muscles), "a": (n_actuators,)}
    rows = {name: n_save if keep is None or name in keep or name in ALWAYS_RECORDED else 0
            for name in OUTPUT_SHAPES}
    return Outputs(*(np.empty((n_runs, rows[name]) + dims[kind], dtype=OUTPUT_DTYPES.get(name, float))
                     for name, kind in OUTPUT_SHAPES.items()))


def pack_model(model) -> PackedModel:
    """The :class:`PackedModel` of a :class:`nmsim.Model` (cached on the model)."""
    def build():
        unknown = sorted(set(model.families) - set(FAMILY_CODES))
        if unknown:
            raise NotImplementedError(f"the compiled kernel has no laws for the muscle family "
                                      f"{', '.join(map(repr, unknown))} (it knows {', '.join(FAMILY_CODES)})")
        # each family's row from the muscle's parameters; the table is as wide as the
        # model's widest row (a rengifo2010 model keeps its 6 columns, a millard2012
        # muscle brings its 3,656; a model without muscles has 0 rows of the shared columns)
        rows = [FAMILIES[m.family].packed_row(m.params, m.name) for m in model.muscles]
        mus = np.zeros((model.n_muscles, max((len(r) for r in rows), default=LS + 1)))
        for i, row in enumerate(rows):
            mus[i, :len(row)] = row
        family = np.array([FAMILY_CODES.index(m.family) for m in model.muscles], dtype=np.int64)
        box = np.ascontiguousarray(model.path_box, dtype=float)    # +-inf where the model gives none
        forces = pack_forces(model.forces, model.coordinate_names)
        return PackedModel(model.tree, model.reduction.reduction, model.path_table, mus, family, box, forces,
                           runaway_limits(model.coordinate_units),
                           pack_actuators(model.actuators, model.coordinate_names, model._frame_in_tree,
                                          model.path_row),
                           np.zeros((0, 0, 9)), np.zeros((0, 3)), np.zeros((0, P_WIDTH)),
                           model.path_force_table,
                           pack_path_forces(model.path_forces, model.n_path_rows - len(model.path_forces)))
    return model._cached("packed", build)


def pack_loads(model, loads, times):
    """``(loads, load_info)`` of :class:`PackedModel` for the external loads ``loads``
    (:class:`nmsim.io.external_loads.ExternalLoads`) at ``times`` (s, on the loads'
    clock; for a run, its substep times ``g h``), each force's point and force
    re-expressed where the compiled code takes them (the applied body's child-side
    frame M, or ground). A load whose force or point is expressed in a third body is
    refused (ValueError): the compiled code applies loads given in ground or in the
    body they act on."""
    times = np.asarray(times, dtype=float)
    n_grid = times.size
    info = np.zeros((len(loads.forces), 3))
    data = np.zeros((n_grid, len(loads.forces), 9))
    values = loads.sample(times)
    for k, (f, (F, P, T)) in enumerate(zip(loads.forces, values)):
        b, R, p = model._frame_in_tree(f.body)
        if b < 0:
            raise ValueError(f"external load {f.name!r}: applied to the ground, it moves nothing")
        for what, frame in (("force", f.force_frame), ("point", f.point_frame)):
            if frame not in ("ground", f.body):
                raise ValueError(f"external load {f.name!r}: its {what} is expressed in {frame!r}, neither the "
                                 f"ground nor {f.body!r}: the closed loop takes loads given in one of these")
        info[k, 0] = b
        if P is None:                      # at the applied body's origin
            data[:, k, 3:6] = p
        elif f.point_frame == "ground":
            info[k, 1] = 1.0
            data[:, k, 3:6] = P
        else:
            data[:, k, 3:6] = P @ R.T + p
        if f.force_frame == "ground":
            data[:, k, 0:3] = F
            if T is not None:
                data[:, k, 6:9] = T
        else:
            info[k, 2] = 1.0
            data[:, k, 0:3] = F @ R.T
            if T is not None:
                data[:, k, 6:9] = T @ R.T
    return np.ascontiguousarray(data), info


def pack_settings(settings) -> PackedSettings:
    """The :class:`PackedSettings` of a :class:`nmsim.simulation.settings.RunSettings`."""
    values = {"kf": settings.kf, "dt_control": settings.dt_control, "substeps": settings.substeps,
              "save_every": settings.save_every, "inner_mode": INNER_MODE_CODES[settings.inner_loop],
              "start_moving": float(settings.start == "trajectory"),
              "envelope": ENVELOPE_REACHABLE if settings.envelope == "reachable" else ENVELOPE_INSTANTANEOUS,
              "reserve_cover": settings.reserve_cover,
              "sensory_delay_ticks": settings.delay_ticks(settings.sensory_delay),
              "force_delay_ticks": settings.delay_ticks(settings.force_delay),
              "motor_noise": settings.motor_noise, "sensory_noise_q": settings.sensory_noise_q,
              "sensory_noise_qdot": settings.sensory_noise_qdot, "seed": settings.seed}
    return PackedSettings(np.array(settings.kp, dtype=float), np.array(settings.kd, dtype=float),
                          np.array([values[k] for k in SCALARS], dtype=float),
                          np.ascontiguousarray(settings.criterion.params(), dtype=float))


class Work(NamedTuple):
    """Per-run workspace of the kernel (allocated once, before the time loop)."""

    lmt: np.ndarray       # (m,) m
    lmt_dot: np.ndarray   # (m,) m/s
    R: np.ndarray         # (n, m) m
    A: np.ndarray         # (n, m + n_act) R diag(fo), then the actuators' optimal forces; N m or N
    ft: np.ndarray        # (m,) N
    vb: np.ndarray        # (m,) 1/s
    state: np.ndarray     # (m, N_STATE) criterion input
    w: np.ndarray
    c: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    x: np.ndarray         # (m + n_act,) QP solution: f/fo of the muscles, then the actuators' controls
    fdes: np.ndarray      # (m,) N
    u: np.ndarray         # (m,) excitation
    torque_des: np.ndarray  # (n,) N m
    tau: np.ndarray       # (n,) N m
    eta: np.ndarray       # (n,) rad/s^2
    qdd: np.ndarray       # (n,) rad/s^2
    vguess: np.ndarray    # (m,) fiber velocity of the last substep, 1/s (NaN before the first)
    vprev: np.ndarray     # (m,) fiber velocity of the substep before it, 1/s (NaN before the second)
    v_root: np.ndarray    # (m,) the last substep's velocity where it is the dynamics' own at L (else NaN), 1/s
    skeleton_ws: np.ndarray   # the reduced dynamics' (nmsim.skeleton.reduction)
    qp_ws: np.ndarray
    path_ws: np.ndarray
    act_u: np.ndarray     # (n_act,) the actuators' controls, held over the control step (0 in open loop)
    act_f: np.ndarray     # (n_act,) their forces, optimal force x control: N m or N
    act_cols: np.ndarray  # (n_act, n) each one's generalized forces at unit control and the current q
    tau_ext: np.ndarray   # (n,) the external loads' generalized forces at the current substep, N m or N
    tau_pert: np.ndarray  # (n,) the perturbations' (the controller does not know them), N m or N
    pert_ws: np.ndarray   # scratch of nmsim.simulation.perturbation.perturbation_forces
    hist_q: np.ndarray    # (d + 1, n) the last d + 1 ticks' q, a ring: the outer loop's sensory delay of d ticks
    hist_qd: np.ndarray   # (d + 1, n) ... and qd
    hist_ft: np.ndarray   # (d_f + 1, m) the last d_f + 1 ticks' tendon forces, N: the force loop's delay
    q_s: np.ndarray       # (n,) q as the outer loop senses it (delayed, noisy), rad or m
    qd_s: np.ndarray      # (n,) qd as it senses it
    ft_s: np.ndarray      # (m,) the tendon forces as the force loop senses them, N
    fp_lmt: np.ndarray    # (n_p,) the path forces' path lengths, m
    fp_R: np.ndarray      # (n, n_p) their moment arms -d l / d q, m or dimensionless
    fp_ws: np.ndarray     # the powers workspace of their paths (nmsim.geometry.paths.path_eval)


@njit(cache=True)
def make_work_for(pk, ps):
    """A :class:`Work` for the packed model ``pk`` and the delays of the settings ``ps``."""
    return make_work(pk, int(ps.scalars[SENSORY_DELAY]), int(ps.scalars[FORCE_DELAY]))


@njit(cache=True)
def make_work(pk, sensory_delay=0, force_delay=0):
    """A :class:`Work` for the packed model ``pk``, its delay rings sized for
    ``sensory_delay`` and ``force_delay`` control ticks (:func:`make_work_for`)."""
    n = pk.red.ni
    m = pk.mus.shape[0]
    na = pk.actuators.shape[0]
    v = m + na                 # the QP's variables: muscles, then actuators
    deg = pk.paths.max_degree[0]
    npf = pk.fpath_table.shape[0]
    vguess = np.full(m, np.nan)
    vprev = np.full(m, np.nan)
    v_root = np.full(m, np.nan)
    return Work(np.empty(m), np.empty(m), np.empty((n, m)), np.zeros((n, v)), np.empty(m), np.empty(m),
                np.empty((m, N_STATE)), np.empty(v), np.empty(v), np.empty(v), np.empty(v), np.zeros(v),
                np.empty(m), np.empty(m), np.empty(n), np.empty(n), np.empty(n), np.empty(n), vguess, vprev, v_root,
                np.empty(reduction_workspace_size(pk.tree.parent.shape[0], pk.tree.qstart[-1])),
                np.zeros(qp_work_size(v, n)), np.empty(n * (deg + 1)), np.zeros(na), np.zeros(na), np.zeros((na, n)),
                np.zeros(n), np.zeros(n), np.zeros(perturbation_work_size(n)), np.zeros((sensory_delay + 1, n)),
                np.zeros((sensory_delay + 1, n)), np.zeros((force_delay + 1, m)), np.zeros(n), np.zeros(n),
                np.zeros(m), np.zeros(npf), np.zeros((n, npf)), np.zeros(n * (pk.fpaths.max_degree[0] + 1)))
