"""Stage ``report``: assemble reports/README.md and reports/report.html (issues 6, 10, 14).

Every number in the text is read from a table written by an earlier stage of
the same run, and every sentence that states a result is chosen by that
result (no fixed templates: a loop that is stable is reported as stable).
Tables are shown with human headers and units (:data:`HEADERS`); the CSV
files keep their names, and the report maps one to the other in an appendix.
The report carries no timestamps or machine paths; library versions come from
the stamps.

Layout: two pages. The main report (README.md, report.html): a verdict line, a table of
contents, the findings, one section per stage with its key tables and figures. The appendix
page (appendix.md, appendix.html): the long tables and the other figures under a heading per
main section (linked from where they belong), then Appendices A-E (the gain bound, every
certificate, our value for every claim, the worst-case search, the column names).
"""

from __future__ import annotations

import functools
import json
import math
import re

import numpy as np
import pandas as pd

from design import registry
from design.fuzzy import disturbance_grid, lower_bounds
from design.params import Study
from verify.certify.norms import STAB_TOL
from verify.pipeline.runner import STAGES, StageContext, read_stamp
from verify.report.document import Document, fmt, slug
from verify.study.paper_issues import INCONSISTENCIES

UPSTREAM = tuple(n for n in STAGES if n != "report")

#: Section titles (their anchors are the GitHub slugs of these texts).
SEC = {
    "findings": "Findings",
    "plant": "The plant and its verification",
    "fuzzy": "Fuzzy disturbance estimator and neuro-fuzzy weighting",
    "readings": "Readings of the paper and every assumption where it is silent",
    "claims": "The paper's claims, tested",
    "design": "Design by optimisation under the paper's noise",
    "certificates": "Certificates",
    "truncation": "The modes the model leaves out",
    "prop1": "Proposition 1: without damping no rolled-off controller stabilises the beam",
    "sweep": "The α sweep",
    "limit": "The limit: how well can any linear controller track under this noise?",
    "montecarlo": "Monte Carlo robustness over uncertain plants and noise",
    "inconsistencies": "Where the paper is inconsistent",
    "reproducibility": "Reproducibility",
    "app_gain": "Appendix A: the gain bound, step by step",
    "app_cert": "Appendix B: every certificate",
    "app_claims": "Appendix C: our value for every claim",
    "app_worstcase": "Appendix D: the Monte Carlo worst-case search",
    "app_columns": "Appendix E: column names in the CSV files",
}

#: CSV column name -> header shown in the report (with its unit). The CSV files keep their names;
#: Appendix E lists the mapping of every column the report shows.
HEADERS = {
    # shared
    "reading": "reading", "controller": "controller", "model": "model", "alpha": "α [s/rad]",
    "reference": "reference", "noise": "noise on", "noise_on": "noise on", "kind": "kind",
    "status": "status", "note": "note", "text": "value / text", "value": "value",
    # model
    "mode": "mode", "omega_clamped_rad_s": "ω, clamped hub [rad/s]", "omega_pinned_rad_s": "ω, pinned hub [rad/s]",
    "n_elements": "elements", "theta_dot_coefficient": "θ̇ coefficient c − bα [N m s/rad]",
    "max_real_part": "largest real part of the poles [1/s]", "asymptotically_stable": "asymptotically stable",
    # fuzzy
    "variant": "estimator", "alpha_range": "α range [s/rad]", "rms_error": "RMS |d − d̂| [N m]",
    "max_abs_error": "max |d − d̂| [N m]", "lower_bound_rms": "RMS lower bound [N m]",
    "lower_bound_max": "max lower bound [N m]", "k_min_eq17": "k needed by eq. 17 [N m]",
    "paper_k_0p4_ok": "k = 0.4 satisfies eq. 17", "solver_status": "solver status",
    # readings, controllers
    "parameter": "parameter", "source": "source", "justification": "justification",
    "kp": "k_p [N m/rad]", "kd": "k_d [N m s/rad]", "max_re_rigid": "max Re, rigid [1/s]",
    "max_re_flex": "max Re, N modes [1/s]", "gamma": "γ (H∞ bound)",
    "vertex_alpha": "vertex α [s/rad]", "damping": "damping", "gamma_vertex": "γ at the vertex",
    "gamma_lmi": "γ (LMI)", "certified": "certified", "max_lmi_eig": "largest LMI eigenvalue",
    "k_e": "k_e in v̇ [N m/(rad s)]", "k_ed": "k_ė in v̇ [N m/rad]", "k_v": "k_v, lag pole [1/s]",
    "kp_dc": "k_p at DC [N m/rad]",
    "kd_dc": "k_d at DC [N m s/rad]", "poles": "closed-loop poles [1/s]",
    # claims
    "claim_id": "claim", "claim": "the paper says", "where": "where", "paper_value": "paper's value",
    "test": "test (our rule)", "holds_paper": "paper", "holds_corrected": "corrected",
    "holds_optimised": "optimised", "ours_paper": "ours, paper", "ours_corrected": "ours, corrected",
    "ours_optimised": "ours, optimised",
    # tracking, deflection
    "mean_abs_error": "mean |e| [rad]", "beyond_small_deflection": "leaves |w(L)| ≤ 0.1 L",
    "leaves_small_deflection": "tip leaves |w(L)| ≤ 0.1 L", "max_abs_tip_m": "max |w(L)| [m]",
    # design
    "quantity": "quantity", "lower_bound": "lower bound", "upper_bound": "upper bound", "active": "active",
    "runs": "runs", "diverged": "diverged", "worst_rms_error": "worst rms error [rad]",
    "worst_rms_torque": "worst rms torque [N m]",
    # limit (tables/limit.csv)
    "clean_metric": "noise-free metric [rad]", "limit_free_rms": "α-known limit, no budgets, rms [rad]",
    "limit_known_metric": "α-known limit, metric [rad]", "limit_known_rms": "α-known limit, rms e [rad]",
    "limit_known_rms_rate": "its rms noise rate [rad/s]", "limit_known_rms_torque": "its rms noise torque [N m]",
    "limit_rigid_rms": "α-known limit, rigid link, rms [rad]", "ratio_known": "metric / α-known limit",
    "ratio_unknown": "metric / α-unknown estimate", "unknown_estimate_design": "α-unknown estimate: design",
    "unknown_estimate_metric": "α-unknown estimate [rad]",
    # certificates
    "statement": "what is certified", "why_not": "why it does not hold", "margin": "margin (> 0 needed)",
    "exact_check": "exact re-check", "holds": "holds", "required": "required",
    "max_growth_sampled_1_s": "largest growth rate, sampled [1/s]",
    "max_growth_continuous_1_s": "largest real part, continuous [1/s]",
    "unstable_alphas": "α grid points not stable", "of": "grid points", "unstable_range": "where (α)",
    "step": "step", "gain": "gain", "tolerance": "tolerance", "part": "part",
    # truncation
    "n_modes": "kept modes N", "omega_N_rad_s": "ω_N [rad/s]", "max_re_1_s": "worst max Re over α [1/s]",
    "unstable_alpha": "unstable α", "sampled_max_growth_1_s": "worst sampled growth rate [1/s]",
    "sampled_unstable_alpha": "sampled: unstable α", "omega_rad_s": "ω_i [rad/s]",
    "theta_i2": "hub participation θ_i² [1/(kg m²)]", "re_Z": "Re Z(jω_i) [N m s/rad]",
    "growth_computed_1_s": "growth rate, eigenvalues [1/s]", "growth_predicted_1_s": "growth rate, first order [1/s]",
    # sweep
    "stable_fraction": "stable fraction", "diverged_fraction": "diverged fraction",
    "worst_max_real": "worst max Re [1/s]", "median_mse": "median MSE [rad²]",
    "max_hinf_w_to_e": "largest H∞ norm w → e [rad/(N m)]", "tolerance_decided": "α decided by the tolerance",
    "n_runs": "runs", "n_diverged": "diverged runs", "diverged_at": "diverged at α",
    "mean_abs_error_range": "mean |e| over α [rad]", "rms_error_range": "rms e over α [rad]",
    # limit
    "limit_rigid_rad": "limit, rigid [rad]", "limit_flexible_rad": "limit, flexible [rad]",
    "ours_hybrid_rad": "optimised hybrid [rad]", "ours_smc_rad": "optimised sliding mode [rad]",
    "ratio_hybrid": "hybrid / limit", "ratio_smc": "sliding mode / limit",
    "limit_budget_rad": "limit, torque budget [rad]", "ratio_hybrid_budget": "hybrid / budget limit",
    "ratio_smc_budget": "sliding mode / budget limit", "clean_hybrid_rad": "hybrid, no noise [rad]",
    "noise_part_hybrid_rad": "hybrid, noise part [rad]", "clean_smc_rad": "sliding mode, no noise [rad]",
    "noise_part_smc_rad": "sliding mode, noise part [rad]",
    # Monte Carlo
    "p_diverged": "P̂(divergence)", "ci95_low": "95 % CI low", "ci95_high": "95 % CI high",
    "upper95_one_sided": "one-sided 95 % bound", "median_t_diverged_s": "median t of divergence [s]",
    "metric": "metric", "n": "runs", "q05": "5 %", "q50": "50 %", "q95": "95 %", "q99": "99 %", "max": "max",
    "sample": "sample", "rank": "rank", "I_h": "I_h [kg m²]", "EI": "EI [N m²]", "rho": "ρ [kg/m]",
    "m": "m [kg]", "zeta": "ζ", "t_diverged": "t of divergence [s]", "std_error": "std e [rad]",
    "rms_torque": "rms τ [N m]", "max_tip_deflection": "max |w(L)| [m]", "direction": "direction",
    "box": "box", "verdict": "verdict", "worst_sampled_1_s": "worst sample [1/s]",
    "alpha_lmi": "α direction (LMI)",
    # inconsistencies
    "the_paper": "the paper", "issue": "issue / our reading",
    "csv_column": "CSV column", "report_header": "header in this report", "csv_label": "label in the CSV files",
    "csv_columns": "as reading, controller", "report_name": "name in this report",
    "csv_value": "value in the CSV files", "report_value": "shown in this report",
    "worst_metric_sim": "worst metric, simulated [rad]", "worst_metric_model": "worst metric, design model [rad]",
    "worst_torque_rel_diff": "worst rms torque, model vs simulation",
}


# --------------------------------------------------------------------------- helpers
def _figures_of(ctx: StageContext, stage: str) -> list[str]:
    st = read_stamp(ctx.out, stage) or {"outputs": {}}
    return sorted(p for p in st["outputs"] if p.endswith(".png"))


def _has(ctx: StageContext, rel: str) -> bool:
    return (ctx.out / rel).exists()


def _n(x, digits: int = 4) -> str:
    """A number for prose: ``digits`` significant figures, a real minus sign, powers of ten written out."""
    s = fmt(float(x), digits) if isinstance(x, (int, float, np.floating, np.integer)) else str(x)
    m = re.fullmatch(r"(-?[\d.]+)e([+-])0*(\d+)", s)
    if m:
        sup = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
        s = f"{m[1]} × 10{('-' if m[2] == '-' else '') .translate(sup)}{m[3].translate(sup)}"
    return s.replace("-", "−")


def _count(n: int, one: str, many: str) -> str:
    """``1 holds``, ``2 hold``."""
    return f"{n} {one if n == 1 else many}"


def _holds(x) -> bool:
    return str(x) in ("yes", "True")


def _kind_words(df: pd.DataFrame) -> pd.DataFrame:
    """A certificate table with its ``kind`` in words (``sampled_robust_stability`` -> ``sampled robust
    stability``: a header reads as words and wraps; the CSV keeps the identifier)."""
    out = df.copy()
    out["kind"] = out["kind"].astype(str).str.replace("_", " ", regex=False)
    return out


def _judged(ctx: StageContext) -> pd.DataFrame:
    """``tables/certificates.csv`` with ``holds`` as the gate judged it (``tables/gate.csv``).

    A row holds in the report only if the gate proved it (its proof re-checked on the
    study's rebuilt system, the designs re-derived); a row the table says holds but the
    gate did not prove is printed as not holding, with what the gate found.
    """
    cert = ctx.table("tables/certificates.csv").copy()
    key = cert.kind.astype(str) + "|" + cert.reading.astype(str) + "/" + cert.controller.astype(str)
    gate = ctx.table("tables/gate.csv") if _has(ctx, "tables/gate.csv") else None
    if gate is None:
        proved, why = set(), {}
    else:
        gk = gate.kind.astype(str) + "|" + gate.reading.astype(str) + "/" + gate.controller.astype(str)
        proved = set(gk[gate.proved.astype(str) == "yes"])
        why = dict(zip(gk, ("" if pd.isna(x) else str(x) for x in gate.problems), strict=True))
    for i in cert.index[cert.holds.map(_holds) & ~key.isin(proved)]:
        found = why.get(key[i]) or "the gate has not judged it (no tables/gate.csv)"
        cert.loc[i, "certificate"] = f"{cert.loc[i, 'certificate']} -- does not hold: not proved by the gate: {found}"
        cert.loc[i, "holds"] = "no"
    return cert


