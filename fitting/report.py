"""Report on a machine-functions file: a PNG sheet and a text table. The sheet has, first, per
segment kind and collision kind the correlated impact-velocity parameter and collision rate
against gas velocity (points: groups, lines: power law), then per group the histogram of the
normal impact velocity with the fitted pdf and a Q-Q plot.

The sheet is drawn from what the JSON keeps per group (40-bin histogram, 100 quantiles), so it
needs no access to the logs.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from fitting.correlations import deflection_factor
from fitting.distributions import frozen, moment_params
from fitting.machine_functions import DEFLECTED_KINDS
from predictor.machine_functions import SUPPORTED_FORMATS
from predictor.validation import InputError, is_supported_version


def load_mf(path: str | Path) -> dict:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(str(path), "<file>", str(path), "file does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(str(path), "<syntax>", str(exc), "must be valid JSON") from None
    if not isinstance(doc, dict) or doc.get("kind") != "machine_functions":
        raise InputError(str(path), "kind", doc.get("kind") if isinstance(doc, dict) else None,
                         "must be 'machine_functions'")
    if not is_supported_version(doc.get("format_version"), SUPPORTED_FORMATS):
        raise InputError(str(path), "format_version", doc.get("format_version"),
                         "supported versions: " + ", ".join(map(str, SUPPORTED_FORMATS)))
    if not isinstance(doc.get("groups"), list):
        raise InputError(str(path), "groups", None, "missing list of groups")
    return doc


def _label(g: dict) -> str:
    th = f" {g['deflection_deg']:g}deg" if g.get("deflection_deg") else ""
    return (f"{g['case']} {g['segment_kind']}{th} {g['collision_kind']} "
            f"d=[{g['d_lo_m'] * 1e3:.3g},{g['d_hi_m'] * 1e3:.3g}] mm")


def table(doc: dict) -> str:
    head = f"{'group':58s} {'n':>7s} {'family':>9s} {'params':>30s} {'KS':>6s} {'dAIC':>7s} {'rate/s':>9s} {'wait':>11s}"
    lines = [head, "-" * len(head)]
    for g in doc["groups"]:
        iv = g["impact_velocity"]
        pars = ", ".join(f"{k}={v:.3g}" for k, v in sorted(iv["params"].items()))
        d_aic = min(iv["candidates"].values()) - iv["aic"] if iv.get("candidates") else float("nan")
        wait = g.get("waiting_time", {}).get("family", "-")
        lines.append(f"{_label(g):58s} {g['n_samples']:7d} {iv['family']:>9s} {pars:>30s} {iv['ks']:6.3f} "
                     f"{d_aic:7.1f} {g['rate_per_s'] or float('nan'):9.3g} {wait:>11s}")
    for s in doc.get("skipped_groups", []):
        lines.append(f"{_label(s):58s} {s['n_samples']:7d}   skipped: {s['reason']}")
    return "\n".join(lines)


def _panels(doc: dict, groups: list) -> list:
    """The correlation panels of the sheet: (title, parameter, law, records, value getter, by deflection)."""
    kinds = [(sk, ck) for sk in ("straight", "entry", "bend", "post_bend") for ck in ("wall", "particle")
             if isinstance(doc.get("correlations", {}).get(sk, {}).get(ck), dict)]
    panels = []
    for sk, ck in kinds:
        corr = doc["correlations"][sk][ck]
        fam = corr["impact_velocity"]["family"]
        pname = sorted(corr["impact_velocity"]["params"])[0] if fam != "lognormal" else "median_mps"
        gs = [g for g in groups if g["segment_kind"] == sk and g["collision_kind"] == ck]
        panels += [(f"{sk} {ck}", pname, corr["impact_velocity"]["params"][pname], gs,
                    lambda g, fam=fam, pname=pname: g["impact_velocity"]["candidate_params"][fam][pname], sk in DEFLECTED_KINDS),
                   (f"{sk} {ck}", "rate_per_s", corr.get("rate_per_s"), gs, lambda g: g["rate_per_s"], sk in DEFLECTED_KINDS)]
    pb = doc.get("correlations", {}).get("straight", {}).get("post_bend")
    if isinstance(pb, dict):   # format 2: post-bend wall impacts, by the deflection of the bend upstream
        recs = doc.get("post_bend", [])
        panels += [("straight after a bend", name, pb[name], recs, lambda g, name=name: g[name], True)
                   for name in ("impacts_per_passage", "decay_length_m")]
        if "impact_velocity" in pb:   # format 6: the excess impacts' velocity law, its scale parameter
            fam = pb["impact_velocity"]["family"]
            name = "median_mps" if fam == "lognormal" else "scale_mps"
            panels.append(("post-bend excess impacts", name, pb["impact_velocity"]["params"][name],
                           [r for r in recs if "excess_vn_mean_mps" in r],
                           lambda g, fam=fam, name=name: float(moment_params(fam, g["excess_vn_mean_mps"],
                                                                             g["excess_vn_var_mps2"])[name]), True))
    return panels


def _draw_correlation(ax, title: str, name: str, law: dict, gs: list, get, deflected: bool) -> None:
    """One correlation panel: the groups' values against the gas velocity per size (and deflection), and the law."""
    series = sorted({(g["d_lo_m"], g.get("deflection_deg") or 90.0) for g in gs})
    for i_s, (d_lo, th) in enumerate(series):
        pts = sorted((g["u_gas_mps"], get(g), g["d_rep_m"]) for g in gs
                     if g["d_lo_m"] == d_lo and (g.get("deflection_deg") or 90.0) == th)
        u = np.array([p_[0] for p_ in pts])
        col = f"C{i_s % 10}"
        ax.plot(u, [p_[1] for p_ in pts], "o", color=col, ms=3,
                label=f"d={d_lo * 1e3:.3g}mm" + (f" {th:g}deg" if deflected else ""))
        uu = np.linspace(u.min() * 0.9, u.max() * 1.1, 20)
        ax.plot(uu, law["coef"] * uu ** law["exp_u"] * (pts[0][2] / 1e-3) ** law["exp_d"]
                * deflection_factor(law, th), "-", color=col, lw=0.8)
    ax.set_title(f"{title}: {name}", fontsize=7)
    ax.text(0.02, 0.98, f"{law['coef']:.3g} u^{law['exp_u']:.2f} (d/mm)^{law['exp_d']:.2f} "
            f"(th/90)^({law['exp_theta']:.2f}" + (f" {law['exp_theta2']:+.2f} ln(th/90)" if "exp_theta2" in law else "")
            + f")\nR2 = {law.get('r2', float('nan')):.3f}",
            transform=ax.transAxes, fontsize=5, va="top")
    ax.set_xlabel("u_gas (m/s)", fontsize=7)
    ax.set_ylabel(name, fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=5, loc="lower right")


