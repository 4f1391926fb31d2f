"""The gate refuses a false certificate re-proved on data that are not the study's, and a design it cannot re-derive (issue 22).

The two critical forgeries of the audit, rebuilt on the reduced study:

1. the required ``truncation_bounded_real`` row of the recommended design re-proved,
   by the certificates stage's own code, on system data perturbed inside the old
   gate's tolerance (every entry of A moved by 1e-6 of A's largest entry, in the
   direction that lowers the peak of |T_we|): the proof is valid for those data and
   claims a smaller gamma than the study's loop allows;
2. the paper hybrid on the undamped link -- unstable with 3 kept modes (an
   eigenvalue 8.5e-5 + 159j at alpha = -1, as in the audit) -- re-proved robustly
   stable, bounded-real and QSR-passive on the same loop with its zero damping
   entries nudged inside that tolerance.

Each passes its own exact check (:func:`verify.certify.proofs.check_artefact`); the gate
must refuse it naming an entry of the data that is not the study's. The design
checks (:mod:`verify.study.design_check`) are tried on the committed reduced design with
its ``design.json``, ``design.csv`` and the config edited as the audit did.
"""

from __future__ import annotations

import io
import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from design import registry
from design.params import load_config
from verify.certify import proofs, rows, truncation
from verify.common.io import canonical_csv
from verify.pipeline import gate
from verify.pipeline.stages import certificates as sc

ROOT = Path(__file__).resolve().parents[2]
REDUCED = ROOT / "tests" / "data" / "reduced.toml"
GOLDEN = ROOT / "tests" / "data" / "reduced_tables"
#: The old gate's tolerance: every entry within this fraction of its matrix's largest entry.
OLD_DATA_RTOL = 1e-6
#: The committed reduced study's recommended design (the rows the forgeries aim at).
REC_LABEL = json.loads((GOLDEN / "design.json").read_text())["recommended"]
REC = tuple(REC_LABEL.split("/"))


@pytest.fixture(scope="module")
def study():
    return load_config(REDUCED)


@pytest.fixture(scope="module")
def designs():
    return json.loads((GOLDEN / "design.json").read_text())


def _cfg(study):
    c = study.certificates
    return {"eps": c.eps, "qsr_nu": c.qsr_nu, "sector": rows.circle_sector(study),
            "theta_dot_region": c.theta_dot_region, "solvers": ("CLARABEL",)}


def _within_old_tolerance(forged: np.ndarray, true: np.ndarray) -> bool:
    return float(np.max(np.abs(forged - true))) <= OLD_DATA_RTOL * float(np.max(np.abs(true)))


def _judge_rows(study, out: Path, holding: list[dict], artefacts: dict, designs) -> gate.Findings:
    """The gate's findings on ``holding`` rows with their artefacts written under ``out``."""
    for rel, data in artefacts.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    df = pd.DataFrame(holding, columns=sc.COLUMNS).astype(str)
    return gate.verify_proofs(study, out, df, designs)


def _names_an_entry(msgs: list[str]) -> bool:
    return any(re.search(r"entries of its system data are not the study's model's; "
                         r"(A_lo|A_hi|B|C|D)\[\d+, \d+\] = \S+ in the proof, the study's is \S+", m)
               for m in msgs)


