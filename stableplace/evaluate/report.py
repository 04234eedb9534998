"""metrics.json, the accuracy and diversity tables (paper layout) and the figures.

Averages: per category, the mean over its objects; the method's figure, the mean over
categories (the paper's "Average" column). Diversity skips objects with a single type.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stableplace.evaluate.methods import METHODS
from stableplace.html_report import HtmlReport
from stableplace.io import write_json_atomic, write_text_atomic

#: Row labels of the tables, in the paper's notation, and the sections they fall into.
LABELS = {
    "g_l2g": ("G_L2G + R + D", r"$\mathrm{G_{L2G}+R_{ours}+D_{ours}}$"),
    "g_cd": ("G_CD + R + D", r"$\mathrm{G_{CD}+R_{ours}+D_{ours}}$"),
    "g_random": ("G_random + R + D", r"$\mathrm{G_{random}+R_{ours}+D_{ours}}$"),
    "ours": ("**ours: G + R + D**", r"$\mathrm{G_{ours}+R_{ours}+D_{ours}}$"),
    "no_refine": ("G + D (no R)", r"$\mathrm{G_{ours}+D_{ours}}$"),
    "d_pn2": ("G + R + D_PN2", r"$\mathrm{G_{ours}+R_{ours}+D_{PN2}}$"),
    "d_random": ("G + R + D_random", r"$\mathrm{G_{ours}+R_{ours}+D_{random}}$"),
    "hull_cloud": ("hull of the cloud", r"hull of the cloud"),
    "hull_mesh": ("hull of the mesh (oracle)", r"hull of the mesh (oracle)"),
}
SECTIONS = (("g_l2g", "g_cd", "g_random", "ours"), ("no_refine", "ours"),
            ("d_pn2", "d_random", "ours"), ("hull_cloud", "hull_mesh", "ours"))


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def summarise(results: list[dict], methods: list[str]) -> dict:
    """The metrics.json content: per method accuracy, diversity, per category, per object."""
    categories = sorted({r["category"] for r in results})
    out = {"objects": len(results), "categories": categories, "methods": {}}
    for method in methods:
        rows = [r for r in results if method in r["methods"]]
        per_object = {r["name"]: {"category": r["category"],
                                  "accuracy": r["methods"][method]["accuracy"],
                                  "diversity": r["methods"][method]["diversity"],
                                  "selected": r["methods"][method]["selected"]}
                      for r in rows}
        per_category = {}
        for category in categories:
            members = [v for v in per_object.values() if v["category"] == category]
            per_category[category] = {
                "objects": len(members),
                "accuracy": _mean(v["accuracy"] for v in members),
                "diversity": _mean(v["diversity"] for v in members)}
        out["methods"][method] = {
            "accuracy": _mean(c["accuracy"] for c in per_category.values()),
            "diversity": _mean(c["diversity"] for c in per_category.values()),
            "selected_mean": _mean(v["selected"] for v in per_object.values()),
            "per_category": per_category, "per_object": per_object}
    return out


def _cell(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def _sections(summary: dict) -> list[list[str]]:
    """The paper's blocks of rows (each ending with ours) that have a method to compare
    with ours, each with the methods evaluated; ours alone when nothing else was."""
    methods = summary["methods"]
    blocks = [[m for m in section if m in methods] for section in SECTIONS]
    compared = [rows for rows in blocks if any(m != "ours" for m in rows)]
    return compared or [rows for rows in blocks if rows][:1]


def table_markdown(summary: dict, metric: str) -> str:
    categories = summary["categories"]
    lines = ["| method | " + " | ".join(c.replace("_", " ") for c in categories) +
             " | **Average** |", "|" + " --- |" * (len(categories) + 2)]
    for rows in _sections(summary):
        for method in rows:
            m = summary["methods"][method]
            cells = [_cell(m["per_category"][c][metric]) for c in categories]
            lines.append(f"| {LABELS[method][0]} | " + " | ".join(cells) +
                         f" | **{_cell(m[metric])}** |")
    return "\n".join(lines)


def table_latex(summary: dict, metric: str, caption: str) -> str:
    categories = summary["categories"]
    head = " & ".join(c.replace("_", " ").title() for c in categories)
    lines = [r"\begin{table*}[hb]", rf"\caption{{{caption}}}", r"\centering",
             r"\resizebox{\linewidth}{!}{", r"\begin{tabular}{l" + "c" * (len(categories) + 1) + "}",
             r"\toprule", rf"Approaches & {head} & \textbf{{Average}}\\", r"\midrule"]
    for rows in _sections(summary):
        for method in rows:
            m = summary["methods"][method]
            cells = " & ".join(_cell(m["per_category"][c][metric]) for c in categories)
            lines.append(f"{LABELS[method][1]} & {cells} & {_cell(m[metric])}" + r"\\")
        lines.append(r"\midrule")
    lines[-1] = r"\bottomrule"
    lines += [r"\end{tabular}}", r"\end{table*}"]
    return "\n".join(lines).replace("–", "--")


def plot_d_to(results: list[dict], path: Path) -> Path | None:
    """Histogram of d_to(R_T) per generator (paper Fig. of Sec. V-A), means dotted."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [m for m in ("ours", "g_cd", "g_l2g", "g_random")
             if any(m in r["d_to"] for r in results)]
    if not names:
        return None
    fig, ax = plt.subplots(figsize=(6, 3.5))
    bins = np.linspace(0, np.pi / 2, 46)
    for name in names:
        values = np.concatenate([r["d_to"][name] for r in results if name in r["d_to"]])
        line = ax.hist(np.minimum(values, bins[-1]), bins, histtype="step", density=True,
                       label=f"{name} (mean {values.mean():.3f})")[2][0]
        ax.axvline(values.mean(), ls=":", color=line.get_edgecolor())
    ax.set_xlabel("d_to(R_T) [rad]")
    ax.set_ylabel("density")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_precision_recall(results: list[dict], path: Path) -> dict | None:
    """Precision–recall of D and D_PN2 on labelled refined placements (paper Fig. of V-A)."""
    from sklearn.metrics import average_precision_score, precision_recall_curve
    rows = [r["pr"] for r in results if r.get("pr")]
    if not rows:
        return None
    labels = np.concatenate([r["stable"] for r in rows]).astype(bool)
    if labels.all() or not labels.any():
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(4.5, 4))
    areas = {}
    for name in ("d", "d_pn2"):
        scores = np.concatenate([r[name] for r in rows])
        precision, recall, _ = precision_recall_curve(labels, scores)
        areas[name] = float(average_precision_score(labels, scores))
        ax.plot(recall, precision, label=f"{'D' if name == 'd' else 'D_PN2'} "
                                         f"(AP {areas[name]:.3f})")
    ax.set_xlabel("recall of stable placements")
    ax.set_ylabel("precision")
    ax.set_title(f"{len(labels)} placements, {labels.mean():.0%} stable")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return {"placements": int(len(labels)), "stable_share": float(labels.mean()),
            "average_precision": areas}


