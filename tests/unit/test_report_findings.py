"""The report's sentences follow the results (issue 14): no fixed templates.

Fast tests feed the sentence builders hand-made tables; the last ones build the
whole report on the reduced study (``reduced_report``), once as it is and once
with its sampled-data table edited, and read the Findings.
"""

from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pandas as pd
import pytest

from design import registry
from design.params import load_config
from design.simulate import SimResult
from verify.pipeline.runner import StageContext
from verify.pipeline.stages import report
from verify.pipeline.stages.simulate import (
    ALPHAS,
    CLAIMS,
    MISSING,
    ON_DIVERGED,
    UNCOUNTED_WORDS,
    VERDICT_RULE,
    WORST,
    Batch,
    claims_table,
)

REC_READING, REC_CTRL = registry.RECOMMENDED.split("/")


def _sampled_tables(out, growth: np.ndarray, holds: str) -> StageContext:
    (out / "tables").mkdir(parents=True, exist_ok=True)
    alpha = np.linspace(-1, 1, growth.size)
    pd.DataFrame({"controller": REC_CTRL, "reading": REC_READING, "alpha": alpha, "growth_rate_1_s": growth,
                  "continuous_abscissa_1_s": growth - 0.01}).to_csv(out / "tables" / "sampled.csv", index=False)
    pd.DataFrame([{"kind": "sampled_robust_stability", "reading": REC_READING, "controller": REC_CTRL,
                   "holds": holds, "required": "yes", "certificate": "sampled"}]).to_csv(
        out / "tables" / "certificates.csv", index=False)
    # what the gate proved (the report prints that, not the table's flag): here, what the table says
    pd.DataFrame([{"kind": "sampled_robust_stability", "reading": REC_READING, "controller": REC_CTRL,
                   "required": "yes", "holds": holds, "proved": holds, "problems": ""}]).to_csv(
        out / "tables" / "gate.csv", index=False)
    from pathlib import Path

    return StageContext(study=load_config(Path(__file__).parents[1] / "data" / "reduced.toml"), out=out)


def test_a_stable_sampled_loop_is_reported_as_stable(tmp_path):
    ctx = _sampled_tables(tmp_path, np.full(11, -0.2), "yes")
    s = report._sampled_sentence(ctx, REC_READING, REC_CTRL)
    assert "is stable at all 11 α grid points" in s and "proves it" in s and "not stable" not in s


def test_a_certificate_the_gate_did_not_prove_is_reported_as_not_holding(tmp_path):
    # the table says it holds; the gate found its proof is not about the study (issue 22)
    ctx = _sampled_tables(tmp_path, np.full(11, -0.2), "yes")
    gate = pd.read_csv(tmp_path / "tables" / "gate.csv", dtype=str, keep_default_na=False)
    gate.loc[0, ["proved", "problems"]] = ["no", "cell 3: beyond its delta"]
    gate.to_csv(tmp_path / "tables" / "gate.csv", index=False)
    s = report._sampled_sentence(ctx, REC_READING, REC_CTRL)
    assert "proves it" not in s and "does not hold" in s
    judged = report._judged(ctx)
    assert judged.holds.tolist() == ["no"]
    assert "not proved by the gate: cell 3: beyond its delta" in judged.certificate[0]


def test_an_unstable_sampled_loop_is_reported_with_where(tmp_path):
    g = np.full(11, -0.2)
    g[:3] = 1.96e-5  # alpha = -1, -0.8, -0.6
    ctx = _sampled_tables(tmp_path, g, "no")
    s = report._sampled_sentence(ctx, REC_READING, REC_CTRL)
    assert "is not stable at 3 of 11 α grid points" in s and "α ∈ [−1, −0.6]" in s
    assert "1.96 × 10⁻⁵ 1/s" in s and "does not hold" in s


