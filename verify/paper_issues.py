"""Where the paper is inconsistent: each item with its equation, as data for the report."""

from __future__ import annotations

#: (where, what the paper says, what is wrong / what we do)
INCONSISTENCIES: tuple[tuple[str, str, str], ...] = (
    ("eq. 1", "E_k-joint = ½ I_h θ̇", "a kinetic energy needs θ̇²; we use ½ I_h θ̇²."),
    ("eq. 2", "E_p = EI/2 ∫ ω̇² dx", "the strain energy of a Euler–Bernoulli beam is EI/2 ∫ w_xx² dx; we use that."),
    ("eq. 4 vs eq. 28", "α ∈ [0, 1] vs α ∈ [−1, 1]",
     "two uncertainty ranges; the numerical example's [−1, 1] is the default and both are reported."),
    ("eq. 7", "A₁ contains f(t)", "f is never defined; it can only be the disturbance d(t) of eq. 3."),
    ("eq. 9", "ω_x(t, t) = 0", "the clamped root condition is w_x(0, t) = 0."),
    ("Table 1", "“EL”, ω(x, t)", "EI is the bending stiffness; the deflection is written w here."),
    ("eq. 10, 18", "θ̈ = (τ + d + EI w_xx(0))/I_h, then a rigid linearisation",
     "dropping the beam leaves the rigid inertia J = I_h + ρL³/3 + mL², not I_h; the linearised rigid plant "
     "is θ/τ = 1/(J s² + (bα − c) s)."),
    ("eq. 30", "T = s/(s² + 0.2α − 0.02)",
     "dimensionally odd (a constant added to s²), no integrator, no inertia; its poles ±√(0.02 − 0.2α) are "
     "never in the open left half-plane, so its H∞ norm is infinite for every α in [−1, 1]."),
    ("eq. 30", "‖K‖ ≤ ‖s/(s² − 0.02)‖⁻¹ + ‖0.2α‖",
     "the inverse of a norm of a sum is not bounded by a sum of inverse norms; the step does not follow."),
    ("eq. 19", "‖K T‖∞ ≤ ‖K‖‖T‖∞ ≤ 1",
     "the small-gain theorem needs T stable; T (the open-loop plant) is not, for any α."),
    ("eq. 13 → 14", "the sliding condition gives τ_s = S − k sgn(S)",
     "S Ṡ ≤ −η|S| with Ṡ = θ̈_d − θ̈ + λė gives the equivalent-control law "
     "τ_s = Ĵ(θ̈_d + λė) − d̂ + k sgn(S), not eq. 14 (the 'corrected' reading)."),
    ("eq. 16", "τ_s = S − k sat(S)",
     "inside the boundary layer this is (1 − k)S; the −k sat(S) term pushes away from the surface."),
    ("eq. 15, 17", "k > X − X̂, k > d − d̂", "the switching gain must dominate |d − d̂| (and be scaled by the inertia)."),
    ("eq. 20-22 vs Table 3", "ω_sf = ω_if", "Table 3 gives them opposite rules; we implement Table 3."),
    ("Table 2", "the disturbance-estimator rule table", "missing from the text; we reconstruct it (design/fuzzy.py)."),
    ("eq. 29, 31", "“membership function variance 0.02”",
     "ambiguous between σ² and σ; both are implemented, σ² is the default."),
    ("eq. 23-26", "∫(‖y‖² + ‖τ‖²) dt ≥ V(θ)",
     "the supply rate is non-negative whatever the system does, so the inequality holds along diverging "
     "runs too and certifies nothing; a dissipation inequality needs V(x(T)) − V(x(0)) ≤ ∫ s dt with a "
     "supply rate that can be negative."),
    ("Section V", "“stability curve … shown in Fig. 6.f”", "the curve is Fig. 6.g; Fig. 6.f is the torque."),
    ("Section V", "no damping, initial state, horizon, α, solver, sample rate or noise injection point",
     "each is a parameter with a stated default (see the readings below)."),
)