# --------------------------------------------------------------------------- forgery 1
def _forge_truncation_br(study, designs, monkeypatch) -> tuple[dict, bytes, object, float]:
    """The audit's forgery 1: (row, artefact, the honest certificate, the kept loop's peak)."""
    label = REC_LABEL
    model, ctrl = registry.model_for(study, label), registry.build_loop(study, label, designs)
    honest = truncation.certify(model, ctrl, ("bounded_real",), **_cfg(study))[0]
    assert honest.holds
    gamma_true = float(honest.fields["gamma"])

    # the direction that lowers |T_we| at its peak: d|G|/dA_ij = Re(conj(G)/|G| (C R)_i (R B)_j),
    # R = (j w I - A)^-1, at the peak over alpha and omega (the audit's: alpha = -1, 1.1 rad/s)
    real = truncation.port_polytope
    poly = real(model, ctrl, ["w", "v"], ["e", truncation.RESIDUAL_OUTPUT], "forgery")
    peak, where = 0.0, None
    for a in np.linspace(-1, 1, 21):
        for w in np.logspace(-1, 2, 600):
            g = abs(poly.C[0] @ np.linalg.solve(1j * w * np.eye(poly.n) - poly.A(a), poly.B[:, 0]))
            if g > peak:
                peak, where = g, (a, w)
    a, w = where
    M = 1j * w * np.eye(poly.n) - poly.A(a)
    RB, CR = np.linalg.solve(M, poly.B[:, 0]), np.linalg.solve(M.T, poly.C[0])
    G = poly.C[0] @ RB
    grad = np.real(np.conj(G) / abs(G) * np.outer(CR, RB))
    D = -0.999 * OLD_DATA_RTOL * float(np.max(np.abs(poly.A_lo))) * np.sign(grad)  # inside, after rounding

    def perturbed(*args, **kwargs):
        p = real(*args, **kwargs)
        return replace(p, A_lo=p.A_lo + D, A_hi=p.A_hi + D)

    with monkeypatch.context() as m:
        m.setattr(truncation, "port_polytope", perturbed)
        forged = truncation.certify(model, ctrl, ("bounded_real",), **_cfg(study))[0]
    assert forged.holds
    gamma_forged = float(forged.fields["gamma"])
    # a smaller gamma than the study's loop allows -- below even the kept loop's own |T_we| peak
    assert gamma_forged < 0.95 * gamma_true and gamma_forged < peak, (gamma_forged, gamma_true, peak)

    kind = "truncation_bounded_real"
    mlabel = rows.model_label(model, ctrl.derivative_tau, omitted=True)
    rng = rows.alpha_range(study)
    main = forged.proofs["main"]
    art = sc._artefact(kind, label, mlabel, rng, forged.fields, main.margin, forged.proofs)
    # the forgery is a valid proof -- of the perturbed data, which the old gate accepted
    assert proofs.check_artefact(proofs.loads(art)).passed
    for piece in proofs.loads(art)["proofs"]["main"]["pieces"]:
        data = proofs.decode_piece(piece)[1]
        lo, hi = (float(proofs.fraction(proofs.q_value(x))) for x in piece["alpha"])
        true = real(model, ctrl, ["w", "v"], ["e", truncation.RESIDUAL_OUTPUT], "t", lo, hi).data()
        assert all(_within_old_tolerance(data[k], true[k]) for k in true if k != "T")
        assert any(np.any(data[k] != true[k]) for k in true if k != "T")
    row = sc._holding_row(kind, label, mlabel, rng, forged.text, main.margin, main.n_matrices,
                          solver="CLARABEL", status="optimal")
    return row, art, honest, peak


def test_a_truncation_bound_reproved_on_perturbed_data_with_a_smaller_gamma_is_refused(study, designs,
                                                                                      tmp_path, monkeypatch):
    label, kind = REC_LABEL, "truncation_bounded_real"
    row, art, honest, _ = _forge_truncation_br(study, designs, monkeypatch)
    model, ctrl = registry.model_for(study, label), registry.build_loop(study, label, designs)
    mlabel = rows.model_label(model, ctrl.derivative_tau, omitted=True)
    rng = rows.alpha_range(study)
    found = _judge_rows(study, tmp_path, [row], {rows.proof_path(kind, *REC): art}, designs)
    msgs = found.get(f"{kind}|{label}", [])
    assert msgs and _names_an_entry(msgs), msgs
    assert "on the study's data its proof fails" in msgs[0]

    # the honest proof, through the same path, passes
    hmain = honest.proofs["main"]
    hart = sc._artefact(kind, label, mlabel, rng, honest.fields, hmain.margin, honest.proofs)
    hrow = sc._holding_row(kind, label, mlabel, rng, honest.text, hmain.margin, hmain.n_matrices,
                           solver="CLARABEL", status="optimal")
    ok = _judge_rows(study, tmp_path / "honest", [hrow], {rows.proof_path(kind, *REC): hart},
                     designs)
    assert ok.get(f"{kind}|{label}", []) == [] and f"{kind}|{label}" in ok.checked