def test_the_worst_rate_cell_is_placed_only_when_it_is_on_the_sine():
    def table(sine_diff, square_diff):
        return pd.DataFrame({"design": ["baseline/pid"] * 4, "reference": ["sine", "square", "sine", "square"],
                             "alpha": [-1.0, -1.0, 0.0, 0.0],
                             "rate_rel_diff": [sine_diff, square_diff, 0.01, -0.02]})
    text = report._rate_worst_cell(table(-0.22, 0.045))
    assert text.startswith(", the largest on the sine at α = −1 against 4.5 % on the square pulse there")
    assert "not modelled" in text
    assert report._rate_worst_cell(table(0.01, 0.06)) == ""  # worst on the square: nothing to place


def test_grammar_and_numbers():
    assert report._tally_text({"yes": 1, "partly": 0, "no": 1, "n/a": 0}) == "1 holds, 0 partly, 1 does not"
    assert report._tally_text({"yes": 2, "partly": 1, "no": 3, "n/a": 2}) == "2 hold, 1 partly, 3 do not, 2 n/a"
    assert report._n(-0.245, 3) == "−0.245" and report._n(8.2e-8, 2) == "8.2 × 10⁻⁸"
    assert report._count(1, "run", "runs") == "1 run"


def test_uncounted_claims_stay_out_of_the_tally():
    cl = pd.DataFrame({"claim_id": ["C01", "C08"], "holds_paper": ["yes", "observed"], "counted": ["yes", "no"]})
    assert report._claim_tally(cl, "paper") == {"yes": 1, "partly": 0, "no": 0, "n/a": 0}


# --------------------------------------------------------------------------- claims: rule = code
def _batch(reading, label, noise, diverged_at=None, err=0.1) -> Batch:
    t = np.linspace(0.0, 1.0, 11)
    theta = np.vstack([np.full_like(t, 1.0 - err * (1 + k)) for k in range(len(ALPHAS))])
    tau = np.vstack([np.linspace(0, 1, 11) for _ in ALPHAS])
    div = np.array([a == diverged_at for a in ALPHAS])
    theta[div, 5:] = np.nan
    tau[div, 5:] = np.nan
    res = SimResult(t=t, theta=theta, theta_ref=np.ones_like(t), theta_m=theta, tau=tau, tip=0 * theta,
                    diverged=div, t_diverged=np.where(div, 0.5, np.nan), x_final=np.zeros((len(ALPHAS), 2)))
    return Batch(reading, label, "sine", noise, np.array(ALPHAS), res)


def test_the_printed_divergence_policy_is_the_one_applied():
    # pure SMC diverges with noise at alpha = -1 only: C09 (WORST: infinite MSE ratio) holds there;
    # C13 (MISSING) cannot be evaluated there, so it is at most partly
    batches = {("paper", "smc", "sine", False): _batch("paper", "smc", False),
               ("paper", "smc", "sine", True): _batch("paper", "smc", True, diverged_at=-1.0, err=0.3),
               ("paper", "hybrid", "sine", False): _batch("paper", "hybrid", False),
               ("paper", "hybrid", "sine", True): _batch("paper", "hybrid", True, err=0.11)}
    ctx = {"batches": batches, "stab": {}, "study": None, "estimators": {}}
    cl = claims_table(ctx).set_index("claim_id")
    by = {c.cid: c for c in CLAIMS}
    assert by["C09"].on_diverged == WORST and ON_DIVERGED[WORST] in cl.loc["C09", "rule"]
    assert "a=-1: noisy run diverged" in cl.loc["C09", "ours_paper"]
    assert by["C13"].on_diverged == MISSING and ON_DIVERGED[MISSING] in cl.loc["C13", "rule"]
    assert "a=-1: n/a" in cl.loc["C13", "ours_paper"] and cl.loc["C13", "holds_paper"] in ("partly", "n/a")
    for c in CLAIMS:  # the printed rule is assembled from the evaluated objects, clause by clause
        parts = c.rule_parts()
        assert cl.loc[c.cid, "rule"] == "; ".join(v for v in parts.values() if v)
        assert (VERDICT_RULE in cl.loc[c.cid, "rule"]) == c.per_alpha
        assert (cl.loc[c.cid, "counted"] == "yes") == c.counted