def write_report(results: list[dict], methods: list[str], out: Path, config: dict) -> dict:
    """Write metrics.json, tables.md, tables.tex, d_to.png and pr.png into ``out``."""
    out = Path(out)
    methods = [m for m in METHODS if m in methods]
    summary = summarise(results, methods)
    summary["config"] = config
    summary["precision_recall"] = plot_precision_recall(results, out / "pr.png")
    plot_d_to(results, out / "d_to.png")
    summary["d_to_mean"] = {m: float(np.mean(np.concatenate(
        [r["d_to"][m] for r in results if m in r["d_to"]])))
        for m in ("ours", "g_cd", "g_l2g", "g_random") if any(m in r["d_to"] for r in results)}
    write_json_atomic(out / "metrics.json", summary)
    write_text_atomic(out / "tables.md",
                      "## Accuracy of the selected placements\n\n"
                      + table_markdown(summary, "accuracy")
                      + "\n\n## Diversity of the selected placements\n\n"
                      + table_markdown(summary, "diversity") + "\n")
    write_text_atomic(out / "tables.tex",
                      table_latex(summary, "accuracy", "The Accuracy of Predicted Placements")
                      + "\n\n"
                      + table_latex(summary, "diversity",
                                    "The Diversity of Predicted Placements") + "\n")
    evaluation_report(out, summary)
    return summary


def evaluation_report(out: Path, summary: dict) -> Path:
    """``out/report.html`` of an evaluation: averages, per-category tables, figures."""
    report = HtmlReport("stableplace evaluation")
    overview = report.section("Averages", "averages")
    overview.paragraph(f"{summary['objects']} objects; "
                       f"{summary['config'].get('select')} placements selected per object "
                       "and method; averages over categories.")
    overview.table(["method", "accuracy", "diversity", "selected per object"],
                   [[LABELS[m][0].replace("*", ""),
                     _percent(v["accuracy"]), _percent(v["diversity"]),
                     f"{v['selected_mean']:.1f}" if v["selected_mean"] is not None else "–"]
                    for m, v in summary["methods"].items()])
    for metric in ("accuracy", "diversity"):
        section = report.section(f"{metric.title()} per category", metric)
        categories = summary["categories"]
        section.table(["method"] + categories + ["average"],
                      [[LABELS[m][0].replace("*", "")] +
                       [_fraction(v["per_category"][c][metric]) for c in categories] +
                       [_fraction(v[metric])] for m, v in summary["methods"].items()])
    figures = report.section("Figures", "figures")
    for name, caption in (("d_to.png", "d_to(R_T): distance from each ground-truth "
                                       "orientation to the nearest generated one"),
                          ("pr.png", "precision–recall of D and D_PN2 on refined placements")):
        if (Path(out) / name).is_file():
            figures.figure(Path(out) / name, caption)
    return report.write(Path(out) / "report.html")


def _percent(value) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


def _fraction(value) -> str:
    return "–" if value is None else f"{value:.3f}"
