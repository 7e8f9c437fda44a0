"""``results/README.md``: every study's command and figures, and one table of the numbers the thesis quotes.

Reads every ``results/*/comparison.json`` (written by thesis_ch3, thesis_ch4, thesis_prelim,
appendix_a, and by any other study that writes one in the same format: {"rows": [...]} or a
list of rows with ``quantity``, ``thesis``, ``ours``, ``unit``, ``difference``, ``reason``). A
study directory without comparison.json (e.g. contact_cases, core_cases) contributes no
numbers; its README.md or summary.md is linked.

The thesis's values below (``QUOTES``) are literals copied from the thesis (the table of
/work/shared/docs/thesis-notes.md); every "ours" comes from a comparison.json.

Command: ``python -m studies.report`` (after the studies have written ``results/``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

#: The numbers the thesis quotes, in the notes' order: (quantity, thesis value as printed, where,
#: [(study, row id), ...] answering it, what to say when no study has a value).
QUOTES = [
    ("convergence: relative change of the final SF-2a orientation", "< 1e-4 for h < 1 ms", "§3.5, Fig 3-3",
     [("thesis_ch3", "conv_h_lt_1ms"), ("thesis_ch3", "conv_succ")], ""),
    ("SF-2b verification: body touches the shackle", "t ~ 0.01 s", "§3.5",
     [("thesis_ch3", "sf2b_td_printed"), ("thesis_ch3", "sf2b_td"), ("contact_cases", "t_td_35")], ""),
    ("SF-2b verification: slides until vertical", "at 0.116 s", "§3.5",
     [("thesis_ch3", "sf2b_end_slope"), ("thesis_ch3", "sf2b_slides")], ""),
    ("SF-2b vs FEA: max error in Yc / orientation", "12.75 % / 19 %", "§3.5, Fig 3-6", [],
     "Not reproducible: the FEA (LS-DYNA) curves of Fig 3-6 are lost, and Table 3-5's positions are in a "
     "frame other than the pivot's (its J1 = (-0.05, -0.029) m is not D = 0.331 m from the pivot)."),
    ("SF-2a vs FEA: max error in Xc / orientation", "2 % / 3.1 %", "§3.5, Fig 3-7",
     [("thesis_ch3", "sf2a_zc_0.03"), ("thesis_ch3", "sf2a_zc_0.11")],
     "Not reproducible: the FEA curves of Fig 3-7 are lost. The rows give the positions §3.5 quotes for the "
     "error maxima."),
    ("F-1: body centre at touch-down", "Xc = 0.0478 m", "§4.4",
     [("thesis_ch4", "f1_xc_td"), ("calibration", "cal_f1_xc_td"), ("contact_cases", "xc_td")], ""),
    ("F-1: impact duration from (3-18)", "6.8 ms", "§4.4", [("contact_cases", "dt_imp")],
     "Not computed by the rigid model: bxopt's plastic impact is instantaneous and 6.8 ms is its input "
     "impact_duration (used to turn impulses into average forces); (3-18) leaves the duration "
     "under-determined (erratum 10). studies/contact_cases.py measures a compliant contact pulse instead."),
    ("F-1: centre velocity after impact, Vx", "-0.17 m/s", "§4.4",
     [("thesis_ch4", "f1_vx_post"), ("calibration", "cal_f1_vx_post"), ("contact_cases", "vx_post")], ""),
    ("F-1: centre velocity after impact, Vy", "-0.2 m/s", "§4.4",
     [("thesis_ch4", "f1_vy_post"), ("calibration", "cal_f1_vy_post"), ("contact_cases", "vy_post")], ""),
    ("F-1: peak tangential shackle force (at impact)", "50 N", "§4.4, Fig 4-5",
     [("thesis_ch4", "f1_ft_impact_body"), ("thesis_ch4", "f1_ft_fc1"), ("thesis_ch4", "f1_ft_impact"),
      ("calibration", "cal_f1_ft_impact"),
      ("contact_cases", "ft_peak"), ("contact_cases", "ft_body")], ""),
    ("SF-2a: max orientation", "60 deg", "§4.4, Fig 4-8", [("thesis_ch4", "sf2a_max_orient")], ""),
    ("SF-2a: max angular rate", "8.7 rad/s", "§4.4, Fig 4-8", [("thesis_ch4", "sf2a_max_rate")], ""),
    ("SF-2b: Y-velocity drops, legs at their limits", "t = 0.09-0.1 s", "§4.4, Fig 4-14",
     [("thesis_ch4", "sf2b_vy_drop")], ""),
    ("SF-2b: peak normal shackle force", "~30 N", "§4.4, Fig 4-15",
     [("thesis_ch4", "sf2b_fn_win"), ("thesis_ch4", "sf2b_fn_peak"), ("contact_cases", "fn_peak"),
      ("contact_cases", "fn_win")], ""),
    ("SF-2b: peak tangential shackle force", "~30 N", "§4.4, Fig 4-15",
     [("thesis_ch4", "sf2b_ft_win"), ("thesis_ch4", "sf2b_ft_peak"), ("contact_cases", "ft_peak2"),
      ("contact_cases", "ft_win")], ""),
    ("F-1, large bird: max normal shackle force", "~60 N", "§4.5.2, Fig 4-20",
     [("thesis_ch4", "f1_large_fn"), ("thesis_ch4", "f1_large_fn_impact")], ""),
    ("F-1, large bird: max tangential shackle force", "~30 N", "§4.5.2, Fig 4-20",
     [("thesis_ch4", "f1_large_ft"), ("thesis_ch4", "f1_large_ft_impact")], ""),
    ("SF-2a with sidewalls: first wall contact", "t = 0.024 s", "§4.6.2",
     [("thesis_prelim", "walls_t_first"), ("calibration", "cal_walls_t_first")], ""),
    ("SF-2a with sidewalls: first contact force", "30.1 N", "§4.6.2",
     [("thesis_prelim", "walls_force"), ("calibration", "cal_walls_force")], ""),
    ("finger damping: logarithmic decrement", "0.82", "App. A, (A-1)", [("appendix_a", "app_a_delta")], ""),
    ("finger damping ratio", "0.17 printed; 0.130 from its own data", "App. A, (A-1)",
     [("appendix_a", "app_a_zeta")], ""),
]
#: Study order in the README (others follow alphabetically).
ORDER = ("thesis_ch3", "thesis_ch4", "thesis_prelim", "appendix_a", "calibration", "contact_cases", "core_cases")
TITLES = {
    "thesis_ch3": "Chapter 3: verification cases and convergence (§3.5, Table 3-5)",
    "thesis_ch4": "Chapter 4: three consecutive functions and bird sizes (§4.2-4.5, Tables 4-1, 4-2)",
    "thesis_prelim": "Chapter 4: preliminary studies, head swing and sidewalls (§4.6)",
    "appendix_a": "Appendix A: finger damping ratio",
    "calibration": "Calibration: the unknowns the thesis does not give, fitted to its quoted numbers",
    "contact_cases": "Contact cases: F-1 and SF-2b with rigid and compliant contact",
    "core_cases": "Core cases: Table 4-2 without contact",
}


# --------------------------------------------------------------------------- reading


def _rows_of(doc) -> list[dict]:
    if isinstance(doc, list):
        return [r for r in doc if isinstance(r, dict)]
    if isinstance(doc, dict):
        return [r for r in doc.get("rows", []) if isinstance(r, dict)]
    return []


def _rid(r: dict) -> str:
    return str(r.get("id", r.get("key", r.get("quantity", ""))))


def load(results: Path) -> dict[str, dict]:
    """study -> {"doc": comparison.json contents or None, "rows": {id: row}, "dir": path}."""
    out = {}
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        f = d / "comparison.json"
        doc = None
        if f.is_file():
            try:
                doc = json.loads(f.read_text())
            except json.JSONDecodeError as e:
                doc = {"rows": [], "notes": [f"comparison.json unreadable: {e}"]}
        out[d.name] = {"doc": doc, "rows": {_rid(r): r for r in _rows_of(doc)} if doc is not None else {},
                       "dir": d}
    return out


# --------------------------------------------------------------------------- formatting


def num(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (list, tuple)) and len(x) == 2 and all(isinstance(v, (int, float)) for v in x):
        return f"{num(x[0], digits)}-{num(x[1], digits)}"
    if isinstance(x, dict):
        return "; ".join(f"{k}: {num(v, digits)}" for k, v in x.items())
    if isinstance(x, str):
        return x
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def ours_of(r: dict) -> str:
    """The row's "ours" (a number, or several labelled values if the study reports several)."""
    if "ours" in r:
        return num(r["ours"])
    parts = [f"{k.removeprefix('ours').strip('_ ') or 'ours'}: {num(v)}" for k, v in r.items() if k.startswith("ours")]
    return "; ".join(parts) if parts else "-"