def test_c08_has_its_own_words_and_k022_claims_are_na_elsewhere():
    cl = claims_table({"batches": {}, "stab": {}, "study": None, "estimators": {}}).set_index("claim_id")
    assert cl.loc["C08", "counted"] == "no"
    assert set(cl.loc["C08", ["holds_paper", "holds_corrected"]]) <= set(UNCOUNTED_WORDS.values()) | {"n/a"}
    for cid in ("C03", "C04", "C15"):
        assert cl.loc[cid, "holds_corrected"] == "n/a" and cl.loc[cid, "ours_corrected"].startswith("stand-in")


# --------------------------------------------------------------------------- the whole report
def _findings(md: str) -> str:
    return md.split("## Findings", 1)[1].split("\n## ", 1)[0]


def _build(out, study) -> str:
    return report.build(StageContext(study=study, out=out)).markdown()


@pytest.fixture(scope="module")
def built(reduced_report, reduced_study, tmp_path_factory):
    out = tmp_path_factory.mktemp("report_copy") / "r"
    shutil.copytree(reduced_report, out)
    return out, reduced_study, _build(out, reduced_study)


def test_the_findings_follow_the_sampled_table(built):
    out, study, md = built
    sd = pd.read_csv(out / "tables" / "sampled.csv")
    rec_r, rec_k = json.loads((out / "tables" / "design.json").read_text())["recommended"].split("/")
    mine = (sd.reading == rec_r) & (sd.controller == rec_k)
    stable = bool((sd[mine].growth_rate_1_s < 0).all())
    f = _findings(md)
    assert ("is stable at all" in f) == stable and ("is not stable at" in f) == (not stable)
    # flip it: the other sentence, never a template
    sd.loc[mine, "growth_rate_1_s"] = (-0.2 if not stable else np.where(sd[mine].alpha < -0.5, 3e-4, -0.2))
    sd.to_csv(out / "tables" / "sampled.csv", index=False)
    f2 = _findings(_build(out, study))
    assert ("is stable at all" in f2) == (not stable) and ("is not stable at" in f2) == stable


def _pages(built) -> tuple[str, str]:
    out, study, _ = built
    files = report.build(StageContext(study=study, out=out)).files(out)
    return files["README.md"], files["appendix.md"]


def test_layout_verdict_toc_appendices_and_headers(built, reduced_study):
    out = built[0]
    md, app = _pages(built)  # built now (another test of this module may have edited a table)
    title = md.splitlines()[0]
    assert "`" not in title and reduced_study.name in title
    v, toc, fnd = md.index("> **Verdict.**"), md.index("**Contents**"), md.index("## Findings")
    assert v < toc < fnd
    for key in ("app_gain", "app_cert", "app_columns"):
        # on the appendix page, cited from the main one by a link to that page
        assert f"## {report.SEC[key]}" in app and f"(appendix.md#{report.slug(report.SEC[key])})" in md
    for page in (md, app):
        assert not re.search(r"\b1 hold\b|\b1 do not\b|\b[02-9] holds\b", page)
    raw = {c for p in (out / "tables").glob("*.csv") for c in pd.read_csv(p, nrows=0).columns if "_" in c}
    heads = re.findall(r"^(\| .* \|)\n\|(?: :?---:? \|)+$", md + "\n" + app, flags=re.M)
    table_heads = {h.strip() for line in heads for h in line.strip("|").split(" | ")}
    assert table_heads and not (table_heads & raw), sorted(table_heads & raw)


def test_every_claim_rule_and_deflection_flag_is_printed(built):
    out, _, md = built
    cl = pd.read_csv(out / "tables" / "claims.csv")
    plain = md.replace("\\|", "|")
    for r in cl.itertuples():
        assert report._pretty(r.test) in plain, r.claim_id
    d = pd.read_csv(out / "tables" / "deflection.csv")
    flagged = d[d.leaves_range].groupby(["reading", "controller", "reference", "noise"]).ngroups
    section = md.split(f"## {report.SEC['claims']}", 1)[1].split("\n## ", 1)[0]
    # the tracking table with its flags is on the appendix page, under the claims section's heading
    _, app = _pages(built)
    aside = app.split(f"## Tables and figures: {report.SEC['claims']}", 1)[1].split("\n## ", 1)[0]
    assert aside.count("⚠ leaves") == flagged
    assert f"|w(L)| ≤ {report._n(float((d.limit_m / d.L_m).iloc[0]))} L" in aside
    assert "appendix.md#tables-and-figures-the-papers-claims-tested" in section
    assert not math.isnan(d.max_abs_tip_m.max())


