"""One entry point per law of the family contract, for muscles of any family.

The compiled kernel holds one family code per muscle (``PackedModel.family``,
an index of :data:`FAMILY_CODES`) next to its parameter row ``p`` (padded to
the longest row among the model's muscles: the table's width is the model's,
:func:`nmsim.simulation.data.pack_model`). Each function here takes that code first and calls
the law of the muscle's family, so the kernel is written once for every family
and a model may mix families. The laws themselves are in the family modules
(:mod:`~nmsim.muscle.families.rengifo2010`, :mod:`~nmsim.muscle.families.thelen2003`,
:mod:`~nmsim.muscle.families.millard2012`; millard2012's activation laws are
thelen2003's, the same OpenSim MuscleFirstOrderActivationDynamicModel on the
same columns);
nothing here computes anything. Units and equations: see each family's function
of the same name. A code that names no family gets NaN from every law (the run
stops on a non-finite state), never another family's law;
:func:`nmsim.simulation.data.pack_model` refuses such a model before it runs.

Every family shares the first three columns of its row (``fo``, ``lo``, ``ls``:
maximal isometric force N, optimal fiber length m, tendon slack length m), so
the kernel reads them without dispatch (checked at import below).
"""

from __future__ import annotations

from numba import njit

from nmsim.muscle.families import millard2012 as _ml
from nmsim.muscle.families import rengifo2010 as _rg
from nmsim.muscle.families import thelen2003 as _th

#: Family names in code order: ``PackedModel.family[i]`` indexes this tuple.
FAMILY_CODES = (_rg.Rengifo2010.name, _th.Thelen2003.name, _ml.Millard2012.name)
RENGIFO2010, THELEN2003, MILLARD2012 = (FAMILY_CODES.index(m.name) for m in
                                        (_rg.Rengifo2010, _th.Thelen2003, _ml.Millard2012))
#: The shared columns of every family's parameter row.
FO, LO, LS = _rg.FO, _rg.LO, _rg.LS
assert (FO, LO, LS) == (_th.FO, _th.LO, _th.LS) == (_ml.FO, _ml.LO, _ml.LS), \
    "families must share the fo, lo, ls columns"

_KW = dict(inline="always", cache=True, error_model="numpy")
#: What every law returns for a family code it does not know: NaN, which the
#: kernel's state check stops on ("non-finite state"); never another family's law.
_NAN = float("nan")