def _link(key: str, text: str | None = None) -> str:
    return f"[{text or SEC[key]}](#{slug(SEC[key])})"


#: Typography for rule and value texts written in ASCII in the CSV (whole words only; meaning unchanged).
_ID = r"(?<![.'\w])"  # a symbol, not part of a dotted name or a quoted option value
_PRETTY = [(_ID + r"theta_ddot\b(?!')", "θ̈"), (_ID + r"theta_dot\b(?!')", "θ̇"), (_ID + r"d_hat\b(?!')", "d̂"),
           (_ID + r"alpha\b(?!')", "α"),
           (_ID + r"theta\b(?!')", "θ"), (_ID + r"tau\b(?!')", "τ"),
           (_ID + r"tau_(k\+1|k|noise|clean)\b(?!')", r"τ_\1"), (_ID + r"theta_(ref|m|d)\b(?!')", r"θ_\1"),
           (r"\bH-infinity\b", "H∞"), (_ID + r"zeta\b(?!')", "ζ"), (_ID + r"tau_f\b(?!')", "τ_f"), (r"<=", "≤"),
           (r">=", "≥"), (r"\+-", "±"),
           (r"\|\|K\|\|", "‖K‖"), (r"\binf\)", "∞)")]


def _pretty(text) -> str:
    """ASCII maths of a CSV text cell in the report's typography (``alpha`` -> ``α``, ``<=`` -> ``≤``)."""
    if not isinstance(text, str):
        return text
    for pat, rep in _PRETTY:
        text = re.sub(pat, rep, text)
    return text


#: Per column: a cell that is exactly one of these code names shows the words instead (the CSV
#: keeps the name; Appendix E lists them).
_CELL_WORDS = {
    "controller": dict(registry.KIND_WORDS),  # beside "reading"; a whole label is reworded by _words
    "variant": {
        "intuitive_sigma2": "intuitive (variance read as σ²)", "intuitive_sigma": "intuitive (variance read as σ)",
        "mse_optimal": "least-squares consequents", "minimax_optimal": "minimax consequents",
        "mse_widths": "least-squares consequents and widths", "minimax_widths": "minimax consequents and widths"},
    "solver_status": {"not_optimised": "not optimised"},
    "noise": {"theta": "θ", "torque": "τ"},
    "noise_on": {"theta": "θ", "torque": "τ"},
}
#: Columns whose cells are names to look up (a design variable, a config key): shown as written.
_VERBATIM_COLUMNS = ("quantity", "parameter", "csv_column", "csv_label", "csv_columns", "csv_value")

_LABEL = re.compile(r"\b(?:" + "|".join(sorted({s.reading for s in registry.REGISTRY.values()})) + r")/\w+")
_CLAIM_RANGE = re.compile(r"\bC(\d\d)\s*[–-]\s*C(\d\d)\b")
_CLAIMS = re.compile(r"\bC(\d\d)((?:, C\d\d)*)(?:,? and C(\d\d))?\b")


def _claims_words(m: re.Match, capitalise: bool) -> str:
    ids = [m[1]] + re.findall(r"C(\d\d)", m[2] or "") + ([m[3]] if m[3] else [])
    nums = [str(int(i)) for i in ids]
    words = f"claim {nums[0]}" if len(nums) == 1 else "claims " + ", ".join(nums[:-1]) + " and " + nums[-1]
    return _at_start(m, words) if capitalise else words


def _at_start(m: re.Match, words: str) -> str:
    """``words`` capitalised where the match ``m`` begins a sentence (the text's start, or after
    a full stop, question or exclamation mark)."""
    before = m.string[: m.start()]
    return _capital(words) if not before.strip() or re.search(r"[.!?]\s+$", before) else words


def _label_words(m: re.Match, capitalise: bool) -> str:
    shown = registry.display(m[0])
    return _at_start(m, shown) if capitalise and shown != m[0] else shown


def _words(text: str, capitalise: bool = True) -> str:
    """The report's prose without code names: a controller label is what a reader calls it
    (:func:`design.registry.display`), a claim id is "claim 8", ASCII maths is typeset
    (:func:`_pretty`); with ``capitalise`` a replacement that starts a sentence starts with a
    capital."""
    text = _CLAIM_RANGE.sub(lambda m: f"claims {int(m[1])}–{int(m[2])}", text)
    text = _LABEL.sub(lambda m: _label_words(m, capitalise), text)
    return _pretty(_CLAIMS.sub(lambda m: _claims_words(m, capitalise), text))


def _cell_words(column: str, text: str) -> str:
    """A table cell in words: the column's own names (:data:`_CELL_WORDS`), else :func:`_words`
    without capitals (a cell is not a sentence)."""
    return _CELL_WORDS.get(column, {}).get(text) or _words(text, capitalise=False)


def _alphas(values) -> str:
    vals = sorted(float(v) for v in values)
    return "{" + ", ".join(_n(v, 3) for v in vals) + "}"


class _Tables:
    """Shows tables with :data:`HEADERS` and remembers which CSV names it mapped (Appendix E).

    ``aside=True`` puts a table on the appendix page (:data:`APPENDIX`), under a heading of the
    main section it belongs to, and leaves a link to it where it would have been: the main page
    keeps the text, the key tables and figures (:func:`_aside`).
    """

    def __init__(self, doc: Document):
        self.doc = doc
        self.used: dict[str, str] = {}
        self.section: str | None = None  # SEC key of the main section being written

    def __call__(self, df: pd.DataFrame, caption: str = "", digits: int = 4, *, aside: bool = False) -> None:
        for c in df.columns:
            if c in HEADERS and HEADERS[c] != c:
                self.used[c] = HEADERS[c]
        keep = tuple(c for c in df.columns if c in _VERBATIM_COLUMNS)
        if aside:
            _aside(self, "table", caption, lambda: self.doc.table(df, caption, digits, headers=HEADERS, verbatim=keep))
        else:
            self.doc.table(df, caption, digits, headers=HEADERS, verbatim=keep)


#: Drawn plant parameters of a Monte Carlo run (tables/montecarlo_worst_runs.csv).
_MC_PLANT = ("I_h", "EI", "rho", "m", "zeta", "L")

#: The second page: the long tables and the figures a reader looks up (appendix.md, appendix.html).
APPENDIX = "appendix"
APPENDIX_TITLE = "Appendix: every table and figure behind the report"
_ASIDE_PREFIX = "Tables and figures: "


def _short(caption: str, n: int = 110) -> str:
    """A caption's first clause, at most ``n`` characters, ending at a word."""
    text = re.split(r"(?<=[.;])\s", caption.strip(), maxsplit=1)[0].rstrip(".;")
    if len(text) <= n:
        return text
    cut = text.rfind(" ", 0, n)
    return text[: cut if cut > 0 else n].rstrip(" ,;:(") + " …"


def _aside(table: _Tables, what: str, caption: str, add) -> None:
    """Run ``add`` on the appendix page under the current section's heading there (made on first
    use), and link it from the main page."""
    doc, key = table.doc, table.section
    if key is None:
        raise ValueError("an aside needs the main section it belongs to (_Tables.section)")
    heading = _ASIDE_PREFIX + SEC[key].rstrip("?")
    anchor = slug(heading)
    if doc.page_of(anchor) is None:
        with doc.on(APPENDIX):
            doc.h(1, heading)
            doc.p("From the main report's section " + _link(key, SEC[key]) + ".")
    with doc.on(APPENDIX):
        add()
    doc.p(f"*{'Table' if what == 'table' else 'Figure'} on the appendix page:* [{_short(caption)}](#{anchor}).")


def _figs(doc: Document, ctx: StageContext, stage: str, captions: dict[str, str],
          table: _Tables | None = None, aside: tuple[str, ...] = ()) -> None:
    """The stage's figures, in the order of ``captions`` (then any other, by name); those named in
    ``aside`` go to the appendix page (:func:`_aside`)."""
    order = {name: i for i, name in enumerate(captions)}
    figs = sorted(_figures_of(ctx, stage),
                  key=lambda f: (order.get(f.split("/")[-1].removesuffix(".png"), len(order)), f))
    for fig in figs:
        name = fig.split("/")[-1].removesuffix(".png")
        cap = captions.get(name, name.replace("_", " "))
        if name in aside and table is not None:
            _aside(table, "figure", cap, lambda fig=fig, cap=cap: doc.figure(fig, cap))
        else:
            doc.figure(fig, cap)


def _recommended(ctx: StageContext) -> str:
    """The recommended design the design stage chose (tables/design.json)."""
    return registry.recommended(ctx.json("tables/design.json") if _has(ctx, "tables/design.json") else None)


def _rec(ctx: StageContext) -> tuple[str, str]:
    r, k = _recommended(ctx).split("/")
    return r, k


# --------------------------------------------------------------------------- facts from the tables
def _claim_tally(cl: pd.DataFrame, reading: str) -> dict[str, int]:
    """Verdict counts of the counted claims under ``reading`` (yes / partly / no / n/a)."""
    counted = cl[cl["counted"].astype(str) == "yes"] if "counted" in cl else cl
    vc = counted[f"holds_{reading}"].fillna("n/a").astype(str).value_counts()
    return {k: int(vc.get(k, 0)) for k in ("yes", "partly", "no", "n/a")}


def _tally_text(t: dict[str, int]) -> str:
    parts = [_count(t["yes"], "holds", "hold"), f"{t['partly']} partly", _count(t["no"], "does not", "do not")]
    if t["n/a"]:
        parts.append(f"{t['n/a']} n/a")
    return ", ".join(parts)


def _interval(text: str) -> tuple[float, float] | None:
    """``(0.22, inf)`` or ``(-6.03, 4320.2]`` -> (lo, hi); ``empty`` -> None."""
    m = re.fullmatch(r"\s*[\[(]\s*([-+0-9.eE]+|-?inf)\s*,\s*([-+0-9.eE]+|-?inf)\s*[\])]\s*", str(text))
    return (float(m[1]), float(m[2])) if m else None


def _gain_sets(ctx: StageContext) -> pd.DataFrame:
    """The Routh-Hurwitz true sets of the paper's H-infinity branch on the rigid link, per multiplier."""
    gb = ctx.table("tables/gain_bound.csv")
    ts = gb[(gb.part == "true_set") & (gb.step == "Routh-Hurwitz closed form")
            & gb.controller.astype(str).str.startswith("paper/hinf")]
    return ts


def _sampled_summary(ctx: StageContext) -> pd.DataFrame:
    """Per (reading, controller): largest sampled growth rate over the alpha grid, where it is >= 0."""
    sd = ctx.table("tables/sampled.csv")
    rows = []
    for (reading, ctrl), g in sd.groupby(["reading", "controller"], sort=True):
        bad = g[g.growth_rate_1_s >= 0.0]
        rows.append({
            "reading": reading, "controller": ctrl,
            "max_growth_sampled_1_s": g.growth_rate_1_s.max(),
            "max_growth_continuous_1_s": g.continuous_abscissa_1_s.max(),
            "unstable_alphas": len(bad), "of": len(g),
            "unstable_range": f"[{fmt(bad.alpha.min())}, {fmt(bad.alpha.max())}]" if len(bad) else "none",
        })
    return pd.DataFrame(rows)


def _sampled_cert(ctx: StageContext, reading: str, ctrl: str) -> pd.Series | None:
    cert = _judged(ctx)
    row = cert[(cert.kind == "sampled_robust_stability") & (cert.reading == reading) & (cert.controller == ctrl)]
    return row.iloc[0] if len(row) else None


def _sampled_sentence(ctx: StageContext, reading: str, ctrl: str) -> str | None:
    """What the sampled-data table and certificate say about one controller, chosen by the result."""
    if not _has(ctx, "tables/sampled.csv"):
        return None
    sd = _sampled_summary(ctx)
    row = sd[(sd.reading == reading) & (sd.controller == ctrl)]
    if not len(row):
        return None
    r = row.iloc[0]
    fs = _n(ctx.study.simulation.sample_rate_hz)
    c = _sampled_cert(ctx, reading, ctrl)
    proof = ""
    if c is not None:
        proof = (" and the sampled-data certificate proves it for every α in the interval" if _holds(c.holds)
                 else " but the sampled-data certificate over the whole interval does not hold")
    if int(r.unstable_alphas) == 0:
        return (f"Sampled at {fs} Hz (zero-order hold, the simulator's discrete filter), {reading}/{ctrl} is "
                f"stable at all {int(r['of'])} α grid points (largest growth rate {_n(r.max_growth_sampled_1_s, 3)} "
                f"1/s){proof}.")
    return (f"Sampled at {fs} Hz, {reading}/{ctrl} is not stable at {int(r.unstable_alphas)} of {int(r['of'])} "
            f"α grid points (α ∈ {r.unstable_range.replace('-', '−')}; largest growth rate "
            f"{_n(r.max_growth_sampled_1_s, 3)} 1/s, continuous-time largest real part "
            f"{_n(r.max_growth_continuous_1_s, 3)} 1/s){proof}.")


def _noisy(ctx: StageContext) -> pd.DataFrame | None:
    if not _has(ctx, "tables/sweep.csv"):
        return None
    sw = ctx.table("tables/sweep.csv")
    if "noise" not in sw:
        return None
    return sw[sw.noise.astype(str) != "none"]


