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
    ("eq. 10", "θ̈ = (τ + d + EI w_xx(0, t))/I_h, “the manipulator dynamic model”",
     "not a closed model: w_xx(0, t) is fixed only by the beam equation and boundary conditions of eq. 8-9, which "
     "eq. 10 drops, so eq. 10 alone cannot be simulated or linearised; we simulate the hub and the beam together "
     "(eq. 8-9, finite elements)."),
    ("eq. 10, 18", "θ̈ = (τ + d + EI w_xx(0))/I_h, then a rigid linearisation",
     "dropping the beam leaves the rigid inertia J = I_h + ρL³/3 + mL², not I_h; the linearised rigid plant "
     "is θ/τ = 1/(J s² + (bα − c) s)."),
    ("eq. 18", "exp(−αθ̇) ≈ 1 − αθ̇ “as θ̇ approaches the origin”",
     "valid only for |αθ̇| ≪ 1, but the unit sine reference alone needs |θ̇| up to 1 rad/s and the square pulse "
     "far more; at αθ̇ = −1 the dropped term b (e^(−αθ̇) − 1 + αθ̇) is b (e − 2) = 0.14 N m (b = 0.2), a third of "
     "the paper's k = 0.4. The H∞ design and eq. 30 rest on this linearisation; our certificates treat the "
     "remainder as a sector nonlinearity on a stated |θ̇| range (circle criterion)."),
    ("eq. 19, 30", "“K is the constant state feedback or feedforward gain that forms the control loop”",
     "the paper never says which signal K multiplies (e, S, ė or θ), nor its unit, nor how τ_∞ is formed, and the "
     "set of stabilising K depends on it (the report's Appendix A gives the set for each choice). The paper "
     "reading takes e; it is a parameter (controller.K_multiplies)."),
    ("eq. 30", "T = s/(s² + 0.2α − 0.02)",
     "dimensionally odd (a constant added to s²), no integrator, no inertia; its poles ±√(0.02 − 0.2α) are "
     "never in the open left half-plane, so its H∞ norm is infinite for every α in [−1, 1]."),
    ("eq. 30", "‖K‖ ≤ ‖s/(s² − 0.02)‖⁻¹ + ‖0.2α‖",
     "the inverse of a norm of a sum is not bounded by a sum of inverse norms; the step does not follow."),
    ("eq. 19", "‖K T‖∞ ≤ ‖K‖‖T‖∞ ≤ 1",
     "the small-gain theorem needs T stable; T (the open-loop plant) is not, for any α."),
    ("eq. 11", "“designed intuitively using Mamdani fuzzy system”",
     "eq. 11 is a centre-average defuzzifier over singleton consequents ȳ^l with product inference: a zero-order "
     "Takagi–Sugeno (Wang) fuzzy system, not Mamdani's max-min inference with centroid defuzzification of output "
     "sets; the “three output membership functions” then only give three distinct values of ȳ^l. We implement "
     "eq. 11 as printed."),
    ("eq. 13, third line", "X + τ_s − θ̈_d + λė ≤ −η sgn(S), with θ̈ = X + τ_s",
     "with e = θ_d − θ, Ṡ = ë + λė = θ̈_d − X − τ_s + λė: the printed line has the sign of X + τ_s − θ̈_d "
     "reversed. And dividing S Ṡ ≤ −η|S| by S reverses the inequality for S < 0, so the step to one inequality "
     "with −η sgn(S) does not follow either; what follows is sgn(S) Ṡ ≤ −η."),
    ("eq. 13 → 14", "the sliding condition gives τ_s = S − k sgn(S)",
     "S Ṡ ≤ −η|S| with Ṡ = θ̈_d − θ̈ + λė gives the equivalent-control law "
     "τ_s = Ĵ(θ̈_d + λė) − d̂ + k sgn(S), not eq. 14 (the 'corrected' reading)."),
    ("eq. 16", "τ_s = S − k sat(S)",
     "inside the boundary layer this is (1 − k)S; the −k sat(S) term pushes away from the surface."),
    ("eq. 15, 17", "k > X − X̂, then “rephrased” as k > d − d̂",
     "X is an acceleration [rad/s²] (θ̈ = X + τ_s) and d a torque [N m]: the two bound the same k in different "
     "units and agree only for a unit inertia (in eq. 15's units k > |d − d̂|/J); in eq. 14, τ_s = S − k sgn(S) "
     "adds a rate S [rad/s] to a torque. Both also lack the absolute value: the switching gain must dominate "
     "|d − d̂|. The corrected reading uses J_hat k sat(S/φ) with k > sup |d − d̂| / J_hat."),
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
     "each is a parameter with a stated default (the readings section lists them)."),
)