def _draw_group(ah, aq, g: dict) -> None:
    """One group's panels: the impact-velocity histogram with the fitted pdf, and its Q-Q plot."""
    iv = g["impact_velocity"]
    dist = frozen(iv["family"], iv["params"])
    h = iv["histogram"]
    edges = np.asarray(h["edges_mps"])
    counts = np.asarray(h["counts"], float)
    width = np.diff(edges)
    total = counts.sum() + h.get("n_above", 0)
    ah.bar(edges[:-1], counts / (total * width), width=width, align="edge", color="0.75", edgecolor="0.5")
    xs = np.linspace(max(edges[0], 1e-9), edges[-1], 200)
    ah.plot(xs, dist.pdf(xs), "C3-", lw=1.5, label=f"{iv['family']} KS={iv['ks']:.3f}")
    ah.set_title(_label(g), fontsize=7)
    ah.set_xlabel("v_n (m/s)", fontsize=7)
    ah.set_ylabel("pdf (s/m)", fontsize=7)
    ah.legend(fontsize=6)
    ah.tick_params(labelsize=6)
    q = iv["quantiles_mps"]
    theo = dist.ppf(np.asarray(q["p"]))
    emp = np.asarray(q["v"])
    aq.plot(theo, emp, "o", ms=2)
    lim = [0.0, float(max(theo.max(), emp.max()))]
    aq.plot(lim, lim, "k--", lw=0.8)
    aq.set_title(f"Q-Q n={g['n_samples']}", fontsize=7)
    aq.set_xlabel("fitted quantile (m/s)", fontsize=7)
    aq.set_ylabel("empirical quantile (m/s)", fontsize=7)
    aq.tick_params(labelsize=6)


def sheet(doc: dict, out: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = doc["groups"]
    if not groups:
        raise InputError("machine functions", "groups", 0, "no fitted group to draw")
    n = len(groups)
    ncol = 2 * min(3, n)
    panels = _panels(doc, groups)
    corr_rows = math.ceil(len(panels) / ncol)
    nrow = corr_rows + math.ceil(n / (ncol // 2))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    for k, (title, name, law, gs, get, deflected) in enumerate(panels):
        if law is not None and gs:
            ax = axes[k // ncol, k % ncol]
            ax.set_visible(True)
            _draw_correlation(ax, title, name, law, gs, get, deflected)
    for i, g in enumerate(groups):
        r, c = divmod(i, ncol // 2)
        ah, aq = axes[r + corr_rows, 2 * c], axes[r + corr_rows, 2 * c + 1]
        ah.set_visible(True)
        aq.set_visible(True)
        _draw_group(ah, aq, g)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=90 if nrow <= 20 else max(40, int(90 * 20 / nrow)))  # keep big sheets viewable
        from predictor.outputs import publish_new

        publish_new(tmp, out)                     # never replaces a file that appeared meanwhile
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    finally:
        plt.close(fig)