def _noise_summary(noisy: pd.DataFrame) -> pd.DataFrame:
    """Per noisy (reading, controller, reference, noise): runs, divergences and the error range."""
    rows = []
    for (reading, ctrl, ref, non), g in noisy.groupby(["reading", "controller", "reference", "noise"], sort=True):
        ok = g[g.n_diverged == 0]
        div = g[g.n_diverged > 0]
        rows.append({
            "reading": reading, "controller": ctrl, "reference": ref, "noise": non,
            "n_runs": int(g.n_runs.sum()), "n_diverged": int(g.n_diverged.sum()),
            "diverged_at": _alphas(div.alpha).replace("−", "-") if len(div) else "none",
            "mean_abs_error_range": (f"{fmt(ok.metric.min(), 3)} to {fmt(ok.metric.max(), 3)}"
                                     if len(ok) else ""),
            "rms_error_range": (f"{fmt(np.sqrt(ok.mse.min()), 3)} to {fmt(np.sqrt(ok.mse.max()), 3)}"
                                if len(ok) else ""),
            "worst_row": ok.loc[ok.metric.idxmax()] if len(ok) else None,
            "n_alphas": g.alpha.nunique(),
        })
    return pd.DataFrame(rows)


def _noise_sentence(ctx: StageContext, label: str) -> str | None:
    """The noise result of one design from the noisy sweep, chosen by the result.

    Divergences over every noisy batch, then the error of the runs that did not diverge per
    reference and noise injection point.
    """
    noisy = _noisy(ctx)
    if noisy is None:
        return None
    reading, ctrl = label.split("/")
    g = noisy[(noisy.reading == reading) & (noisy.controller == ctrl)]
    if not len(g):
        return None
    summ = _noise_summary(g)
    nd, nr = int(summ.n_diverged.sum()), int(summ.n_runs.sum())
    if nd:
        where = "; ".join(f"{r.reference} with noise on {'θ' if r.noise == 'theta' else 'τ'} at α ∈ "
                          f"{r.diverged_at.replace('-', '−')}" for r in summ.itertuples() if r.n_diverged)
        head = f"{nd} of {nr} runs diverge ({where})"
    else:
        head = f"none of {nr} runs diverges"
    errs = []
    for r in summ.itertuples():
        w = r.worst_row
        if w is None:
            continue
        errs.append(f"{r.reference}, noise on {'θ' if r.noise == 'theta' else 'τ'}: "
                    f"{r.mean_abs_error_range.replace(' to ', '–')} (worst at α = {_n(w.alpha, 3)})")
    out = head + ("; mean |e| of the others [rad]: " if nd else "; mean |e| [rad]: ") + "; ".join(errs)
    if "leaves_small_deflection" in g:
        # a row is an alpha's seeds; its tip is the largest of them (verify/pipeline/stages/sweep.py)
        flagged = g[g.leaves_small_deflection.astype("boolean").fillna(False).astype(bool)]
        if len(g.max_abs_tip_m.dropna()):
            out += (f". The tip leaves the small-deflection range (|w(L)| > 0.1 L) at {len(flagged)} of "
                    f"{len(g)} (α, reference, noise) points (largest |w(L)| {_n(g.max_abs_tip_m.max(), 3)} m): "
                    + ("those results describe the linear beam model, not the arm" if len(flagged)
                       else "the whole sweep stays where the beam model holds"))
    return out


def _continuum_bounds(study: Study, n: int = 2001) -> tuple[float, float]:
    return _continuum_bounds_of(study.fuzzy, study.disturbance, n)


@functools.lru_cache(maxsize=4)
def _continuum_bounds_of(fz, d, n: int) -> tuple[float, float]:
    """(RMS, max) lower bounds of a theta_dot-only estimator in the continuum limit.

    The same bound as ``tables/fuzzy_estimator.csv`` (:func:`design.fuzzy.lower_bounds`, one
    definition of d) on a fine midpoint grid: the RMS bound is an integral, which the design
    grid's uniform endpoint-inclusive average approximates only to O(1/n).
    """
    h_td = (fz.theta_dot_max - fz.theta_dot_min) / n
    h_al = (d.alpha_max - d.alpha_min) / n
    td = fz.theta_dot_min + h_td * (np.arange(n) + 0.5)
    al = d.alpha_min + h_al * (np.arange(n) + 0.5)
    rms = lower_bounds(disturbance_grid(d, td, al))[0]
    ends = lower_bounds(disturbance_grid(d, np.linspace(fz.theta_dot_min, fz.theta_dot_max, n),
                                         np.linspace(d.alpha_min, d.alpha_max, n)))[1]
    return rms, ends


def _deflection(ctx: StageContext) -> pd.DataFrame | None:
    return ctx.table("tables/deflection.csv") if _has(ctx, "tables/deflection.csv") else None


def _deflection_column(ctx: StageContext, keys: pd.DataFrame) -> list[str]:
    """For each (reading, controller, reference, noise) row of ``keys``: where the runs leave the range."""
    df = _deflection(ctx)
    out = []
    for r in keys.itertuples():
        if df is None:
            out.append("")
            continue
        g = df[(df.reading == r.reading) & (df.controller == r.controller) & (df.reference == r.reference)
               & (df.noise.astype(str) == str(r.noise))]
        bad = g[g.leaves_range.astype(str).isin(["True", "yes"])]
        if not len(g):
            out.append("")
        elif not len(bad):
            out.append(f"stays (max {fmt(g.max_abs_tip_m.max(), 2)} m)")
        else:
            where = "every α" if len(bad) == len(g) else "α = " + ", ".join(fmt(a) for a in bad.alpha)
            out.append(f"⚠ leaves at {where} (max {fmt(bad.max_abs_tip_m.max(), 2)} m)")
    return out


# --------------------------------------------------------------------------- findings
def _verdict_and_findings(doc: Document, ctx: StageContext, table: _Tables) -> None:
    """The verdict line, the contents, and the findings: one item per result, each chosen by it."""
    doc.verdict(_verdict(ctx))
    doc.toc()
    doc.h(1, SEC["findings"])
    items = [_claims_item(ctx), _gain_item(ctx), _fuzzy_item(ctx), _noise_item(ctx), _required_item(ctx),
             _sampled_sentence(ctx, *_rec(ctx)), _undamped_item(ctx), _limit_item(ctx), _deflection_item(ctx),
             _montecarlo_item(ctx), _paper_hybrid_item(ctx)]
    doc.ul([it for it in items if it])


def _required(ctx: StageContext) -> pd.DataFrame:
    """The required certificates' rows, as the gate judged them."""
    cert = _judged(ctx)
    return cert[cert.required.astype(str) == "yes"]


def _verdict(ctx: StageContext) -> str:
    s: Study = ctx.study
    rec = _recommended(ctx)
    tp = _claim_tally(ctx.table("tables/claims.csv"), "paper")
    counted = sum(tp.values()) - tp["n/a"]
    claims_part = ("none of the paper's claims that we could test holds under the reading that implements it "
                   "as printed" if tp["yes"] == 0 else
                   f"as printed, {tp['yes']} of the {counted} claims we could test "
                   f"{'holds' if tp['yes'] == 1 else 'hold'} ({tp['partly']} partly)")
    sets = _gain_sets(ctx)
    ks = sets[sets.controller.str.endswith("K*S")]
    gain_part = ""
    if len(ks):
        iv = _interval(ks.text.iloc[0])
        if iv and iv[0] > 0 and math.isinf(iv[1]):
            gain_part = (f"; eq. 30's ‖K‖ ≤ 0.22 is the wrong way round (for the rigid linearised loop with K "
                         f"multiplying S, stability needs K > {_n(iv[0], 4)}; the bound on the flexible loop is "
                         f"in {_link('app_gain', 'Appendix A')})")
    req = _required(ctx)
    held = int(req.holds.map(_holds).sum())
    cert_part = (f"holds all {len(req)} of its required certificates" if held == len(req) else
                 f"holds {held} of its {len(req)} required certificates")
    zeta = _n(s.plant.zeta)
    damping = (f"every certificate for the real arm rests on an assumed structural damping ζ = {zeta}"
               if s.plant.zeta > 0 else "with no structural damping (ζ = 0) nothing can be certified for the "
               "real arm")
    judged = ("does not do what the paper says" if 2 * tp["yes"] < counted else "does much of what the paper says")
    return (f"**Verdict.** The paper's design {judged}: {claims_part}{gain_part}. "
            f"The study's recommended design, {rec}, {cert_part}{_verdict_noise(ctx)}; {damping}."
            + _design_verdict(ctx, rec) + _accuracy_sentence(ctx, rec))


def _accuracy_sentence(ctx: StageContext, rec: str) -> str:
    """The recommended design's accuracy against the paper's claim, in one plain sentence, and how
    much of its error is the noise's (``tables/limit.csv``: worst alpha, sine, angle noise)."""
    if not _has(ctx, "tables/limit.csv"):
        return ""
    lim = ctx.table("tables/limit.csv")
    th = lim[(lim.design == rec) & (lim.noise_on == "theta") & lim.metric.notna()]
    if not len(th):
        return ""
    w = th.loc[th.metric.idxmax()]
    share = 1.0 - float(w.clean_metric) / float(w.metric) if w.metric > 0 else math.nan
    return (f" In one sentence: on the paper's sine under its angle noise the recommended design's worst error "
            f"is {_n(w.metric, 3)} rad (mean |e|, α = {_n(w.alpha)}), {_n(w.metric / 0.02, 2)} times the "
            f"0.02 rad the paper claims for its hybrid; without the noise it is {_n(w.clean_metric, 3)} rad, "
            f"so the noise is {_n(100 * share, 2)} % of it.")


def _verdict_noise(ctx: StageContext) -> str:
    """'; under the paper's noise it ...': the recommended design's noisy sweep, or ''."""
    noisy = _noisy(ctx)
    if noisy is None:
        return ""
    rec_r, rec_k = _rec(ctx)
    g = noisy[(noisy.reading == rec_r) & (noisy.controller == rec_k)]
    if not len(g):
        return ""
    start = _n(ctx.study.simulation.metric_start)
    nd = int(g.n_diverged.sum())
    sine = g[(g.reference == "sine") & (g.noise == "theta") & (g.n_diverged == 0)]
    runs = int(g.n_runs.sum())
    head = f"diverges in {nd} of {runs}" if nd else f"never diverges in {runs}"
    head += " runs of the α sweep"
    tail = ""
    if len(sine):
        span = f"{_n(sine.metric.min(), 3)}–{_n(sine.metric.max(), 3)} rad"
        tail = (f" and tracks the sine to a mean |e| (t ≥ {start} s) of {span}"
                + (" where it does not" if nd else "") + " (the paper claims 0.02 rad)")
    return "; under the paper's noise it " + head + tail


def _claims_item(ctx: StageContext) -> str:
    cl = ctx.table("tables/claims.csv")
    tallies = {r: _claim_tally(cl, r) for r in ("paper", "corrected", "optimised") if f"holds_{r}" in cl}
    uncounted = cl[cl["counted"].astype(str) != "yes"].claim_id.tolist() if "counted" in cl else []
    stand = cl[cl["stand_in"].fillna("").astype(str) != ""].claim_id.tolist() if "stand_in" in cl else []
    return ("Claims of Section V (" + _link("claims", "tested") + "): "
            + "; ".join(f"**{r}** reading {_tally_text(t)}" for r, t in tallies.items()) + "."
            + (f" {', '.join(uncounted)} (the eq. 26 curve is positive) is not counted: the curve is positive "
               "along diverging runs too, so it certifies nothing." if uncounted else "")
            + (f" {', '.join(stand)} are about the paper's gain K = 0.22 and are n/a under the other readings, "
               "which have no such gain (the value column shows the same test on a stand-in)." if stand else ""))


def _gain_item(ctx: StageContext) -> str | None:
    d = ctx.study.disturbance
    sets = _gain_sets(ctx)
    if not len(sets):
        return None
    stab, none = [], []
    for r in sets.itertuples():
        mult = {"e": "e", "S": "S", "e_dot": "ė"}.get(r.controller.split()[-1].replace("K*", ""), r.controller)
        iv = _interval(r.text)
        if iv is None:
            none.append(mult)
        else:
            lo, hi = iv
            stab.append(f"with K multiplying {mult} exactly when "
                        + (f"K > {_n(lo)}" if math.isinf(hi) else f"{_n(lo)} < K < {_n(hi)}"))
    text = ("The paper's ‖K‖ ≤ 0.22 (eq. 30) points the wrong way. The rigid linearised loop of the H∞ branch "
            f"alone is stable for every α ∈ [{_n(d.alpha_min)}, {_n(d.alpha_max)}] "
            + ("; ".join(stab) if stab else "for no K"))
    if none and stab:
        text += f"; with K multiplying {' or '.join(none)} no K makes it stable"
    return text + (f". The condition is a *lower* bound on the derivative gain: it must exceed the largest "
                   f"anti-damping of eq. 18, c − bα at α = {_n(d.alpha_min)}, that is b + c = "
                   f"{_n(d.c - d.b * d.alpha_min)} N m s/rad (Routh–Hurwitz; {_link('app_gain', 'Appendix A')}).")