@njit(**_KW)
def tendon_length(fam, lmt, L, p):
    """Tendon length (m) at fiber length ``L`` (lo) and ``lmt`` (m)."""
    if fam == THELEN2003:
        return _th.tendon_length(lmt, L, p)
    if fam == RENGIFO2010:
        return _rg.tendon_length(lmt, L, p)
    if fam == MILLARD2012:
        return _ml.tendon_length(lmt, L, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def tendon_length_for_force(fam, ft, p):
    """Tendon length (m) carrying ``ft`` (/fo)."""
    if fam == THELEN2003:
        return _th.tendon_length_for_force(ft, p)
    if fam == RENGIFO2010:
        return _rg.tendon_length_for_force(ft, p)
    if fam == MILLARD2012:
        return _ml.tendon_length_for_force(ft, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def fiber_length_for_tendon(fam, lmt, lt, p):
    """Normalized fiber length L (lo) that leaves ``lt`` (m) of ``lmt`` (m) to the tendon."""
    if fam == THELEN2003:
        return _th.fiber_length_for_tendon(lmt, lt, p)
    if fam == RENGIFO2010:
        return _rg.fiber_length_for_tendon(lmt, lt, p)
    if fam == MILLARD2012:
        return _ml.fiber_length_for_tendon(lmt, lt, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def tendon_is_rigid(fam, p):
    """Whether the muscle's tendon is inextensible (millard2012's
    ``ignore_tendon_compliance``): then its fiber has no state of its own, the
    integrators set ``L`` to :func:`rigid_fiber_length` of the path, and its force
    depends on the activation and the path's speed (:func:`output_force`)."""
    if fam == MILLARD2012:
        return _ml.tendon_is_rigid(p)
    return False


@njit(**_KW)
def rigid_fiber_length(fam, lmt, p):
    """Normalized fiber length (lo) with the tendon at its slack length and the path at ``lmt`` (m)."""
    return fiber_length_for_tendon(fam, lmt, p[LS], p)


@njit(**_KW)
def output_force(fam, L, a, lmt, lmt_dot, p):
    """Tendon (output) force in N at the fiber length ``L`` (lo) and ``lmt`` (m);
    ``a`` and ``lmt_dot`` (m/s) are read by a rigid tendon only (:func:`tendon_is_rigid`),
    whose force is its fiber's at the path's length and speed."""
    if fam == THELEN2003:
        return _th.output_force(L, lmt, p)
    if fam == RENGIFO2010:
        return _rg.output_force(L, lmt, p)
    if fam == MILLARD2012:
        return _ml.output_force(L, a, lmt, lmt_dot, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def fiber_velocity(fam, L, a, lmt, lmt_dot, p):
    """``(dL/dt, d(dL/dt)/dL)`` in 1/s: the contraction dynamics (a rigid tendon's
    fiber follows the path at ``lmt_dot`` m/s, slope 0)."""
    if fam == THELEN2003:
        return _th.fiber_velocity(L, a, lmt, p)
    if fam == RENGIFO2010:
        return _rg.fiber_velocity(L, a, lmt, p)
    if fam == MILLARD2012:
        return _ml.fiber_velocity(L, a, lmt, lmt_dot, p)
    return (_NAN, _NAN)   # an unknown family code: no law, never a substitute


@njit(**_KW)
def backward_euler_residual(fam, L, L0, h, a, lmt, p):
    """``(g, dg/dL, K)``: a residual of the backward-Euler fiber step ``L = L0 + h
    v(L)`` over ``h`` s at the fiber length ``L`` (lo), with the sign of ``L - L0 - h
    v(L)``, its slope, and the curvature factor K (1/lo units) of the Newton
    landing-point estimate ``K step^2`` (:func:`nmsim.simulation.integrators.fiber.fiber_newton`).
    By default ``g = L - L0 - h v``, ``dg = 1 - h dv/dL`` from the velocity law
    (:func:`fiber_velocity`, an elastic tendon's: the path's speed is not read) and
    ``K = S max(|dv/dL|, 1)`` (S: :func:`fiber_curvature_s`). A family whose
    velocity is itself an implicit equation's root may give the step's residual
    directly instead (millard2012's damped tendon:
    :func:`nmsim.muscle.families.millard2012.backward_euler_residual`, no inner solve)."""
    if velocity_is_step_root(fam, L, p):      # the step's residual is the family's equation itself
        return _ml.backward_euler_residual(L, L0, h, a, lmt, p)
    return velocity_law_residual(fam, L, L0, h, a, lmt, p)


@njit(**_KW)
def velocity_law_residual(fam, L, L0, h, a, lmt, p):
    """:func:`backward_euler_residual`'s default, from the velocity law: ``(L - L0 - h v,
    1 - h dv/dL, S max(|dv/dL|, 1))`` (:func:`fiber_velocity` of an elastic tendon,
    :func:`fiber_curvature_s`)."""
    v, dv = fiber_velocity(fam, L, a, lmt, 0.0, p)
    return L - L0 - h * v, 1.0 - h * dv, fiber_curvature_s(fam) * max(abs(dv), 1.0)


@njit(**_KW)
def has_own_residual(fam):
    """Whether the family may give :func:`backward_euler_residual` other than
    :func:`velocity_law_residual` (millard2012), so that the fiber solve of every other
    family is compiled with the default alone."""
    return fam == MILLARD2012


@njit(**_KW)
def velocity_is_step_root(fam, L, p):
    """Whether a converged backward-Euler step that ends at ``L`` (lo) gives the
    contraction dynamics' own velocity there: ``(L - L0)/h`` solves the family's
    equation at L to the step's tolerance (1e-14 relative in L), where its residual
    is that equation itself (:func:`backward_euler_residual`: millard2012's damped
    tendon above its clamp, eq 8). Then the control tick takes that velocity instead
    of solving eq 8 again by OpenSim's Newton (to 1e-10 fo); every other family and
    state evaluates its velocity law."""
    return fam == MILLARD2012 and _ml.has_direct_residual(L, p)


@njit(**_KW)
def velocity_bounds(fam, a, p):
    """``(v_lo, v_hi)`` in 1/s: the bracket of a backward-Euler fiber solve."""
    if fam == THELEN2003:
        return _th.velocity_bounds(a, p)
    if fam == RENGIFO2010:
        return _rg.velocity_bounds(a, p)
    if fam == MILLARD2012:
        return _ml.velocity_bounds(a, p)
    return (_NAN, _NAN)   # an unknown family code: no law, never a substitute


@njit(**_KW)
def envelope(fam, L, v, p):
    """``(fbar_min, fbar_max, fbar_passive, fbar_active)`` (/fo) at ``(L, v)``."""
    if fam == THELEN2003:
        return _th.envelope(L, v, p)
    if fam == RENGIFO2010:
        return _rg.envelope(L, v, p)
    if fam == MILLARD2012:
        return _ml.envelope(L, v, p)
    return (_NAN, _NAN, _NAN, _NAN)   # an unknown family code: no law, never a substitute


@njit(**_KW)
def envelope_reaching(fam, L, v, a_lo, a_hi, p):
    """``(force_at(a_lo), force_at(a_hi), fbar_passive, fbar_active)`` (/fo) at ``(L, v)``:
    :func:`envelope`'s passive and active parts with its ends at ``a_lo`` and ``a_hi``
    (millard2012 from one evaluation of its curves, the others by their own laws)."""
    if fam == MILLARD2012:
        return _ml.envelope_reaching(L, v, a_lo, a_hi, p)
    _, _, fpas, act = envelope(fam, L, v, p)
    return force_at(fam, L, v, a_lo, p), force_at(fam, L, v, a_hi, p), fpas, act


@njit(**_KW)
def velocity_envelope(fam, L, a, lmt, lmt_dot, p):
    """``(dL/dt (1/s), fbar_min, fbar_max, fbar_passive, fbar_active)`` (/fo): :func:`fiber_velocity`
    and :func:`envelope` at the velocity it gives, in one call (millard2012 from one evaluation
    of its curves, :func:`~nmsim.muscle.families.millard2012.velocity_envelope`)."""
    if fam == MILLARD2012:
        return _ml.velocity_envelope(L, a, lmt, lmt_dot, p[_ml.A_MIN], 1.0, p)
    v = fiber_velocity(fam, L, a, lmt, lmt_dot, p)[0]
    fmin, fmax, fpas, act = envelope(fam, L, v, p)
    return v, fmin, fmax, fpas, act


@njit(**_KW)
def velocity_envelope_reaching(fam, L, a, lmt, lmt_dot, a_lo, a_hi, p):
    """:func:`velocity_envelope` with the envelope's ends at activations ``a_lo`` and ``a_hi``
    (:func:`envelope_reaching`): ``(dL/dt (1/s), force_at(a_lo), force_at(a_hi), fbar_passive,
    fbar_active)`` (/fo)."""
    if fam == MILLARD2012:
        return _ml.velocity_envelope(L, a, lmt, lmt_dot, a_lo, a_hi, p)
    v = fiber_velocity(fam, L, a, lmt, lmt_dot, p)[0]
    f_lo, f_hi, fpas, act = envelope_reaching(fam, L, v, a_lo, a_hi, p)
    return v, f_lo, f_hi, fpas, act


@njit(**_KW)
def force_at(fam, L, v, a, p):
    """Tendon-direction force (/fo) at ``(L, v)`` and activation ``a``."""
    if fam == THELEN2003:
        return _th.force_at(L, v, a, p)
    if fam == RENGIFO2010:
        return _rg.force_at(L, v, a, p)
    if fam == MILLARD2012:
        return _ml.force_at(L, v, a, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def activation_for_velocity(fam, L, v, ft, p):
    """The (unclipped) activation that gives fiber velocity ``v`` (1/s) at tendon force ``ft`` (/fo)."""
    if fam == THELEN2003:
        return _th.activation_for_velocity(L, v, ft, p)
    if fam == RENGIFO2010:
        return _rg.activation_for_velocity(L, v, ft, p)
    if fam == MILLARD2012:
        return _ml.activation_for_velocity(L, v, ft, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def wanted_velocity(fam, L, lmt, lmt_dot, ft_rate, p):
    """The fiber velocity (1/s) that changes the tendon force at ``ft_rate`` N/s."""
    if fam == THELEN2003:
        return _th.wanted_velocity(L, lmt, lmt_dot, ft_rate, p)
    if fam == RENGIFO2010:
        return _rg.wanted_velocity(L, lmt, lmt_dot, ft_rate, p)
    if fam == MILLARD2012:
        return _ml.wanted_velocity(L, lmt, lmt_dot, ft_rate, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def wanted_activation(fam, L, lmt, lmt_dot, force, ft_rate, dt, p):
    """The (unclipped) activation of the inner loop's law ``dft/dt = ft_rate`` (N/s)
    at the tendon force ``force`` (N): with an elastic tendon, the activation that gives
    the :func:`wanted_velocity` at ``force``; with a rigid one (millard2012), the
    activation whose force is ``force + ft_rate dt`` after the control period ``dt`` (s)."""
    if fam == MILLARD2012:
        return _ml.wanted_activation(L, lmt, lmt_dot, force, ft_rate, dt, p)
    return activation_for_velocity(fam, L, wanted_velocity(fam, L, lmt, lmt_dot, ft_rate, p), force / p[FO], p)


@njit(**_KW)
def activation_rate(fam, u, a, p):
    """``da/dt`` (1/s) under excitation ``u``."""
    if fam == THELEN2003:
        return _th.activation_rate(u, a, p)
    if fam == RENGIFO2010:
        return _rg.activation_rate(u, a, p)
    if fam == MILLARD2012:   # thelen2003's model on the same columns, or none (ignore_activation_dynamics)
        return 0.0 if _ml.ignores_activation_dynamics(p) else _th.activation_rate(u, a, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def activation_is_excitation(fam, p):
    """Whether the muscle has no activation dynamics, its activation being its excitation
    clamped (millard2012's ``ignore_activation_dynamics``; OpenSim's Thelen2003Muscle refuses
    the flag, and rengifo2010 has none)."""
    if fam == MILLARD2012:
        return _ml.ignores_activation_dynamics(p)
    return False


@njit(**_KW)
def activation_step(fam, u, a, h, p):
    """The activation after ``h`` s with ``u`` held."""
    if fam == THELEN2003:
        return _th.activation_step(u, a, h, p)
    if fam == RENGIFO2010:
        return _rg.activation_step(u, a, h, p)
    if fam == MILLARD2012:   # thelen2003's model on the same columns, or none (ignore_activation_dynamics)
        return _ml.activation_step(u, a, h, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def excitation_for_activation(fam, a_target, a, dt, p):
    """The constant excitation that takes the activation from ``a`` to ``a_target`` in ``dt`` s."""
    if fam == THELEN2003:
        return _th.excitation_for_activation(a_target, a, dt, p)
    if fam == RENGIFO2010:
        return _rg.excitation_for_activation(a_target, a, dt, p)
    if fam == MILLARD2012:   # thelen2003's model on the same columns, or none (ignore_activation_dynamics)
        return _ml.excitation_for_activation(a_target, a, dt, p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(cache=True, error_model="numpy")
def equilibrium_fiber_length(fam, a, lmt, p):
    """``(L, has_root)``: the fiber length at rest (v = 0) at activation ``a``."""
    if fam == THELEN2003:
        return _th.equilibrium_fiber_length(a, lmt, p)
    if fam == RENGIFO2010:
        return _rg.equilibrium_fiber_length(a, lmt, p)
    if fam == MILLARD2012:
        return _ml.equilibrium_fiber_length(a, lmt, p)
    return (_NAN, False)   # an unknown family code: no law, never a substitute


@njit(**_KW)
def a_min(fam, p):
    """The muscle's minimal activation."""
    if fam == THELEN2003:
        return _th.a_min(p)
    if fam == RENGIFO2010:
        return _rg.a_min(p)
    if fam == MILLARD2012:
        return _ml.a_min(p)
    return _NAN   # an unknown family code: no law, never a substitute


@njit(**_KW)
def rigid_tendon_state(fam, lmt, lmt_dot, p):
    """``(L, v, fbar_passive, fbar_active)``: the fiber (lo, 1/s) and its forces
    along the tendon (/fo; active at a = 1) with the tendon held at its slack length."""
    if fam == THELEN2003:
        return _th.rigid_tendon_state(lmt, lmt_dot, p)
    if fam == RENGIFO2010:
        return _rg.rigid_tendon_state(lmt, lmt_dot, p)
    if fam == MILLARD2012:
        return _ml.rigid_tendon_state(lmt, lmt_dot, p)
    return (_NAN, _NAN, _NAN, _NAN)   # an unknown family code: no law, never a substitute


@njit(**_KW)
def fiber_curvature_s(fam):
    """``S`` (s): the bound ``K <= S |dv/dL|`` on the curvature ratio
    ``K = |g''| / (2 |g'|)`` of the family's backward-Euler residual, which
    lets the fiber Newton stop at a landing point
    (:func:`nmsim.simulation.integrators.fiber.fiber_newton`); NaN for an
    unknown family (the solve then never stops early)."""
    if fam == THELEN2003:
        return _th.FIBER_CURVATURE_S
    if fam == RENGIFO2010:
        return _rg.FIBER_CURVATURE_S
    if fam == MILLARD2012:
        return _ml.FIBER_CURVATURE_S
    return _NAN


@njit(**_KW)
def valid_ranges(fam, p):
    """``(L_lo, L_hi, lt_rupture)``: the family's valid fiber range (lo) and
    its tendon length at rupture (m)."""
    if fam == THELEN2003:
        return _th.valid_ranges(p)
    if fam == RENGIFO2010:
        return _rg.valid_ranges(p)
    if fam == MILLARD2012:
        return _ml.valid_ranges(p)
    return (_NAN, _NAN, _NAN)   # an unknown family code: no law, never a substitute