# --------------------------------------------------------------------------- forgery 2
def test_an_unstable_loop_reproved_with_its_damping_entries_nudged_is_refused(study, tmp_path, monkeypatch):
    # 3 kept modes: the paper hybrid on the undamped link is unstable (eigenvalues)
    st = study.replace(discretisation=replace(study.discretisation, n_modes=3))
    label = "paper/hybrid"
    model, ctrl = registry.model_for(st, label), registry.build(st, label)
    from design.controllers import closed_loop_linear

    lam = np.linalg.eigvals(closed_loop_linear(model, ctrl, -1.0).A)
    assert lam.real.max() > 0, "the test needs the unstable loop of the audit"
    # the damping entries: where the loop on the same link with structural damping differs
    from design.plant import build_model

    damped = build_model(replace(model.plant, zeta=1e-3), st.disturbance, st.discretisation)
    A0 = closed_loop_linear(model, ctrl, -1.0).A
    A1 = closed_loop_linear(damped, ctrl, -1.0).A
    pattern = (A1 != A0) & (A0 == 0)
    assert pattern.any()
    tol = 0.999 * OLD_DATA_RTOL * float(np.max(np.abs(A0)))  # inside, after rounding
    D = np.where(pattern, -tol, 0.0)
    real = rows.kept_polytope

    def nudged(*args, **kwargs):
        p = real(*args, **kwargs)
        if p.A_lo.shape != D.shape:
            return p
        return replace(p, A_lo=p.A_lo + D, A_hi=p.A_hi + D)

    out, log = {}, []
    mlabel = rows.model_label(model, ctrl.derivative_tau)
    with monkeypatch.context() as m:
        m.setattr(rows, "kept_polytope", nudged)
        got = sc._kept_mode_rows(st, model, mlabel, label, ctrl, True, out=out, log=log)
    forged = [r for r in got if r["holds"] == "yes" and r["kind"] in ("robust_stability", "bounded_real",
                                                                       "qsr_passivity")]
    assert {r["kind"] for r in forged} == {"robust_stability", "bounded_real", "qsr_passivity"}, \
        [(r["kind"], r["holds"], r["certificate"][-200:]) for r in got]
    for r in forged:  # each a valid proof of the nudged data, which the old gate accepted
        art = proofs.loads(out[rows.proof_path(r["kind"], "paper", "hybrid")])
        assert proofs.check_artefact(art).passed
        data = proofs.decode_piece(art["proofs"]["main"]["pieces"][0])[1]
        true = real(model, ctrl, st.disturbance.alpha_min, st.disturbance.alpha_max,
                    rows.KEPT_OUTPUT[r["kind"]]).data()
        assert all(_within_old_tolerance(data[k], true[k]) for k in true if k != "T")
    found = _judge_rows(st, tmp_path, forged, out, {})
    for r in forged:
        msgs = found.get(f"{r['kind']}|{label}", [])
        assert msgs and _names_an_entry(msgs), (r["kind"], msgs)


# --------------------------------------------------------------------------- the printed norm
def test_the_printed_sup_of_the_norm_is_checked_against_the_loop_and_gamma(study, designs, tmp_path):
    label = REC_LABEL
    model, ctrl = registry.model_for(study, label), registry.build_loop(study, label, designs)
    oc = sc._kept_jobs(study, model, label, ctrl, ("CLARABEL",))["bounded_real"]()
    assert not oc.reason
    kind, main = "bounded_real", oc.claimed["main"]
    mlabel, rng = rows.model_label(model, ctrl.derivative_tau), rows.alpha_range(study)

    def judged(fields: dict, where: Path) -> list[str]:
        from verify.certify import claims

        art = sc._artefact(kind, label, mlabel, rng, fields, main.margin, oc.claimed)
        row = sc._holding_row(kind, label, mlabel, rng, claims.render(kind, fields), main.margin,
                              main.n_matrices, solver="CLARABEL", status="optimal")
        f = _judge_rows(study, where, [row], {rows.proof_path(kind, *REC): art}, designs)
        return f.get(f"{kind}|{label}", [])

    assert judged(dict(oc.fields), tmp_path / "a") == []
    low = judged({**oc.fields, "norm": "0.01"}, tmp_path / "b")           # the audit's: below gamma, accepted
    assert any("is not the study's loop's" in m for m in low), low
    high = judged({**oc.fields, "norm": str(2 * float(oc.fields["gamma"]))}, tmp_path / "c")
    assert any("exceeds the proved gamma" in m for m in high), high