def _fuzzy_item(ctx: StageContext) -> str:
    s: Study = ctx.study
    d = s.disturbance
    est = ctx.table("tables/fuzzy_estimator.csv")
    full = est[est.alpha_range == est.alpha_range.iloc[0]]
    intu = full[full.variant == "intuitive_sigma2"].iloc[0]
    rms_c, max_c = _continuum_bounds(s)
    tol = 1e-6 * intu.lower_bound_max
    reach = full[full.max_abs_error <= intu.lower_bound_max + tol].variant.tolist()
    miss = full[(full.max_abs_error > intu.lower_bound_max + tol) & ~full.variant.str.startswith("intuitive")]
    return (
        f"The paper's intuitive fuzzy estimator misses d by up to {_n(intu.max_abs_error)} N m over "
        f"α ∈ [{_n(d.alpha_min)}, {_n(d.alpha_max)}], "
        + ("above" if intu.max_abs_error > s.controller.k else "within")
        + (" the paper's switching gain k = 0.4 N m (eq. 17); " if s.controller.k == 0.4 else
           f" the config's switching gain k = {_n(s.controller.k)} N m (eq. 17); ")
        + "that number rests on our reconstruction of the missing Table 2. No estimator that sees θ̇ alone can "
        f"do better than {_n(intu.lower_bound_max)} N m in the worst case or {_n(intu.lower_bound_rms)} N m RMS "
        f"on the {s.fuzzy.grid_theta_dot} × {s.fuzzy.grid_alpha} design grid ({_n(max_c)} and {_n(rms_c)} N m "
        "in the continuum limit). "
        + (f"{_capital(' and '.join(_variant(v) for v in reach))} reach the worst-case bound" if reach
           else "No optimised estimator reaches the bound")
        + (f"; {' and '.join(_variant(v) for v in miss.variant)} do not "
           f"({', '.join(_n(v) for v in miss.max_abs_error)} N m)" if len(miss) else "")
        + f" ({_link('fuzzy', 'estimator')}).")


#: The fuzzy estimator variants (tables/fuzzy_estimator.csv) in words, for prose.
_VARIANT_WORDS = {
    "intuitive_sigma2": "the intuitive estimator (variance read as σ²)",
    "intuitive_sigma": "the intuitive estimator (variance read as σ)",
    "mse_optimal": "the least-squares consequents",
    "minimax_optimal": "the minimax consequents",
    "mse_widths": "the least-squares consequents and widths",
    "minimax_widths": "the minimax consequents and widths",
}


def _variant(name: str) -> str:
    return _VARIANT_WORDS.get(str(name), str(name).replace("_", " "))


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def _noise_item(ctx: StageContext) -> str | None:
    rec = _recommended(ctx)
    ns = _noise_sentence(ctx, rec)
    return (f"Under the paper's noise, the recommended design {rec} over the α sweep: {ns}. The paper "
            f"claims 0.02 ± 0.01 rad for its hybrid ({_link('sweep', 'sweep')})." if ns else None)


def _required_item(ctx: StageContext) -> str:
    req = _required(ctx)
    held = int(req.holds.map(_holds).sum())
    fails = req[~req.holds.map(_holds)]
    return (f"Required certificates of {_recommended(ctx)}: {held} of {len(req)} hold (solver, float and exact "
            "rational re-check)"
            + (". Not holding: " + "; ".join(f"`{r.kind}` ({_reason(r.certificate)})"
                                              for r in fails.itertuples()) if len(fails) else "")
            + f"; see {_link('certificates')}.")


def _undamped_item(ctx: StageContext) -> str | None:
    if not _has(ctx, "tables/mode_growth.csv"):
        return None
    d = ctx.study.disturbance
    mg = ctx.table("tables/mode_growth.csv")
    und = mg[mg.damping.str.startswith("zeta=0 ") & (mg.growth_computed_1_s > 0)]
    if len(und):
        return (f"Without damping (ζ = 0) and with the hub anti-damped (α < c/b = {_n(d.c / d.b)}) no "
                "controller whose rate gain rolls off stabilises the beam: for the recommended design every "
                f"mode from {int(und['mode'].min())} on grows (up to {_n(und.growth_computed_1_s.max(), 3)} "
                f"1/s; {_link('prop1', 'Proposition 1')}).")
    return ("Without damping no mode of the recommended design's loop grows in this model "
            f"({_link('prop1', 'Proposition 1')}).")


def _limit_item(ctx: StageContext) -> str | None:
    if not _has(ctx, "tables/limit.csv"):
        return None
    lim = ctx.table("tables/limit.csv")
    th = lim[(lim.noise_on == "theta") & (lim.design == _recommended(ctx))]
    if not len(th):
        return None
    top = th.loc[th.limit_known_metric.idxmax()]
    return (f"No linear controller that knows α, with the designs' own torque and rate budgets, "
            f"tracks the sine under the angle noise better than a mean |e| of "
            f"{_n(top.limit_known_metric, 3)} rad (at α = {_n(top.alpha)}; "
            f"{_n(top.limit_known_rms, 3)} rad rms); the limit is 0 where the plant is not "
            f"anti-damped (α ≥ c/b). The recommended design is {_n(top.ratio_known, 3)} times that "
            f"limit there; against the best single baseline LTI controller that does not know α "
            f"(an upper estimate, {_n(top.unknown_estimate_metric, 3)} rad at its worst α) it is "
            f"{_n(top.ratio_unknown, 3)} ({_link('limit', 'limit')}).")


def _deflection_item(ctx: StageContext) -> str | None:
    df = _deflection(ctx)
    if df is None or not len(df):
        return None
    lim_frac = float((df.limit_m / df.L_m).iloc[0])
    parts = []
    for r, g in df.groupby("reading", sort=False):
        bad = g[g.leaves_range.astype(str).isin(["True", "yes"])]
        parts.append(f"{r}: {len(bad)} of {len(g)} (largest |w(L)| {_n(g.max_abs_tip_m.max(), 3)} m on the "
                     f"{_n(g.L_m.iloc[0])} m link)")
    # what the task itself demands: the tip under perfect tracking of the sine (sin t)
    link = registry.model_for(ctx.study, _recommended(ctx))
    ideal = link.tip_for_hub_motion(1.0)
    task = (f" Tracking the sine reference (1 rad at 1 rad/s) perfectly would itself bend the tip by "
            f"{_n(ideal, 3)} m in steady state (linear model, `FlexibleLink.tip_for_hub_motion`), "
            + (f"{_n(ideal / (lim_frac * link.plant.L), 2)} times the limit: the paper's task leaves the "
               "range whatever the controller." if ideal > lim_frac * link.plant.L else
               "within the limit: the flagged runs are the controllers' doing."))
    return (f"The beam model is a small-deflection model; we flag every simulated run whose tip leaves "
            f"|w(L)| ≤ {_n(lim_frac)} L: " + "; ".join(parts) + ". Results of flagged runs describe the "
            "model, not the arm." + task)


def _montecarlo_item(ctx: StageContext) -> str | None:
    if not _has(ctx, "tables/montecarlo_summary.csv"):
        return None
    summ = ctx.table("tables/montecarlo_summary.csv")
    groups = []
    for (nd, nr, up), g in summ.groupby(["n_diverged", "n_runs", "upper95_one_sided"], sort=False):
        who = ", ".join(g.controller)
        groups.append(f"{who}: {int(nd)} of {int(nr)} runs diverged"
                      + (" each" if len(g) > 1 else "") + f", P(divergence) ≤ {_n(up, 3)} at 95 % confidence")
    return ("Monte Carlo over the uncertain plant and the noise (" + _link("montecarlo", "Monte Carlo")
            + "): " + "; ".join(groups) + ".")


def _as_well(ours: float, theirs: float, tol: float = 0.1) -> str:
    """How ``theirs`` compares with ``ours`` in words (within ``tol`` relative: "as well as")."""
    if abs(theirs - ours) <= tol * ours:
        return "as well as"
    return "better than" if theirs < ours else "worse than"


def _paper_hybrid_item(ctx: StageContext) -> str | None:
    """The paper's hybrid beside the recommended design on the runs where it does not diverge
    (Monte Carlo under the paper's noise), and the hybrids without noise (the sweep)."""
    rec = _recommended(ctx)
    if not _has(ctx, "tables/montecarlo.csv"):
        return None
    mc = ctx.table("tables/montecarlo.csv")
    mine, paper = mc[mc.controller == rec], mc[mc.controller == "paper/hybrid"]
    if mine.empty or paper.empty:
        return None
    ok = paper[~paper.diverged.astype(bool)]
    if ok.empty:
        return f"The paper's own hybrid diverges in every one of its {len(paper)} Monte Carlo runs."
    e_rec, e_pap = float(mine.metric.median()), float(ok.metric.median())
    t_rec, t_pap = float(mine.rms_torque.median()), float(ok.rms_torque.median())
    text = (f"The paper's own hybrid, on the {len(ok)} of {len(paper)} Monte Carlo runs where it does not "
            f"diverge, tracks {_as_well(e_rec, e_pap)} {rec} (median metric {_n(e_pap, 3)} against "
            f"{_n(e_rec, 3)} rad) at {_n(t_pap / t_rec, 2)} times its rms torque ({_n(t_pap, 3)} against "
            f"{_n(t_rec, 3)} N m).")
    return text + (_clean_hybrids(ctx, rec) or "")


def _clean_hybrids(ctx: StageContext, rec: str) -> str | None:
    """Without noise, the hybrids' sine tracking beside ``rec``'s (tables/sweep.csv medians over α)."""
    if not _has(ctx, "tables/sweep.csv"):
        return None
    sw = ctx.table("tables/sweep.csv")
    sw = sw[(sw.reference == "sine") & (sw.noise.astype(str) == "none")]
    label = sw.reading + "/" + sw.controller
    med = {k: float(g.mean_abs_error.median()) for k, g in sw.groupby(label) if not g.diverged.astype(bool).any()}
    if rec not in med:
        return None
    better = [k for k in ("paper/hybrid", "corrected/hybrid") if k in med and med[k] < 0.9 * med[rec]]
    if not better:
        return None
    mc = ctx.table("tables/montecarlo.csv") if _has(ctx, "tables/montecarlo.csv") else None

    def one(k: str) -> str:
        text = (f" Without noise, the {k} tracks the sine better than {rec} (median mean |e| over the α sweep "
                f"{_n(med[k], 3)} against {_n(med[rec], 3)} rad)")
        g = mc[mc.controller == k] if mc is not None else pd.DataFrame()
        if g.empty:
            return text + "."
        d = g.diverged.astype(bool)
        return (text + f"; with the noise {int(d.sum())} of {len(g)} of its Monte Carlo runs diverge and the "
                f"rest reach a median metric of {_n(float(g.metric[~d].median()), 3)} rad.")

    return "".join(one(k) for k in better)


def _why_not(text: str) -> str:
    """The reason a certificate does not hold: the text after '-- does not hold:' (may be empty)."""
    m = re.search(r"--\s*does not hold:?\s*(.*)$", str(text))
    return m[1].strip() if m else ""


def _reason(text: str) -> str:
    """:func:`_why_not` for prose: says so when the table gives no detail."""
    why = _why_not(text).rstrip(" :")
    if len(why.split()) <= 2:
        return (f"“{why}”, " if why else "") + "no further detail in `tables/certificates.csv`"
    return why


def _statement(text: str) -> str:
    return str(text).split(" -- ")[0].strip()


# --------------------------------------------------------------------------- sections
def _model_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    s: Study = ctx.study
    modes = ctx.table("tables/modes.csv")
    conv = ctx.table("tables/modes_convergence.csv")
    lin = ctx.table("tables/linearisation.csv")
    doc.h(1, SEC["plant"])
    doc.p(
        f"Hub inertia I_h = {_n(s.plant.I_h)} kg m², EI = {_n(s.plant.EI)} N m², ρ = {_n(s.plant.rho)} kg/m, "
        f"tip mass m = {_n(s.plant.m)} kg, L = {_n(s.plant.L)} m; the link is an Euler–Bernoulli beam "
        f"clamped to the hub in the rotating frame (eq. 8-10), discretised with "
        f"{s.discretisation.n_elements} Hermite-cubic elements and reduced to its first "
        f"{s.discretisation.n_modes} modes; modal damping ζ = {_n(s.plant.zeta)}. The beam equation is linear: "
        "it holds for small deflections, and runs that leave that range are flagged below."
    )
    n_el = int(modes.n_elements.iloc[0])
    table(modes.drop(columns=["n_elements"]), f"First five flexible natural frequencies ({n_el} elements): "
          "clamped hub, and hub free to rotate with inertia I_h (pinned).")
    fine = conv[conv.n_elements == conv.n_elements.max()]
    orders = conv[conv.observed_order.notna() & (conv.rel_error > 1e-8) & (conv.n_elements >= 8)]
    doc.p(
        f"Against the exact roots of the characteristic equations the finest mesh "
        f"({int(fine.n_elements.iloc[0])} elements) is within {_n(fine.rel_error.max(), 2)} relative for all five "
        f"modes; the observed order of convergence (8 or more elements, errors above 10⁻⁸) lies between "
        f"{_n(orders.observed_order.min(), 3)} and {_n(orders.observed_order.max(), 3)}, the h⁴ rate of Hermite cubics."
    )
    doc.figure("figures/modes_convergence.png", "Finite-element frequency error against element count.")
    piv = (lin.groupby(["model", "alpha"], sort=True)
           .agg(theta_dot_coefficient=("theta_dot_coefficient", "first"),
                max_real_part=("max_real_part", "first"),
                asymptotically_stable=("asymptotically_stable", "first"))
           .reset_index())
    table(piv, "Linearised open-loop plant (eq. 18) and the paper's eq. 30 as printed: largest real part of "
          "the poles (all poles in `tables/linearisation.csv`).")
    stable_any = bool(piv.asymptotically_stable.astype(str).isin(["True", "yes"]).any())
    doc.p(
        f"The θ̇ coefficient of the linearised disturbance is c − bα: positive (anti-damping) for "
        f"α < c/b = {_n(s.disturbance.alpha_antidamped)}. Our rigid transfer function is θ/τ = 1/(J s² + (bα − c) s) "
        f"with J = {_n(s.plant.J_rigid)} kg m²; the paper's eq. 30, s/(s² + 0.2α − 0.02), has a zero where ours "
        "has the integrator, lacks the inertia, and adds a constant to s² (dimensionally, bα − c multiplies s). "
        + ("Neither is asymptotically stable at any α of the table, so neither has a finite H∞ norm."
           if not stable_any else "Some rows are asymptotically stable (see the table).")
    )