def old_of(r: dict) -> str:
    """The old readings' value of a row (``ours_old``; studies.thesis_common.with_old), "same"
    when the new default did not change it, "-" when the study did not run the old readings."""
    if "ours_old" not in r:
        return "-"
    if r["ours_old"] == r.get("ours"):
        return "same"
    return f"{num(r['ours_old'])} {unit_of(r)}".strip() + (f" ({r['old_reading']})" if r.get("old_reading") else "")


def unit_of(r: dict) -> str:
    u = str(r.get("unit", "") or "")
    return "" if u == "-" else u


def diff_of(r: dict) -> str:
    d, rel = r.get("difference"), r.get("relative")
    o, th = r.get("ours"), r.get("thesis")
    if r.get("relation") == "<" and isinstance(o, (int, float)) and isinstance(th, (int, float)):
        return "within the bound" if r["ours"] < r["thesis"] else f"exceeds the bound by {num(d)}"
    if d is None or isinstance(d, (str, dict)):
        return num(d) if isinstance(d, (str, dict)) else "-"
    s = f"{'+' if float(d) > 0 else ''}{num(d)}"
    if rel is not None and isinstance(rel, (int, float)) and math.isfinite(rel) and d != 0:
        s += f" ({'+' if rel > 0 else ''}{rel * 100:.2g} %)"
    return s


def cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def table(head: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|",
            *("| " + " | ".join(cell(c) for c in r) + " |" for r in body)]


# --------------------------------------------------------------------------- README


def main(results: str | Path = "results") -> Path:
    """Write ``<results>/README.md`` from the studies' comparison.json files."""
    results = Path(results)
    studies = load(results)
    used: set[tuple[str, str]] = set()
    L = ["# Reproduction of D. Wang (2009): results", "",
         "Generated by `python -m studies.report` from the studies' `comparison.json` files; every \"ours\" "
         "below is computed by the study's code from its runs, every \"thesis\" value is the thesis's literal "
         "number. Regenerate: run the studies (`python -m studies`, or each study's command below), then "
         "`python -m studies.report`.", "",
         "The thesis's figures are lost (only captions survive), so its curves cannot be compared; the table "
         "holds every number the thesis's text quotes (the list in the project's thesis notes).", "",
         "## Numbers the thesis quotes", ""]
    body = []
    for qty, th, where, refs, missing in QUOTES:
        hits = [(s, i, studies[s]["rows"][i]) for s, i in refs if s in studies and i in studies[s]["rows"]]
        if not hits:
            why = missing or "No study reports this number" + (
                " (studies/contact_cases.py writes no comparison.json; see its README)"
                if any(s == "contact_cases" for s, _ in refs) else "")
            body.append([qty, th, where, "-", "-", "-", why])
            continue
        for k, (s, i, r) in enumerate(hits):
            used.add((s, i))
            reason = str(r.get("reason", ""))
            if missing and k == 0:
                reason = f"{missing} {reason}"
            body.append([qty if k == 0 else "", th if k == 0 else "", where if k == 0 else "",
                         f"{ours_of(r)} {unit_of(r)}".strip() + f"<br>([{s}](#{s}): `{i}`)",
                         old_of(r), diff_of(r), reason])
    L += table(["quantity", "thesis", "where", "ours (study: row)", "old reading (before issue 12)", "ours - thesis",
                "reason for the difference"], body)
    L += ["", "Readings (issue 12; docs/model.md, Readings): the F-1 finger pushes toward the pivot (210 deg), "
          "the hock and knee rest at (3-22)'s 80 and 120 deg, linear joints, no release dwell; the old readings' "
          "values (the printed 30 deg, rest at the start, a 1 ms dwell) stand beside them where a study ran both. "
          "Readings used throughout: SF-2a angles are the body's beta_e in the global plan frame (the "
          "pallet's turn included); peak forces are the smooth toe forces, a rigid impact's impulse averaged over "
          "the thesis's 6.8 ms being the second reading.", ""]
    names = [n for n in ORDER if n in studies] + sorted(n for n in studies if n not in ORDER)
    for name in names:
        st = studies[name]
        doc = st["doc"]
        L += [f"## {name}", "", f"**{TITLES.get(name, name)}**", ""]
        if doc is None:
            link = next((f for f in ("README.md", "summary.md") if (st["dir"] / f).is_file()), None)
            L += ["No `comparison.json`: its numbers are not collected here."
                  + (f" See [{name}/{link}]({name}/{link})." if link else ""), ""]
            continue
        d = doc if isinstance(doc, dict) else {}
        if d.get("command"):
            L += [f"Command: `{d['command']}`" + (f" (full run {d['wall_s']:.1f} s)" if d.get("wall_s") else ""),
                  ""]
        if (st["dir"] / "README.md").is_file():
            L += [f"Details: [{name}/README.md]({name}/README.md)", ""]
        notes = [n for n in d.get("notes", []) if not str(n).endswith(": ok")]
        if notes:
            L += ["Notes:", "", *(f"- {cell(n)}" for n in notes), ""]
        for fig in d.get("figures", []):
            L += [f"![{name}: {fig}]({name}/{fig})", ""]
        rest = [r for i, r in st["rows"].items() if (name, i) not in used]
        if rest:
            L += ["Further rows (not in the table above):", ""]
            L += table(["quantity", "thesis", "ours", "ours - thesis", "reason"],
                       [[r.get("quantity", _rid(r)), num(r.get("thesis")), f"{ours_of(r)} {unit_of(r)}".strip(),
                         diff_of(r), r.get("reason", "")] for r in rest])
            L.append("")
    p = results / "README.md"
    p.write_text("\n".join(L) + "\n")
    print(f"report: wrote {p}")
    return p


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="results")
    a = ap.parse_args()
    main(a.results)