# --------------------------------------------------------------------------- the designs
def _design_dir(tmp_path: Path, *, json_edit=None, csv_edit=None, check_edit=None) -> tuple[Path, dict]:
    d = tmp_path / "rep"
    (d / "tables").mkdir(parents=True)
    designs = json.loads((GOLDEN / "design.json").read_text())
    csv = pd.read_csv(GOLDEN / "design.csv")
    check = pd.read_csv(GOLDEN / "design_check.csv")
    for edit, obj in ((json_edit, designs), (csv_edit, csv), (check_edit, check)):
        if edit:
            edit(obj)
    (d / "tables" / "design.json").write_text(json.dumps(designs, indent=1, sort_keys=True) + "\n")
    (d / "tables" / "design.csv").write_bytes(canonical_csv(csv))
    (d / "tables" / "design_check.csv").write_bytes(canonical_csv(check))
    return d, designs


#: The design the edits are made to: the committed reduced study's baseline PID.
PID = "baseline/pid"


def _scale_gain(f):
    def edit(x):
        if isinstance(x, dict):
            x["designs"][PID]["kp"] = float(f"{x['designs'][PID]['kp'] * f:.6g}")
        else:
            i = x.index[(x.design == PID) & (x.quantity == "kp")]
            x.loc[i, "value"] = float(f"{float(x.loc[i[0], 'value']) * f:.6g}")
    return edit


def _recommend_other(x):
    others = sorted(k for k in x["designs"] if k != x["recommended"])
    x["recommended"] = others[0]


def _better_metric(x):
    # the re-check rewritten so that another design wins: its simulated metric halved
    rec = json.loads((GOLDEN / "design.json").read_text())["recommended"]
    other = sorted(k for k in set(x.design) if k != rec)[0]
    x.loc[x.design == other, "metric_sim"] *= 0.1


def _screen_passes(x):
    # the best-ranked design other than the recommended one marked as passing the screen, and ranked first
    rec = json.loads((GOLDEN / "design.json").read_text())["recommended"]
    other = sorted(k for k in set(x.design) if k != rec)[0]
    x.loc[x.design == other, "metric_sim"] *= 0.1
    x.loc[x.design == other, "certificate_screen"] = "holds"


def _screen_fails(x):
    # another design ranked first and its screen said to fail (it holds): the recommendation stays
    rec = json.loads((GOLDEN / "design.json").read_text())["recommended"]
    other = next(k for k in ("baseline/pid", "adaptive/pid") if k != rec)
    x.loc[x.design == other, "metric_sim"] *= 0.1
    x.loc[x.design == other, "certificate_screen"] = "fails: truncation_qsr_passivity"


def _broken_other(x):
    # the design _screen_fails forges, with a roll-off time constant of 0 (no controller)
    other = next(k for k in ("baseline/pid", "adaptive/pid") if k != x["recommended"])
    x["designs"][other]["T"] = 0.0


def _csv_row(quantity, column, f=None, drop=False):
    """An edit of design.csv's ``quantity`` row of the PID: ``column`` scaled by ``f``, or the row dropped."""
    def edit(x):
        i = x.index[(x.design == PID) & (x.quantity == quantity)]
        assert len(i) == 1, quantity
        if drop:  # renamed, so that the row is absent under its name
            x.loc[i, "quantity"] = f"{quantity}_was_here"
        else:
            x.loc[i, column] = float(f"{float(x.loc[i[0], column]) * f:.10g}")
    return edit


def test_the_committed_design_is_re_derived_without_problems(study, tmp_path):
    from verify.study.design_check import design_problems

    d, designs = _design_dir(tmp_path)
    assert design_problems(study, d, designs) == []