def _fuzzy_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    s: Study = ctx.study
    est = ctx.table("tables/fuzzy_estimator.csv")
    doc.h(1, SEC["fuzzy"])
    full = est[est.alpha_range == est.alpha_range.iloc[0]]
    intu = full[full.variant == "intuitive_sigma2"].iloc[0]
    best = full.loc[full.max_abs_error.idxmin()]
    rms_c, max_c = _continuum_bounds(s)
    ok = bool(intu.paper_k_0p4_ok) if isinstance(intu.paper_k_0p4_ok, (bool, np.bool_)) else _holds(intu.paper_k_0p4_ok)
    doc.p(
        "Equations 11, 17 and 29 (estimator) and 20-22, 31 (weighting). The paper's intuitive estimator "
        f"(7 Gaussian sets, σ² = 0.02, with our reconstruction of the missing Table 2, on which the number "
        f"depends) misses d by up to {_n(intu.max_abs_error)} N m over θ̇ ∈ [{_n(s.fuzzy.theta_dot_min)}, "
        f"{_n(s.fuzzy.theta_dot_max)}] rad/s and α ∈ [{_n(s.disturbance.alpha_min)}, {_n(s.disturbance.alpha_max)}], "
        f"so the paper's k = 0.4 does {'' if ok else 'not '}satisfy eq. 17 there. At each θ̇ the disturbance "
        "spans an interval over α, so no estimator that sees θ̇ alone can do better than half its width in the "
        f"worst case, {_n(intu.lower_bound_max)} N m, or its standard deviation in the mean square: "
        f"{_n(intu.lower_bound_rms)} N m RMS on the {s.fuzzy.grid_theta_dot} × {s.fuzzy.grid_alpha} design grid, "
        f"{_n(rms_c)} N m in the continuum limit (worst case {_n(max_c)} N m there). The casadi/IPOPT-optimised "
        f"consequents reach {_n(best.max_abs_error)} N m ({best.variant}); each optimum is confirmed by a linear "
        "least-squares or linear-programming solve (`tables/fuzzy_optimisation.csv`)."
    )
    table(est, "`tables/fuzzy_estimator.csv`: one row per estimator variant and α range (errors and bounds on "
          "the design grid).")
    _figs(doc, ctx, "fuzzy", {
        "fuzzy_memberships": "Input memberships under both readings of “variance 0.02” (σ² and σ).",
        "fuzzy_estimates": "d over the α range and d̂ against θ̇, for each estimator variant.",
        "fuzzy_error": "Estimation error d − d̂ (the paper's Fig. 6a) for α ∈ {−1, 0, 1}, against ±k = ±0.4.",
        "fuzzy_weights": "Neuro-fuzzy weights k_s and k_i against θ̇ (Table 3 rules).",
    }, table, aside=("fuzzy_memberships", "fuzzy_estimates", "fuzzy_weights"))


def _controllers_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    doc.h(1, SEC["readings"])
    rd = ctx.table("tables/readings.csv")
    readings = list(dict.fromkeys(rd.reading))
    doc.p("**paper** implements the equations as printed; **corrected** is what a control engineer would "
          "accept; the **optimised** designs (" + _link("design", "design") + ") are the corrected reading's "
          f"controllers behind a rate observer, tuned by optimisation. Each choice of the {len(readings)} written "
          "readings, its value, its source and why:")
    table(rd[["reading", "parameter", "value", "source", "justification"]],
          "Every choice of each reading: its value, its source and why (`tables/readings.csv`).", aside=True)
    ctl = ctx.table("tables/controllers.csv")
    cols = [c for c in ("reading", "controller", "kp", "kd", "max_re_rigid", "max_re_flex", "gamma") if c in ctl]
    doc.p("Each controller linearised at the origin as τ ≈ −(k_p θ + k_d θ̇): gains and the largest real part "
          "of the closed-loop poles over α ∈ [−1, 1] for the rigid and the N-mode model (negative: stable).")
    table(ctl[cols], "`tables/controllers.csv` (excerpt; every constant in the CSV)")
    if _has(ctx, "tables/hinf_design.csv"):
        hd = ctx.table("tables/hinf_design.csv")
        gains = [c for c in ("k_e", "k_ed", "k_v", "kp_dc", "kd_dc", "poles") if c in hd]
        table(hd[[c for c in hd.columns if c not in gains]],
              "`tables/hinf_design.csv`: the synthesised H∞ controller of the corrected reading at the α "
              "vertices (LMI bound and python-control's norm).", aside=True)
        table(hd[[c for c in ("vertex_alpha", *gains) if c in hd]],
              "`tables/hinf_design.csv`: its gains and closed-loop poles at the same vertices.", aside=True)


def _claims_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    s: Study = ctx.study
    sim = s.simulation
    cl = ctx.table("tables/claims.csv")
    doc.h(1, SEC["claims"])
    readings = [r for r in ("paper", "corrected", "optimised") if f"holds_{r}" in cl]
    tallies = "; ".join(f"{r}: {_tally_text(_claim_tally(cl, r))}" for r in readings)
    uncounted = cl[cl["counted"].astype(str) != "yes"] if "counted" in cl else cl.iloc[:0]
    doc.p(
        "Each claim of Section V with the rule that decides it, fixed in code before any result was seen; "
        "the rules below are printed from the same objects the code evaluates (`tables/claims.csv`, "
        "column `rule`). Verdict counts over the claims that count: " + tallies + "."
        + (" Not counted: " + ", ".join(f"{r.claim_id} ({r.claim}; its verdict words are "
                                        f"observed / partly observed / not observed)" for r in uncounted.itertuples())
           + "." if len(uncounted) else "")
    )
    cols = ["claim_id", "claim", "where", "paper_value", "test"] + [f"holds_{r}" for r in readings]
    shown = cl[[c for c in cols if c in cl]].copy()
    for r in readings:
        shown[f"holds_{r}"] = shown[f"holds_{r}"].fillna("n/a")
    table(shown.map(_pretty), "The claims and our verdicts per reading; our measured values are in "
          + _link("app_claims", "Appendix C") + ".")
    shared = []
    for col, what in (("on_diverged", "Diverged runs"), ("aggregation", "Verdict over α"),
                      ("stand_in", "Stand-ins"), ("not_counted", "Not counted")):
        if col not in cl:
            continue
        for text, g in cl.groupby(cl[col].fillna(""), sort=False):
            if text:
                shared.append(f"**{what}** ({', '.join(g.claim_id)}): {_pretty(text)}.")
    if shared:
        doc.p("Clauses shared by several rules:")
        doc.ul(shared)
    doc.p(
        f"A run counts as *diverged* once |θ| > {_n(sim.theta_max)} rad or |θ̇| > {_n(sim.theta_dot_max)} rad/s "
        f"within the {_n(sim.horizon_s)} s horizon. Which α diverge therefore depends on the horizon: a loop that "
        "is unstable with a small growth rate σ needs about ln(θ_max/θ₀)/σ to get there, so a longer horizon "
        "moves the divergence threshold towards the stable side; C02 therefore also asks the linearised loop, "
        "which does not depend on the horizon."
    )
    trk = ctx.table("tables/tracking.csv")
    piv = (trk.set_index(["reading", "controller", "reference", "noise", "alpha"]).mean_abs_error
           .unstack("alpha").reset_index())
    order = {r: i for i, r in enumerate(("paper", "corrected", "optimised"))}
    piv = piv.sort_values(["reading", "controller", "reference", "noise"],
                          key=lambda c: c.map(order) if c.name == "reading" else c, kind="stable")
    defl = _deflection(ctx)
    if defl is not None:
        piv["beyond_small_deflection"] = _deflection_column(ctx, piv)
    piv["noise"] = [sim.noise_on if str(v) in ("True", "yes") else "none" for v in piv.noise]
    piv.columns = [c if isinstance(c, str) else f"mean |e|, α = {_n(float(c))} [rad]" for c in piv.columns]
    lim = (f"|w(L)| ≤ {_n(float((defl.limit_m / defl.L_m).iloc[0]))} L" if defl is not None and len(defl)
           else "the small-deflection range")
    table(piv, f"Mean |e| over the {_n(sim.horizon_s)} s horizon (blank: diverged, or the batch failed); noise rows "
          f"pool their seeds. The last column flags every batch whose tip leaves {lim}, the range of the "
          "small-deflection beam model (`tables/deflection.csv`); all metrics in `tables/tracking.csv`.",
          aside=True)
    _figs(doc, ctx, "simulate", {
        "fig6_paper": "Fig. 6b-g equivalents, paper reading (legend: where a run leaves the small-deflection "
                      "range or diverges).",
        "fig6_corrected": "Fig. 6b-g equivalents, corrected reading.",
        "fig6_optimised": "Fig. 6 equivalents for the optimised designs (no H∞-alone and no K = 2 variant).",
        "fig7_paper": "Fig. 7a-f equivalents (with noise), paper reading.",
        "fig7_corrected": "Fig. 7a-f equivalents (with noise), corrected reading.",
        "fig7_optimised": "Fig. 7a-f equivalents (with noise), optimised designs.",
        "tip_paper": "Tip deflection w(L, t), which the paper never shows, with the small-deflection limits: "
                     "paper reading.",
        "tip_corrected": "Tip deflection w(L, t): corrected reading.",
        "tip_optimised": "Tip deflection w(L, t): optimised designs.",
    }, table, aside=("fig6_corrected", "fig6_optimised", "fig7_corrected", "fig7_optimised", "tip_paper",
                     "tip_corrected", "tip_optimised"))


def _design_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    if not _has(ctx, "tables/design.csv"):
        return
    s: Study = ctx.study
    sim = s.simulation
    dz = ctx.table("tables/design.csv")
    chk = ctx.table("tables/design_check.csv")
    doc.h(1, SEC["design"])
    trk = ctx.table("tables/tracking.csv")
    ch = trk[(trk.reading == "corrected") & (trk.controller == "hybrid") & trk.noise.astype(bool)
             & (trk.reference == "sine")]
    div = ch[ch.diverged.astype(str).isin(["True", "yes"])]
    std = math.sqrt(sim.noise_power / sim.noise_sample_time)
    if len(div):
        why = (f"Under the paper's noise the corrected hybrid diverges at α ∈ {_alphas(div.alpha)} (tracking table). "
               f"The noise (std √({_n(sim.noise_power)}/{_n(sim.noise_sample_time)}) = {_n(std, 3)} rad, held for "
               f"{_n(sim.noise_sample_time)} s) moves the measured angle by about {_n(std, 3)} rad every "
               f"{_n(sim.noise_sample_time)} s, a rate noise of order {_n(std / sim.noise_sample_time, 3)} rad/s "
               "after the derivative filter, and d grows like exp(−αθ̇) with α < 0.")
    elif len(ch):
        why = (f"Under the paper's noise the corrected hybrid does not diverge on the sine, with mean |e| "
               f"{_n(ch.mean_abs_error.min(), 3)}–{_n(ch.mean_abs_error.max(), 3)} rad over α.")
    else:
        why = ""
    dz_ = ctx.study.design
    shaping = ""
    if dz_.start_blend_s > 0:
        shaping = (f"; it tracks a start-up trajectory from the hub's rest onto θ_d over {_n(dz_.start_blend_s)} s "
                   "(`design.start_blend_s`)")
        if dz_.jump_blend_s > 0:
            shaping += (f" and blends each jump of θ_d over {_n(dz_.jump_blend_s)} s, fed forward, so that its "
                        "feedback never meets the square pulse's edge as a step (`design.jump_blend_s`)")
        shaping += ", `design/startup.py`"
    doc.p(
        why + " Every tuned design -- the paper's structure (sliding mode and hybrid behind a rate observer), "
        "three linear baselines (a 2-DOF PID with roll-off, an LQG with integral action, an H∞ mixed-sensitivity "
        "design) with the midrange feedforward of d, and the same linear feedbacks with the feedforward of an "
        "online estimate of α (every linear design's reference feedforward inverts the kept-mode link, "
        f"`design.feedforward_model`, `design/inverse.py`{shaping}) -- is tuned by the same optimiser on the "
        "same model of the sampled loop that runs (exact held-noise covariance, the discrete controller as run, "
        "the metric as the study measures it) with the same constraints (`design/optimise.py`, "
        "`design/sampled_loop.py`)."
    )
    _design_comparison(doc, dz, chk, table, learning=ctx.study.design.start_blend_s > 0,
                       qsr_imposed=lambda lab: bool(getattr(ctx.study.design, lab.split("/", 1)[1]).qsr))
    table(dz, "`tables/design.csv`: every design variable (with its bounds and whether active), the solver, "
          "each cell's predicted worst-α metric and each constraint", aside=True)
    g = (chk.groupby(["design", "reference", "noise_on"], sort=False)
         .agg(runs=("n_runs", "sum"), diverged=("diverged", "sum"), worst_metric_sim=("metric_sim", "max"),
              worst_metric_model=("metric_model", "max"), worst_torque_rel_diff=("torque_rel_diff", "max"))
         .reset_index())
    table(g, f"Re-check by simulation with fresh seeds (`tables/design_check.csv`, {s.design.check_seeds} "
          f"seeds at {s.design.check_alphas} values of α) beside the design model's prediction.", aside=True)