def _outside_code(text: str) -> str:
    return re.sub(r"`[^`]*`|\]\([^)]*\)", "", text)


def test_prose_tables_and_captions_use_words_not_code_names(built):
    out, _, _ = built
    md, app = _pages(built)
    label = re.compile(r"\b(?:" + "|".join({s.reading for s in registry.REGISTRY.values()}) + r")/\w+")
    for page in (md, app):
        text = _outside_code(page)
        assert not label.findall(text), sorted(set(label.findall(text)))[:5]
        assert not re.findall(r"\bC\d\d\b", text)
        assert not re.search(r"\b(?:minimax_optimal|mse_widths|intuitive_sigma2?|not_optimised)\b", text)
    # the names in the CSV files stay, mapped in Appendix E (code spans there)
    labels = set(pd.read_csv(out / "tables" / "montecarlo.csv").controller) if (
        out / "tables" / "montecarlo.csv").exists() else set()
    appendix_e = app.split(f"## {report.SEC['app_columns']}", 1)[1]
    for lab in labels | {"paper/hybrid"}:
        assert f"| `{lab}` |" in appendix_e and f"| {registry.display(lab)} |" in appendix_e, lab


def test_display_names_are_words_unique_and_leave_a_users_label_alone():
    names = [registry.display(k) for k in registry.REGISTRY]
    assert len(set(names)) == len(names)
    assert all(n and "/" not in n and "_" not in n for n in names)
    assert registry.display("mine/pid") == "mine/pid"
    assert report._words("C03, C04 and C15 are about K. Then C08.") == "Claims 3, 4 and 15 are about K. Then claim 8."
    assert report._words("the recommended adaptive/pid") == "the recommended " + registry.display("adaptive/pid")
    # a code name as a whole cell of its own column only
    assert report._cell_words("controller", "pid") == "PID" and report._cell_words("parameter", "hinf") == "hinf"
    assert report._cell_words("noise_on", "theta") == "θ" and report._words("a pid b") == "a pid b"
    assert report._cell_words("controller", "adaptive/pid") == registry.display("adaptive/pid")  # no capital
    # capitals only where a sentence starts, with the code spans seen as text
    from verify.report.document import reword
    assert reword("Not counted: C08. See `x` paper/hybrid.", report._words) == \
        "Not counted: claim 8. See `x` " + registry.display("paper/hybrid") + "."
    assert report._words("C01–C05 hold") == "claims 1–5 hold"
    assert report._words("mine/pid and adaptive/pid_x. adaptive/pid_x") == "mine/pid and adaptive/pid_x. adaptive/pid_x"
    # identifiers stay: a dotted config key, a quoted option value
    assert report._words("ours (plant.zeta), option '-theta'; theta_dot <= 1") == \
        "ours (plant.zeta), option '-theta'; θ̇ ≤ 1"


def test_the_report_is_two_pages_and_every_aside_link_lands(built):
    out, study, _ = built
    doc = report.build(StageContext(study=study, out=out))
    assert list(doc.pages) == ["main", report.APPENDIX]
    files = doc.files(out)
    md, app = files["README.md"], files["appendix.md"]
    # the appendices and the long tables live on the appendix page, linked from the main one
    for sec in ("app_gain", "app_cert", "app_claims", "app_columns"):
        assert f"## {report.SEC[sec]}" in app and f"## {report.SEC[sec]}" not in md
    assert "## Findings" in md and "## Findings" not in app
    links = re.findall(r"\]\(appendix\.md#([^)]+)\)", md)
    assert links, "the main page links nothing on the appendix page"
    anchors = {report.slug(h) for h in re.findall(r"^## (.+)$", app, re.M)}
    assert set(links) <= anchors, sorted(set(links) - anchors)
    # every table the main page moved is on the appendix page: the appendix has more tables
    assert app.count("\n| ") > md.count("\n| ")