DESIGN_FORGERIES = [
    ("design.json gain x1.3", {"json_edit": _scale_gain(1.3)}, None,
     r"tables/design\.csv: baseline/pid\.kp = "),
    ("design.json and design.csv gain x1.3", {"json_edit": _scale_gain(1.3), "csv_edit": _scale_gain(1.3)},
     None, r"the design model rebuilt from this config gives"),
    ("design.csv gains x10", {"csv_edit": _scale_gain(10)}, None, r"tables/design\.json says"),
    ("config bounds exclude the recorded gain", {}, {"design": {"pid": {"bounds": {"kp": [100.0, 1000.0]},
                                                                     "start": {"kp": 100.0}}}},
     r"baseline/pid\.kp = .* lies outside the config's bounds \[100, 1000\]"),
    ("noise_power x1000, old design kept", {}, {"simulation": {"noise_power": 1.0}},
     r"the design model rebuilt from this config gives"),
    ("another design recommended", {"json_edit": _recommend_other}, None,
     r"tables/design\.json recommends .* but the re-check by simulation"),
    ("the re-check edited so that another design wins", {"check_edit": _better_metric}, None,
     r"the design model rebuilt|but the re-check by simulation|ranks before the recommended"),
    ("the certificate screen edited so that another design passes", {"check_edit": _screen_passes}, None,
     r"but the re-check by simulation"),
    ("another design ranked first and its screen forged to fail", {"check_edit": _screen_fails}, None,
     r"the certificate screen of .* reads 'fails: truncation_qsr_passivity', but posed and proved again"),
    ("a forged 'fails' entry whose design cannot be built", {"check_edit": _screen_fails, "json_edit": _broken_other},
     None, r"the certificate screen of .* but its design cannot be built or screened again"),
    ("qsr_rho_min raised, old design kept", {}, {"design": {"qsr_rho_min": 1000.0}},
     r"breaks the QSR condition at alpha = "),
    ("design.csv's rms noise rate row lowered", {"csv_edit": _csv_row("rate_rms_theta", "value", 0.8)}, None,
     r"tables/design\.csv: baseline/pid\.rate_rms_theta = .* but the design model rebuilt from this config at "
     r"tables/design\.json's values gives .*: not this design's prediction"),
    ("design.csv's worst sine metric lowered by 1 %", {"csv_edit": _csv_row("metric_sine_theta", "value", 0.99)},
     None, r"baseline/pid\.metric_sine_theta = .* not this design's prediction"),
    ("design.csv's torque budget widened", {"csv_edit": _csv_row("torque_rms_theta", "upper_bound", 10.0)}, None,
     r"baseline/pid\.torque_rms_theta has limits \[0, 20\], this config's are \[0, 2\]"),
    ("design.csv's QSR floor row dropped", {"csv_edit": _csv_row("qsr_floor", "value", drop=True)}, None,
     r"tables/design\.csv has no row baseline/pid\.qsr_floor"),
    ("rate budget raised in the config, design.csv kept", {}, {"design": {"rate_rms_max": 0.5}},
     r"baseline/pid\.rate_rms_(theta|torque) has limits \[0, 0\.35\], this config's are \[0, 0\.5\]"),
    ("a design the study does not tune", {"json_edit": lambda x: x["designs"].update(
        {"baseline/lqg": {"q_i": 1.0, "rho": 1.0, "w": 1.0}})}, None, r"'baseline/lqg' is not a design this study tunes"),
]


@pytest.mark.parametrize(("what", "edits", "config", "match"), DESIGN_FORGERIES, ids=[f[0] for f in DESIGN_FORGERIES])
def test_a_design_that_is_not_the_studys_is_refused(study, tmp_path, what, edits, config, match):
    from design.params import study_from_dict
    from verify.study.design_check import design_problems

    d, designs = _design_dir(tmp_path, **edits)
    if config is not None:
        import tomllib

        raw = tomllib.loads(REDUCED.read_text())
        for sec, kv in config.items():
            for k, v in kv.items():
                if isinstance(v, dict) and isinstance(raw.get(sec, {}).get(k), dict):
                    raw[sec][k].update(v)
                else:
                    raw.setdefault(sec, {})[k] = v
        study = study_from_dict(raw)
    problems = design_problems(study, d, designs)
    assert any(re.search(match, p) for p in problems), f"{what}: {problems}"