def _rate_worst_cell(lin: pd.DataFrame) -> str:
    """Where the rms noise rate's largest model error is: on the sine, beside the square's at the same
    alpha (the two loops the model linearises, design/sampled_loop.py), or nothing."""
    i = lin.rate_rel_diff.abs().idxmax()
    r = lin.loc[i]
    if r["reference"] != "sine":
        return ""
    sq = lin[(lin.alpha == r["alpha"]) & (lin.reference == "square")]
    if not len(sq):
        return ""
    return (f", the largest on the sine at α = {_n(r['alpha'])} against {_n(100 * sq.rate_rel_diff.abs().max(), 2)} % "
            "on the square pulse there: along the sine the model takes d's slope averaged over the period, and "
            "the slope's variation within it (a factor e^(2|α|)) is not modelled")


def _in_standard_errors(lin: pd.DataFrame) -> str:
    """How many torque and rate differences exceed two of the re-check's own standard errors
    (design_check.csv's ``*_rel_se``), and the largest in those units; nothing for a table without them."""
    if not {"torque_rel_se", "rate_rel_se"} <= set(lin.columns):
        return ""
    noise = {"theta": "θ", "torque": "τ"}
    parts = []
    for q in ("rate", "torque"):
        z = (lin[f"{q}_rel_diff"].abs() / lin[f"{q}_rel_se"]).astype(float)
        if not z.notna().any():
            continue
        i = z.idxmax()
        r = lin.loc[i]
        parts.append(f"the rms noise {q} in {int((z > 2).sum())} of {int(z.notna().sum())} cells (at most "
                     f"{_n(float(z.max()), 2)}: {r['design']}, {r['reference']}, noise on "
                     f"{noise.get(r['noise_on'], r['noise_on'])}, α = {_n(r['alpha'])}, "
                     f"{_n(100 * float(r[f'{q}_rel_diff']), 2)} % against a standard error of "
                     f"{_n(100 * float(r[f'{q}_rel_se']), 2)} %)")
    if not parts:
        return ""
    return (" The model differs from the simulation by more than two of the re-check's own standard errors "
            "(`*_rel_se` in `tables/design_check.csv`, from the spread over its seeds) in " + "; ".join(parts)
            + ": a difference below that is not resolved by the re-check.")


def _design_verdict(ctx: StageContext, rec: str) -> str:
    """One sentence: the paper's structure against the recommended design and a tuned PID, all tuned
    by the same optimiser (``tables/design_check.csv``), or nothing without that table."""
    if not _has(ctx, "tables/design_check.csv"):
        return ""
    from verify.study.design_check import recommend

    chk = ctx.table("tables/design_check.csv")
    _, raw = recommend(chk)
    hyb, pid = raw.get("optimised/hybrid"), raw.get("baseline/pid")
    if hyb is None or rec not in raw:
        return ""
    nd = int(chk[chk.design == "optimised/hybrid"].diverged.sum())
    div = f", and {nd} of its re-check runs diverged" if nd else ""
    if hyb <= raw[rec] and not nd:
        return f" Tuned by the same optimiser, the paper's hybrid structure is the best design ({_n(hyb, 3)} rad)."
    vs_pid = (f", a tuned 5-parameter PID {_n(pid, 3)} rad" if pid is not None and rec != "baseline/pid" else "")
    return (f" Tuned by the same optimiser under the same constraints, the paper's hybrid structure loses: "
            f"worst-α mean |e| averaged over the four (reference, noise) cells {_n(hyb, 3)} rad{div}, against "
            f"{_n(raw[rec], 3)} rad for {rec}{vs_pid}.")


#: design_check.csv's (reference, noise) cells, as the comparison table heads them.
_CELL_HEADS = {("sine", "theta"): "sine, noise on θ [rad]", ("sine", "torque"): "sine, noise on τ [rad]",
               ("square", "theta"): "square, noise on θ [rad]", ("square", "torque"): "square, noise on τ [rad]"}
_LINEAR_PREFIXES = ("baseline/", "adaptive/")


def _design_comparison(doc: Document, dz: pd.DataFrame, chk: pd.DataFrame, table: _Tables, *,
                       learning: bool = False, qsr_imposed=lambda lab: True) -> None:
    """Which design wins, by how much, and how well the design model predicted the simulation
    (``learning``: whether the model carries the adaptive designs' learning of alpha; ``qsr_imposed``:
    label -> whether its family is held to the QSR condition, ``design.<family>.qsr``)."""
    from verify.study.design_check import recommend, screens

    best, raw = recommend(chk)
    screen = screens(chk)
    nd_best = int(chk[chk.design == best].diverged.sum())
    worst = chk.groupby(["design", "reference", "noise_on"], sort=False)["metric_sim"].max()
    status = dz[dz.quantity == "solver_status"].set_index("design")["note"].astype(str)
    rows = []
    for lab in dict.fromkeys(chk.design):
        r = {"design": lab}
        for cell, head in _CELL_HEADS.items():
            r[head] = worst.get((lab, *cell), math.nan)
        r["score [rad]"] = raw[lab]
        r["diverged runs"] = int(chk[chk.design == lab].diverged.sum())
        r["certificate screen"] = screen.get(lab, "")
        r["solver"] = status.get(lab, "").split(" after ")[0]
        rows.append(r)
    cmp = pd.DataFrame(rows).sort_values("score [rad]", kind="stable")
    text = [f"**Which design wins.** Each design's worst-α simulated metric per (reference, noise) cell on the "
            f"re-check's fresh seeds (over the runs that did not diverge); the score is their mean, and the "
            f"recommended design is, of the designs with the fewest diverged runs, the smallest score "
            f"whose certificate screen holds (QSR passivity w → θ̇ and the regional circle criterion for the "
            f"link with every omitted mode: the two of the six kinds required of the recommended design "
            f"that a robustly stable loop can fail; screened best first, up to the first that "
            f"passes): **{best}** ({_n(raw[best], 3)} rad"
            + (f"; every design diverged in some run, {best} in {nd_best}" if nd_best else "") + ")."]
    beaten = [k for k in raw if raw[k] < raw[best] and screen.get(k, "").startswith("fails")]
    if beaten:
        text.append("Better scores that fail the screen, so not recommended: "
                    + "; ".join(f"{k} {_n(raw[k], 3)} rad ({screen[k]})" for k in beaten) + ".")
    floors = dz[dz.quantity == "qsr_floor"].set_index("design")
    if len(floors):
        imposed = [k for k in floors.index if qsr_imposed(k)]
        free = [k for k in floors.index if k not in imposed]
        text.append("The design problem imposes the QSR condition's frequency form on the kept-mode loop "
                    "(Re T(jω) − ρ_min |T(jω)|² + ν ≥ 0 for T = w → θ̇, ρ_min = design.qsr_rho_min: necessary for "
                    "the certificate to prove an index ρ ≥ ρ_min, a design margin, not the certificate)"
                    + (f" on {', '.join(imposed)}" if imposed else "")
                    + (f"; not on {', '.join(free)} (the floor the design reaches: "
                       + ", ".join(f"{k} {_n(float(floors.value[k]), 3)}" for k in free)
                       + " rad/(N m s), designed without it: design.<family>.qsr = false)" if free else "")
                    + ".")
    paper = [k for k in ("optimised/hybrid", "optimised/smc") if k in raw]
    if paper:
        def one(k: str) -> str:
            nd = int(chk[chk.design == k].diverged.sum())
            return (f"{k} {_n(raw[k], 3)} rad ({_n(raw[k] / raw[best], 2)}× the recommended"
                    + (f"; {nd} diverged run{'s' if nd > 1 else ''}" if nd else "") + ")")
        text.append("The paper's structure, tuned by the same optimiser under the same constraints, scores "
                    + ", ".join(one(k) for k in paper) + ".")
    if "baseline/pid" in raw and best != "baseline/pid":
        text.append(f"A 5-parameter 2-DOF PID with the midrange feedforward (baseline/pid) scores "
                    f"{_n(raw['baseline/pid'], 3)} rad; the feedforward of the estimated α is what the "
                    f"recommended design adds.")
    lin = chk[chk.design.astype(str).str.startswith(_LINEAR_PREFIXES) & (chk.design != "baseline/mixsyn")]
    if len(lin):
        t, r = lin.torque_rel_diff.abs().max(), lin.rate_rel_diff.abs().max()
        a0 = lin[lin.alpha == 0.0]
        text.append(f"The design model against the simulation (linear designs but the mixed-sensitivity one): the "
                    f"rms noise torque within {_n(100 * t, 2)} %, the rms noise rate within {_n(100 * r, 2)} %"
                    + (f" ({_n(100 * a0.rate_rel_diff.abs().max(), 2)} % at α = 0, where d is linear in θ̇)"
                       if len(a0) else "") + _rate_worst_cell(lin)
                    + f"; the metric within {_n(100 * lin.metric_rel_diff.abs().max(), 2)} % ("
                    + ("the model carries the adaptive designs' learning of α along their start-up "
                       "trajectory, not the noise of the estimate" if learning else
                       "the adaptive designs' estimate of α converges during the run; the model assumes it known")
                    + ")."
                    + _in_standard_errors(lin))
    rec = chk[(chk.design == best) & (chk.diverged == 0)]
    lim = dz[(dz.design == best) & dz.quantity.isin(["rate_rms_theta", "torque_rms_theta"])]
    if len(rec) and len(lim):
        budget = dict(zip(lim.quantity, lim.upper_bound.astype(float), strict=True))
        over, resolved = [], False
        for col, q, unit, se_col in (("rms_noise_rate_sim", "rate_rms_theta", "rad/s", "rate_rel_se"),
                                     ("rms_noise_torque_sim", "torque_rms_theta", "N m", "torque_rel_se")):
            i = rec[col].astype(float).idxmax()
            v, bud = float(rec.loc[i, col]), budget.get(q, math.nan)
            se = float(rec.loc[i, se_col]) if se_col in rec.columns else math.nan
            if math.isfinite(bud) and v > bud:
                excess = v / bud - 1.0
                # resolved: more than two of the re-check's standard errors over (else sampling error)
                resolved |= not math.isfinite(se) or excess > 2.0 * se
                over.append(f"{'rate' if 'rate' in col else 'torque'} {_n(v, 4)} {unit} against the "
                            f"{_n(bud, 3)} {unit} budget, {_n(100 * excess, 2)} % over"
                            + (f" (standard error {_n(100 * se, 2)} %)" if math.isfinite(se) else "")
                            + f" at α = {_n(rec.loc[i, 'alpha'])} ({rec.loc[i, 'reference']}, noise on "
                            f"{ {'theta': 'θ', 'torque': 'τ'}.get(rec.loc[i, 'noise_on'], rec.loc[i, 'noise_on'])})")
        if over:
            text.append((f"Measured, {best} exceeds a budget the model says it meets: rms noise " if resolved else
                         f"Measured, {best} is over a budget by less than two of the re-check's standard errors "
                         "(sampling error, not resolved): rms noise ")
                        + "; ".join(over) + ".")
    opt = chk[chk.design.astype(str).str.startswith("optimised/")]
    if len(opt):
        text.append(f"For the paper's structure the model (its switching term at a describing-function gain) is "
                    f"off the simulated metric by up to {_n(100 * opt.metric_rel_diff.abs().max(), 2)} %: a "
                    "design model that is not the loop that runs.")
    doc.p(" ".join(text))
    table(cmp, "Every tuned design ranked (`tables/design_check.csv`; solver: `tables/design.csv`).")


def _certificates_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    s: Study = ctx.study
    cert = _judged(ctx)
    rec_r, rec_k = _rec(ctx)
    doc.h(1, SEC["certificates"])
    req = cert[cert.required.astype(str) == "yes"]
    ok = req[req.holds.map(_holds)]
    doc.p(
        f"{len(cert)} certificates; {len(req)} are required for the study's recommended design and "
        f"{len(ok)} of those hold. A certificate holds only when the solver reported `optimal` and the solution "
        "passed a float re-check with margins and an exact rational-arithmetic re-check (`verify/certify/exact.py`), "
        "and the gate proved it: its proof re-checked on the study's system as rebuilt from the config, the "
        "designs re-derived (`tables/gate.csv`; what this report prints, not the table's own flags). "
        "`python -m verify check` (run by the test suite) fails if a required one does not. "
        "The *margin* is the smallest eigenvalue of the matrices that must be positive definite (for sampled-data "
        "rows the smallest exact-check margin over the α cells): a row can hold only with a positive margin, "
        "but a positive margin is not enough, since the exact re-check decides; the paper's own arguments "
        "(eq. 26, eq. 30) are not LMIs and have no margin."
    )
    by = (cert.assign(holds=cert.holds.map(lambda x: "holds" if _holds(x) else "does not hold"))
          .pivot_table(index="reading", columns="holds", values="kind", aggfunc="count", fill_value=0)
          .reset_index())
    by.columns.name = None
    by = by[["reading"] + [c for c in ("holds", "does not hold") if c in by]]
    table(by, "Certificates per reading (every row in " + _link("app_cert", "Appendix B") + ").")
    mine = cert[(cert.reading == rec_r) & (cert.controller == rec_k)].copy()
    if len(mine):
        mine["statement"] = mine.certificate.map(_statement)
        mine["why_not"] = mine.certificate.map(_why_not)
        mine.loc[mine.holds.map(_holds), "why_not"] = ""
        cols = ["kind", "holds", "required", "statement", "margin", "exact_check"]
        if (mine.why_not != "").any():
            cols.insert(4, "why_not")
        table(_kind_words(mine[cols]),
              f"The certificates of the recommended design {rec_r}/{rec_k}, with the full statement and, "
              "for a row that does not hold, the full reason (solver status and model in "
              + _link("app_cert", "Appendix B") + ").")
    gb = ctx.table("tables/gain_bound.csv")
    if len(_gain_sets(ctx)):
        doc.p("The paper's gain bound is taken apart step by step in " + _link("app_gain", "Appendix A")
              + ": eq. 30 evaluated literally, and the true set of gains for which the linearised loop is "
              f"asymptotically stable for every α ({len(gb[gb.part == 'true_set'])} rows: closed form and a "
              "guardian-map bisection, rigid and flexible).")
    if _has(ctx, "tables/sampled.csv"):
        sd = _sampled_summary(ctx)
        n_bad = int((sd.unstable_alphas > 0).sum())
        doc.p("The LMIs certify the continuous-time linearised loop. The simulated loop is sampled "
              f"({_n(s.simulation.sample_rate_hz)} Hz, zero-order hold, discrete derivative filter); its exact "
              "one-sample linear map on a grid of α (numerical, not a proof; the sampled-data certificates above "
              "are the proof) gives the growth rates ln|λ|·f_s below: negative is stable. "
              + (f"{n_bad} of {len(sd)} controllers are not stable at some grid point." if n_bad else
                 f"All {len(sd)} controllers are stable at every grid point."))
        table(sd, "`tables/sampled.csv` summarised per controller: largest growth rate of the sampled-data loop "
              "and largest real part of the continuous-time loop over the α grid, and the α where the sampled "
              "loop is not stable.", aside=True)
    _figs(doc, ctx, "certificates", {"eq26": "The paper's eq. 26 “stability substantiation curve” along simulated "
                                     "runs, and a run that diverges while the curve stays positive (each "
                                     "quantity on its own axis)."}, table, aside=("eq26",))


def _truncation_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    if not _has(ctx, "tables/truncation.csv"):
        return
    s: Study = ctx.study
    tr = ctx.table("tables/truncation.csv")
    res = ctx.table("tables/residual.csv")
    mg = ctx.table("tables/mode_growth.csv")
    d = s.disturbance
    doc.h(1, SEC["truncation"])
    doc.p(
        "Every certificate above is posed on a model that keeps N flexible modes; the arm has infinitely many. "
        "The reduced model keeps the hub-beam system's own first N modes exactly (pinned basis), so what it "
        "leaves out is exactly the remaining modes, which act on the loop only through the hub: from the hub "
        "torque to the hub rate they are output-strictly passive with index δ = 1 / Σ_{i>N} θ_i² / (2 ζ_i ω_i), "
        "summed over every mode of the FE link enclosed in ball arithmetic (`verify/certify/fe_modes.py`, "
        "`verify/certify/truncation.py`). The truncation-robust certificates close the kept loop through that port and "
        "hold for the FE link with *every* mode, under the damping assumption; they are continuous-time "
        "idealisations (the controller's continuous linearisation), and the sampled loop with every mode has "
        "its own certificate (`sampled_truncation_robust_stability`). The table gives, for every controller, "
        "the worst growth rate over α as the kept modes grow (mesh refined so that the highest kept mode is "
        "converged to 10⁻⁶), in continuous time and sampled."
    )
    show = tr[tr.controller.isin(["hybrid", "smc"])]
    cols = ["reading", "controller", "damping", "n_modes", "n_elements", "omega_N_rad_s", "max_re_1_s",
            "unstable_alpha", "sampled_max_growth_1_s", "sampled_unstable_alpha"]
    table(show[cols], "`tables/truncation.csv` (hybrid and sliding mode; the CSV has every controller)", aside=True)
    r0 = res.iloc[0]
    shortage = d.c - d.b * d.alpha_min
    doc.p(f"Residual bound for the recommended design's plant ({r0.damping}): with N = {int(r0.n_modes)} the "
          f"omitted modes' passivity index is proven ≥ δ = {_n(r0.delta_proven, 3)} N m s/rad "
          f"(ω_N+1 ≥ {_n(r0.omega_next_lower_rad_s, 6)} rad/s, every FE mode enclosed); the sum rule "
          f"1/I_h − 1/J alone would prove only {_n(r0.delta_sum_rule, 3)} (`tables/residual.csv`). The kept loop "
          f"needs δ above its high-frequency shortage, the hub anti-damping c − bα = {_n(shortage, 3)} N m s/rad "
          f"at α = {_n(d.alpha_min)}: here δ is {'above' if r0.delta_proven > shortage else 'not above'} it.")
    if "certified_zeta_min" in tr and tr.certified_zeta_min.notna().any():
        m0 = tr[tr.certified_zeta_min.notna()].iloc[0]
        doc.p(f"Damping: the recommended design's truncation-robust stability is certified down to "
              f"ζ = {_n(m0.certified_zeta_min, 3)}; its loop with 16 modes (converged mesh) is stable down to "
              f"ζ = {_n(m0.zeta_margin, 3)}, its true damping margin (both by bisection, "
              f"`tables/truncation.csv`).")
    undamped = mg[mg.damping.str.startswith("zeta=0 ")]
    grow = undamped[undamped.growth_computed_1_s > 0]
    i0 = int(grow["mode"].min()) if len(grow) else None
    doc.h(2, SEC["prop1"])
    doc.p(
        "Let ζ = 0 and c − bα > 0 (α < c/b). For any linear controller whose transfer function K(s) from the "
        "measured angle to the torque is proper (every real derivative is filtered; a zero-order hold is too), "
        "the rate impedance Z(s) = K(s)/s has Re Z(jω) → 0 as ω → ∞. A flexible mode i of frequency ω_i and "
        "hub participation θ_i then moves, to first order in θ_i², to the growth rate "
        "σ_i = θ_i²/2 [(c − bα) − Re Z(jω_i)] − ζ_i ω_i: with ζ = 0 the bracket tends to c − bα > 0 while "
        "θ_i² > 0 for every mode, so all modes beyond some i₀ grow: the closed loop of the arm with all its "
        "modes is unstable, however many modes a model keeps. With structural damping ζ_i ω_i grows with the "
        "mode and wins. The table and figure compute it for the recommended design at "
        f"α = {_n(d.alpha_min)} with {int(mg['mode'].max())} modes: eigenvalues against the prediction"
        + (f"; undamped, every mode from i₀ = {i0} on grows." if i0 else "; no mode grows undamped here.")
    )
    doc.p("**So every certificate for the real arm rests on the damping assumption** "
          f"{res.damping.iloc[0]} (`plant.zeta`): with no damping the omitted modes are lossless and nothing can be "
          "certified.")
    table(mg[["damping", "mode", "omega_rad_s", "theta_i2", "re_Z", "growth_computed_1_s", "growth_predicted_1_s"]],
          "`tables/mode_growth.csv`: growth rate of each flexible mode, computed (eigenvalues) and predicted "
          "(first order; inaccurate for the dominant first mode, where θ_i² is not small).", aside=True)
    _figs(doc, ctx, "truncation", {
        "truncation": "Worst growth rate over α against the kept modes, continuous time and sampled "
                      "(symmetric log axis).",
        "mode_growth": "Proposition 1: growth rate of each mode of the recommended design's loop.",
    })


def _sweep_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    s: Study = ctx.study
    sim = s.simulation
    sw = ctx.table("tables/sweep.csv")
    clean = sw[sw.noise.astype(str) == "none"] if "noise" in sw else sw
    doc.h(1, SEC["sweep"])
    n = clean.alpha.nunique()
    stable = clean.cl_stable.astype(str).isin(["True", "yes"])
    decided = clean.assign(_dec=(~stable) & (clean.cl_max_real < 0))
    g = (decided.assign(_st=stable.astype(float), _dv=clean.diverged.astype(str).isin(["True", "yes"]).astype(float))
         .groupby(["reading", "controller", "reference"], sort=True)
         .agg(stable_fraction=("_st", "mean"), tolerance_decided=("_dec", "sum"),
              diverged_fraction=("_dv", "mean"), worst_max_real=("cl_max_real", "max"),
              median_mse=("mse", "median"), max_hinf_w_to_e=("hinf_w_to_e", "max"))
         .reset_index())
    g["tolerance_decided"] = g.tolerance_decided.astype(int)
    n_dec = int(decided._dec.sum()) // max(clean.reference.nunique(), 1)
    doc.p(
        f"{n} values of α over [{_n(clean.alpha.min())}, {_n(clean.alpha.max())}] for every reading, controller and "
        f"reference ({len(sw)} rows in `tables/sweep.csv`, noisy rows included). Per combination: the fraction of "
        "α with an asymptotically stable linearised loop, the fraction of diverged nonlinear runs, the worst "
        "spectral abscissa, the median tracking MSE and the largest closed-loop H∞ norm w → e. "
        f"*Stable* means every pole has Re p < −{_n(STAB_TOL)}·max(1, |p|) (a relative tolerance, the "
        "study's one stability test for every table): a loop whose largest real part is negative but "
        "inside the tolerance counts as not stable. "
        + (f"That decides {_count(n_dec, 'grid point', 'grid points')} of the linearised sweep (column “α decided "
           "by the tolerance”); strict Re p < 0 would call them stable." if n_dec else
           "No grid point of this sweep lies inside the tolerance, so strict Re p < 0 gives the same fractions.")
        + f" *Diverged* is judged within the {_n(sim.horizon_s)} s horizon (|θ| > {_n(sim.theta_max)} rad or "
        f"|θ̇| > {_n(sim.theta_dot_max)} rad/s), so the diverged fractions depend on the horizon; the stable "
        "fractions do not."
    )
    table(g, "The clean sweep per reading, controller and reference.", aside=True)
    noisy = _noisy(ctx)
    if noisy is not None and len(noisy):
        ns = _noise_summary(noisy).drop(columns=["worst_row", "n_alphas"])
        doc.p(f"Under the paper's noise ({s.sweep.noise_seeds} seeds per α; the noise on the measured angle, as "
              "the paper, or on the hub torque), the optimised designs:")
        table(ns, "Noisy rows of `tables/sweep.csv` summarised: runs, divergences and the range over α of the "
              "runs that did not diverge.", aside=True)
    _figs(doc, ctx, "sweep", {
        "sweep_stability": "Largest real part of the closed-loop poles (symmetric log axis) and closed-loop H∞ "
                           "norm against α (shaded: α < c/b, where the linearised disturbance is anti-damping).",
        "sweep_tracking": "Tracking MSE of the nonlinear closed loop against α, both references (×: diverged "
                          "within the horizon).",
        "sweep_noise": "rms tracking error of the optimised designs under noise against α.",
    }, table, aside=("sweep_tracking",))


def _divergence_sentence(r) -> str:
    """'P(divergence) <= x with 95 % confidence over N runs' for one summary row."""
    return (f"P(divergence) ≤ {_n(r.upper95_one_sided, 3)} with 95 % confidence over {int(r.n_runs)} runs "
            f"({int(r.n_diverged)} diverged; two-sided 95 % Clopper–Pearson interval "
            f"[{_n(r.ci95_low, 3)}, {_n(r.ci95_high, 3)}])")