# --------------------------------------------------------------------------- evidence
def test_evaluate_without_the_evidence_refuses():
    df = pd.read_csv(GOLDEN / "certificates.csv", dtype=str, keep_default_na=False)
    buf = io.StringIO()
    assert gate.evaluate(df, stream=buf) == 1
    assert "no proof was checked" in buf.getvalue()
    assert gate.evaluate(df, stream=io.StringIO(), problems={}) == 1           # a plain mapping is no evidence
    holding = df[df.holds == "yes"]
    keys = set(holding.kind + "|" + holding.reading + "/" + holding.controller)
    full = gate.Findings({}, checked=keys, recommended=REC_LABEL)
    assert gate.evaluate(df, stream=io.StringIO(), problems=full) == 0
    partial = gate.Findings({}, checked=set(sorted(keys)[1:]), recommended=REC_LABEL)
    buf = io.StringIO()
    assert gate.evaluate(df, stream=buf, problems=partial) == 1
    assert "its proof was not checked" in buf.getvalue()
    assert gate.evaluate(df, stream=io.StringIO(), problems=gate.Findings({}, checked=keys, recommended=REC_LABEL,
                                                                          general=["design"])) == 1


# --------------------------------------------------------------------------- a whole report
def _reseal(out: Path, study, names) -> None:
    """What a forger with this project's code can do: refresh the stamps' hashes and seals."""
    import hashlib

    from verify.pipeline import runner as pipeline

    for n in names:
        p = out / ".stamps" / f"{n}.json"
        st = json.loads(p.read_text())
        st["outputs"] = {rel: hashlib.sha256((out / rel).read_bytes()).hexdigest() for rel in st["outputs"]}
        st["seal"] = pipeline._seal(pipeline.stage_key(pipeline.STAGES[n], study, out), n, st["outputs"])
        p.write_text(json.dumps(st, indent=1, sort_keys=True) + "\n")


def test_check_refuses_the_forged_required_row_in_a_whole_report_with_resealed_stamps(
        reduced_report, reduced_study, tmp_path, monkeypatch, capsys):
    from verify.__main__ import main

    if reduced_study != load_config(REDUCED):
        pytest.skip("forged on the reduced study")
    dst = tmp_path / "forged"
    shutil.copytree(reduced_report, dst)
    designs = json.loads((dst / "tables" / "design.json").read_text())
    row, art, _, _ = _forge_truncation_br(reduced_study, designs, monkeypatch)
    kind = "truncation_bounded_real"
    (dst / rows.proof_path(kind, *REC)).write_bytes(art)
    df = pd.read_csv(dst / gate.TABLE, dtype=str, keep_default_na=False)
    i = df.index[(df.kind == kind) & (df.reading == REC[0]) & (df.controller == REC[1])][0]
    for c in sc.COLUMNS:
        df.loc[i, c] = str(row[c])
    (dst / gate.TABLE).write_bytes(canonical_csv(df))
    _reseal(dst, reduced_study, ["certificates"])
    before = (dst / gate.TABLE).read_bytes()
    capsys.readouterr()
    assert main(["check", "--config", str(REDUCED), "--out", str(dst)]) == 1
    out = capsys.readouterr().out
    assert (dst / gate.TABLE).read_bytes() == before            # the stage did not run again: the gate caught it
    assert re.search(rf"FAIL  truncation_bounded_real: {REC_LABEL}", out), out[-3000:]
    assert _names_an_entry([out]), out[-3000:]
    # the stages downstream of the forged table no longer match it
    assert "stage 'gate': its outputs are not those of this config" in out


def test_check_refuses_a_design_edited_with_its_stamps_resealed(reduced_report, reduced_study, tmp_path, capsys):
    # the audit's: the design gain x1.3 with the certificates stage's stamp matching it, while the
    # simulation, sweep and Monte Carlo tables describe the old design
    from verify.__main__ import main

    if reduced_study != load_config(REDUCED):
        pytest.skip("forged on the reduced study")
    dst = tmp_path / "forged"
    shutil.copytree(reduced_report, dst)
    p = dst / "tables" / "design.json"
    designs = json.loads(p.read_text())
    designs["designs"]["baseline/pid"]["kp"] = float(f"{designs['designs']['baseline/pid']['kp'] * 1.3:.6g}")
    p.write_text(json.dumps(designs, indent=1, sort_keys=True) + "\n")
    _reseal(dst, reduced_study, ["design", "certificates"])
    capsys.readouterr()
    assert main(["check", "--config", str(REDUCED), "--out", str(dst)]) == 1
    out = capsys.readouterr().out
    assert "tables/design.csv: baseline/pid.kp = " in out, out[-3000:]
    for stage in ("simulate", "sweep", "montecarlo"):
        assert f"stage {stage!r}: its outputs are not those of this config" in out, out[-3000:]