def _montecarlo_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    if not _has(ctx, "tables/montecarlo_summary.csv"):
        return
    s: Study = ctx.study
    mc = s.montecarlo
    summ = ctx.table("tables/montecarlo_summary.csv")
    doc.h(1, SEC["montecarlo"])
    unc = ", ".join(
        f"{u.name} ~ {u.distribution}" + (f"[{_n(u.low)}, {_n(u.high)}]" if u.low is not None else "")
        + (f"(mean {_n(u.mean)}, std {_n(u.std)})" if u.mean is not None else "")
        for u in mc.uncertain)
    doc.p(
        f"{mc.n_samples} samples of the uncertainty set {unc}, each with its own noise stream "
        f"({'noise on' if mc.noise else 'no noise'}), reference `{mc.reference}`, {_n(mc.horizon_s)} s at "
        f"{_n(s.simulation.sample_rate_hz)} Hz; every controller runs on every sample (paired runs). Each run's "
        f"draws come from (seed {mc.seed}, sample index) alone, so the table is the same serially or on any Dask "
        f"cluster. Metrics over every {mc.record_every}-th sample; one row per run in `tables/montecarlo.csv`."
    )
    doc.ul([f"**{r.controller}**: {_divergence_sentence(r)}." for r in summ.itertuples()])
    runs = ctx.table("tables/montecarlo.csv") if _has(ctx, "tables/montecarlo.csv") else None
    if runs is not None and "max_tip_deflection" in runs:
        limit = 0.1 * s.plant.L
        d = _deflection(ctx)
        if d is not None and len(d):
            limit = float(d.limit_m.iloc[0] / d.L_m.iloc[0]) * s.plant.L
        big = runs[runs.max_tip_deflection > limit]
        doc.p(f"Small-deflection range |w(L)| ≤ {_n(limit)} m ({_n(limit / s.plant.L)} L): "
              + (f"{len(big)} of {len(runs)} runs leave it (largest {_n(runs.max_tip_deflection.max(), 3)} m); "
                 "their metrics describe the model beyond its range." if len(big) else
                 f"every run stays inside (largest {_n(runs.max_tip_deflection.max(), 3)} m)."))
    table(summ, "`tables/montecarlo_summary.csv`: divergence counts and Clopper–Pearson bounds (beta quantiles, "
          "scipy.stats).")
    q = ctx.table("tables/montecarlo_quantiles.csv")
    table(q, "`tables/montecarlo_quantiles.csv`: quantiles of each metric over the runs that did not diverge "
          "(e [rad], torque [N m], tip deflection [m]).", aside=True)
    w = ctx.table("tables/montecarlo_worst_runs.csv")
    run_id = ["sample", "rank", "controller"]
    drawn = [c for c in w.columns if c in ("alpha", *_MC_PLANT)]
    outcome = [c for c in w.columns if c not in (*run_id, *drawn, "noise_seed", "std_error")]
    table(w[run_id + drawn], "`tables/montecarlo_worst_runs.csv`: the worst runs of each controller (diverged "
          "first, earliest first; then largest max |e|) -- what was drawn.", aside=True)
    table(w[run_id + outcome], "`tables/montecarlo_worst_runs.csv`: the same runs -- what happened.", aside=True)
    wc = ctx.table("tables/montecarlo_worstcase.csv")
    cert_dirs = wc[wc.verdict.astype(str).str.startswith("certified")]
    doc.p("Beyond the samples: the largest real part of the linearised closed loop's poles over the uncertainty "
          "box, one direction at a time (others nominal) and jointly, searched from the worst samples. α enters "
          "affinely, so its direction is decided by a polytopic LMI with an exact re-check; the plant parameters "
          f"by a grid and a bounded search with a stated margin (not a proof). {len(cert_dirs)} of {len(wc)} "
          "controller-direction pairs are certified; every verdict is in "
          + _link("app_worstcase", "Appendix D") + ".")
    _figs(doc, ctx, "montecarlo", {
        "montecarlo_ecdf": "ECDF of the tracking error per controller; a diverged run never enters the curve, so "
                           "each curve ends at 1 − P̂(divergence).",
        "montecarlo_failures": "Where the runs diverge: α against EI and against the tip mass.",
    })


def _limit_section(doc: Document, ctx: StageContext, table: _Tables) -> None:
    if not _has(ctx, "tables/limit.csv"):
        return
    lim = ctx.table("tables/limit.csv")
    s: Study = ctx.study
    doc.h(1, SEC["limit"])
    doc.p(
        "Two sides. Below: the α-known limit, the smallest rms tracking error of any LTI controller that knows α "
        "and the reference in advance, with the designs' own torque and rate budgets (LQG at the budgets' "
        "Lagrange multipliers; `verify/study/limit.py`), times √(2/π) to bound the metric. Above: the best worst-α "
        "metric of the baseline LTI designs, which do not know α -- an upper estimate of what one such "
        "controller can do."
    )
    pick = lim[lim.alpha.isin([s.sweep.alpha_min, 0.0, s.sweep.alpha_max])]
    key = ["design", "alpha", "noise_on", "metric", "clean_metric", "limit_known_metric", "ratio_known",
           "unknown_estimate_metric", "ratio_unknown"]
    table(pick[[c for c in key if c in pick]],
          "`tables/limit.csv` at α ∈ {−1, 0, 1}: each design's metric against both limits (ratio blank where "
          "the α-known limit is 0).")
    rest = ["design", "alpha", "noise_on"]
    table(pick[rest + [c for c in pick.columns if c.startswith("limit_")]],
          "`tables/limit.csv` at α ∈ {−1, 0, 1}: the α-known limit's metric, rms error, torque and rate, without "
          "budgets and for the rigid link.", aside=True)
    table(pick[rest + [c for c in pick.columns if c not in rest and not c.startswith("limit_")]],
          "`tables/limit.csv` at α ∈ {−1, 0, 1}: the designs' metrics, the α-unknown estimate and both ratios.",
          aside=True)
    _figs(doc, ctx, "limit", {"limit": "Both limits against α and every tuned design (simulated)."})


def _inconsistencies_section(doc: Document, table: _Tables) -> None:
    doc.h(1, SEC["inconsistencies"])
    doc.p(f"{len(INCONSISTENCIES)} places where the paper contradicts itself, a textbook or dimensional analysis, "
          "or leaves out what a reader needs, each with what this study does about it (the choices are listed in "
          + _link("readings", "the readings") + ").")
    table(pd.DataFrame(INCONSISTENCIES, columns=["where", "the_paper", "issue"]),
          "Where the paper is inconsistent, and what this study does about it.", aside=True)


def _reproducibility_section(doc: Document, ctx: StageContext) -> None:
    doc.h(1, SEC["reproducibility"])
    vers = (read_stamp(ctx.out, "model") or {}).get("versions", {})
    doc.p(f"Study “{ctx.study.name}”. `make report CONFIG=<toml>` rebuilds every table and figure; a stage whose "
          "inputs, configuration and code are unchanged is skipped (`verify/pipeline/runner.py`), and two runs give "
          "byte-identical tables. Library versions of this run: "
          + ", ".join(f"{k} {v}" for k, v in sorted(vers.items())) + ".")


def _appendices(doc: Document, ctx: StageContext, table: _Tables) -> None:
    gb = ctx.table("tables/gain_bound.csv")
    doc.h(1, SEC["app_gain"])
    doc.p("`tables/gain_bound.csv`, part by part. *eq30_literal*: the paper's eq. 30 evaluated as printed. "
          "*true_set*: the set of gains K for which the linearised closed loop is asymptotically stable for "
          "every α, per multiplier (what K multiplies: e, S or ė), by a closed form (Routh–Hurwitz, rigid) and a "
          "guardian map with bisection (rigid and flexible). *closed_loop_hinf*: the closed-loop H∞ norms.")
    for part, cols in (("eq30_literal", ["step", "model", "quantity", "value", "text", "note"]),
                       ("true_set", ["step", "model", "controller", "gain", "value", "text", "note"]),
                       ("closed_loop_hinf", ["step", "model", "controller", "gain", "quantity", "value", "text",
                                             "note"])):
        sub = gb[gb.part == part]
        if len(sub):
            table(sub[[c for c in cols if c in sub]], f"Part `{part}`.")
    cert = _judged(ctx)
    doc.h(1, SEC["app_cert"])
    cert["statement"] = cert.certificate.map(_statement)
    cert["why_not"] = cert.certificate.map(_why_not)
    cert.loc[cert.holds.map(_holds), "why_not"] = ""
    cert.loc[cert.kind.astype(str).str.startswith("paper_"), "margin"] = math.nan  # not a margin (see the text)
    table(_kind_words(cert[["kind", "reading", "controller", "holds", "required", "margin", "solver_status",
                            "exact_check"]]),
          "`tables/certificates.csv`: every certificate, whether it holds, its margin and how it was checked "
          "(the margin of the paper's eq. 26 and eq. 30 rows, not a margin, is left blank).")
    table(_kind_words(cert[["kind", "reading", "controller", "model", "statement", "why_not"]]),
          "`tables/certificates.csv`: the same rows, with the model, the full statement and, where it does not "
          "hold, the full reason.")
    cl = ctx.table("tables/claims.csv")
    doc.h(1, SEC["app_claims"])
    cols = ["claim_id"] + [c for c in ("ours_paper", "ours_corrected", "ours_optimised") if c in cl]
    table(cl[cols].fillna("n/a").map(_pretty), "`tables/claims.csv`: our value behind every verdict (a=α).")
    if _has(ctx, "tables/montecarlo_worstcase.csv"):
        wc = ctx.table("tables/montecarlo_worstcase.csv")
        doc.h(1, SEC["app_worstcase"])
        table(wc[["controller", "direction", "box", "verdict", "worst_sampled_1_s", "alpha_lmi"]],
              "`tables/montecarlo_worstcase.csv`: one verdict per controller and direction (“worst sample”: the "
              "largest value among the worst Monte Carlo samples).")
    doc.h(1, SEC["app_columns"])
    used = sorted((f"`{c}`", h) for c, h in table.used.items())
    table(pd.DataFrame(used, columns=["csv_column", "report_header"]),
          "Every CSV column the report shows under another header.")
    values = [(f"`{col}`", f"`{v}`", w) for col, m in _CELL_WORDS.items() for v, w in m.items() if v != w]
    table(pd.DataFrame(values, columns=["csv_column", "csv_value", "report_value"]),
          "Every CSV value the report shows in words, by column (as a whole cell).")
    names = [(f"`{k}`", f"`{s.reading}`, `{s.name}`", registry.display(k)) for k, s in registry.REGISTRY.items()]
    table(pd.DataFrame(names, columns=["csv_label", "csv_columns", "report_name"]),
          "Every controller by the label the CSV files use (one `controller` column, or `reading` and "
          "`controller`) and the name the report gives it. A claim's id in `tables/claims.csv` (`C01`, `C02`, …) "
          "is “claim 1”, “claim 2”, … here.")


def build(ctx: StageContext) -> Document:
    """The whole report as a :class:`Document` of two pages: the main report (README.md,
    report.html) and the appendix page (appendix.md, appendix.html)."""
    s = ctx.study
    doc = Document(f"Hybrid sliding-mode / H∞ control of an uncertain flexible manipulator — study “{s.name}”",
                   words=_words, cell_words=_cell_words)
    doc.page(APPENDIX, APPENDIX_TITLE, "appendix.md", "appendix.html")
    table = _Tables(doc)
    doc.p(
        "A reproducible re-examination of Kharabian & Mirinejad (IEEE Access 2020). Every table and figure is "
        "regenerated by `make report`; every number in the text is read from those tables (`tables/*.csv`; "
        + _link("app_columns", "Appendix E") + " maps the column headers shown here to the CSV names). This "
        "page has the verdict, the findings and the key tables and figures; the long tables, the other "
        "figures and Appendices A–E are on the appendix page, linked where they belong."
    )
    with doc.on(APPENDIX):
        doc.p("The tables and figures the main report links to, section by section, then Appendices A–E. "
              "Every table is also a CSV file in `tables/`.")
        doc.toc()
    _verdict_and_findings(doc, ctx, table)
    for key, section in (("plant", _model_section), ("fuzzy", _fuzzy_section), ("readings", _controllers_section),
                         ("claims", _claims_section), ("design", _design_section),
                         ("certificates", _certificates_section), ("truncation", _truncation_section),
                         ("sweep", _sweep_section), ("limit", _limit_section),
                         ("montecarlo", _montecarlo_section)):
        table.section = key
        section(doc, ctx, table)
    table.section = "inconsistencies"
    _inconsistencies_section(doc, table)
    table.section = None
    _reproducibility_section(doc, ctx)
    with doc.on(APPENDIX):
        _appendices(doc, ctx, table)
    return doc


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    doc = build(ctx)
    return {**doc.files(ctx.out), "report.json": _summary(ctx)}


def _summary(ctx: StageContext) -> str:
    """Machine-readable digest of the run's stamps (output hashes only)."""
    st = {n: (read_stamp(ctx.out, n) or {}).get("outputs", {}) for n in UPSTREAM}
    return json.dumps(st, indent=1, sort_keys=True) + "\n"


__all__ = ["build", "run", "HEADERS", "SEC"]
