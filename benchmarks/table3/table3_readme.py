"""How Table 3's cells are worded (a ratio, a trend, the paper's value) and the README's compact Table 3 with the
paragraph under it, which ``table3_report.py --readme README.md`` writes between the README's two marker lines."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from table3_analysis import BASELINES, OURS

FAMILIES = [
    "HalfCheetahVel-v0",
    "Walker2dVel-v0",
    "AntFwdBack-v0",
    "Walker2dParams-v0",
    "AntParams-v0",
    "HumanoidDir-v0",
]
PAPER_RATIO = {
    "Walker2dVel-v0": 5000,
    "HalfCheetahVel-v0": 4000,
    "AntFwdBack-v0": 2500,
    "HumanoidDir-v0": 5000,
    "Walker2dParams-v0": 200,
    "AntParams-v0": 200,
}
README_BEGIN = "<!-- the table below is written by benchmarks/table3/table3_report.py --readme README.md -->"
README_END = "<!-- end of table3_report.py's table -->"
# what a ratio cell says where VIBMetaSAC never reaches a baseline's asymptote, by VIBMetaSAC's trend
VIB_SHORT_OF_IT = {
    "plateaued": "VIBMetaSAC does not reach it: its curve has plateaued below it",
    "rising": "VIBMetaSAC does not reach it yet: its curve is still rising",
    "fell": "VIBMetaSAC does not reach it: its curve fell in its last tenth",
}
FELL = "fell in its last tenth"
NO_RUN = "no run yet"
TREND_CELL = {"plateaued": "yes", "rising": "no", "fell": f"no: {FELL}"}  # table3.md's "plateaued" column
TREND_WORDS = {"plateaued": "plateaued", "fell": FELL}  # the README's; "rising" reads per method


def ratio_cell(r: dict[str, Any] | None) -> str:
    """A baseline's ratio cell (``r`` None: the family has no VIBMetaSAC run)."""
    if r is None:
        return "no VIBMetaSAC run"
    if not r["baseline_learned"]:
        return "none: the baseline is not above its first meta-test yet"
    if r.get("baseline_fell"):
        return "none: the baseline fell in its last tenth (its last points are no asymptote)"
    if r["ratio"] is None:
        return VIB_SHORT_OF_IT[r["vib_trend"]]
    first = " (at VIBMetaSAC's first meta-test)" if r["at_first_meta_test"] else ""
    return ratio_value(r) + first


def ratio_value(r: dict[str, Any]) -> str:
    """A defined ratio as a number, ">= " before a lower bound."""
    return (">= " if r["lower_bound"] else "") + f"{r['ratio']:,.1f}"


def paper_ratio(env_id: str, method: str) -> int | None:
    """The paper's Table 3 value (it reports ratios against MAML and ProMP only)."""
    return PAPER_RATIO.get(env_id) if method in ("MAML-TRPO", "ProMP") else None


def paper_cell(env_id: str, method: str | None = None) -> str:
    """The paper's value as a cell: per baseline (``method``) or the family's (the README's one column)."""
    paper = PAPER_RATIO.get(env_id) if method is None else paper_ratio(env_id, method)
    return "" if paper is None else f"≈{paper}"


def family_order(env_ids: set[str]) -> list[str]:
    """The paper's families in its order (each one, with runs or not), then any other family with runs."""
    return FAMILIES + sorted(env_ids - set(FAMILIES))


def families_with_runs(families: dict[str, Any]) -> list[str]:
    """The env ids of ``families`` in :func:`family_order`."""
    return [e for e in family_order(set(families)) if e in families]


def fmt(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{x:,.{digits}f}"


def readme_table(families: dict[str, Any]) -> str:
    """The README's compact Table 3, laid out as the paper's: a row per family, VIBMetaSAC's return at its last
    meta-test, then per baseline the ratio (or why there is none) beside the asymptote it reads, and the paper's
    value; the paragraph under it sorts the ratios by kind (table3.md has every column)."""
    lines = [
        "| family | VIBMetaSAC (PEARL protocol, last meta-test) | MAML-TRPO: ratio (its asymptote) | ProMP | RL2 "
        "| paper (MAML, ProMP) |",
        "|---|---|---|---|---|---:|",
    ]
    for env_id in families_with_runs(families):
        family = families[env_id]
        cells = [_vib_cell(family["methods"].get(OURS))]
        for method in BASELINES:
            rec = family["methods"].get(method)
            cells.append(NO_RUN if rec is None else f"{ratio_cell(family['ratios'].get(method))} ({_reading(rec)})")
        lines.append(f"| {env_id} | {' | '.join(cells)} | {paper_cell(env_id)} |")
    sentences = [ratio_kinds(families), algorithm2_reading(families)]
    return "\n".join(lines) + "\n\n" + " ".join(s for s in sentences if s) + "\n\n"


def _seeds(rec: dict[str, Any]) -> str:
    n = len(rec["seeds"])
    return f"{n} seed{'s' if n > 1 else ''}"


def _vib_cell(rec: dict[str, Any] | None) -> str:
    """VIBMetaSAC's return at its last meta-test, where, over how many seeds, and its trend."""
    if rec is None:
        return NO_RUN
    plateau = TREND_WORDS.get(rec["trend"], "still rising")
    return f"{rec['curve'][-1]['return']:.1f} at {rec['meta_train_env_steps'] / 1e6:.2f}M, {_seeds(rec)}, {plateau}"


def _reading(rec: dict[str, Any]) -> str:
    """A baseline's asymptote, the env steps its mean curve reaches, its seeds and its trend."""
    plateau = TREND_WORDS.get(rec["trend"], "not plateaued")
    if rec["trend"] == "rising" and last_three_fall(rec["curve"]):
        plateau = "not plateaued, but its last three meta-tests fall"
    plateau = plateau if rec["learned"] else "not above its first meta-test"
    steps = rec["meta_train_env_steps"] / 1e6
    return f"{rec['asymptotic_return']:.1f} asymptote at {steps:.2f}M, {_seeds(rec)}, {plateau}"


def last_three_fall(curve: list[dict[str, Any]]) -> bool:
    """Whether a merged curve's last three meta-tests each fall below the one before: a "still rising" reading (from
    the log-step tenths) whose latest points go down says so."""
    last = [p["return"] for p in curve[-3:]]
    return len(last) == 3 and last[0] > last[1] > last[2]


RATIO_KINDS = {
    "exact": "Exact ratios (the baseline plateaued)",
    "learned": "lower bounds (the baseline still rising) at a return VIBMetaSAC learned to reach",
    "first": "lower bounds at VIBMetaSAC's first meta-test (its starting level: they say nothing yet against the "
    "paper's values)",
    "none": "no ratio",
}


def ratio_kind(r: dict[str, Any]) -> str:
    """Which of :data:`RATIO_KINDS` a ratio record is."""
    if r["ratio"] is None:
        return "none"
    return "first" if r["at_first_meta_test"] else "learned" if r["lower_bound"] else "exact"


def ratio_kinds(families: dict[str, Any]) -> str:
    """One paragraph under the README table: the ratios grouped by :func:`ratio_kind` (kinds with none left out),
    each exact ratio and learned lower bound with the paper's value, and which of those are at or past it."""
    kinds: dict[str, list[str]] = {kind: [] for kind in RATIO_KINDS}
    against_paper: list[tuple[str, bool]] = []  # (name and values, at or past the paper's value)
    for env_id in families_with_runs(families):
        for method, r in families[env_id]["ratios"].items():
            kind = ratio_kind(r)
            value = ratio_cell(r) if kind == "none" else ratio_value(r)
            paper = paper_ratio(env_id, method)
            if kind in ("exact", "learned") and paper is not None:
                against_paper.append((f"{short(env_id)} {method} ({value} against ≈{paper})", r["ratio"] >= paper))
                value += f"; paper ≈{paper}"
            kinds[kind].append(f"{short(env_id)} {method} ({value})")
    parts = [f"{RATIO_KINDS[kind]}: {'; '.join(names)}" for kind, names in kinds.items() if names]
    if against_paper:
        past = [name for name, is_past in against_paper if is_past]
        parts.append(
            f"at or past the paper's value: {'; '.join(past)}" if past else "none at or past the paper's value yet"
        )
    return ". ".join(p[0].upper() + p[1:] for p in parts) + "."


def algorithm2_reading(families: dict[str, Any]) -> str:
    """The sentence under the README table on the ratios read from VIBMetaSAC's Algorithm 2 curve: the baselines
    whose ratio cell differs there from the PEARL-protocol one (empty where no ratio has an Algorithm 2 reading)."""
    pairs = [
        (f"{short(env_id)} {method}", r, families[env_id]["ratios_algorithm2"].get(method))
        for env_id in families_with_runs(families)
        for method, r in families[env_id]["ratios"].items()
    ]
    if all(a2 is None for _, _, a2 in pairs):
        return ""
    differ = []
    for name, r, a2 in pairs:
        cell = "no Algorithm 2 reading" if a2 is None else ratio_cell(a2)
        if a2 is None or cell != ratio_cell(r):
            differ.append(f"{name} ({cell})")
    same = "Read from VIBMetaSAC's Algorithm 2 curve (the paper's meta-test, table3.md), every ratio is the same"
    return same + (f" but: {'; '.join(differ)}." if differ else ".")


def short(env_id: str) -> str:
    return env_id.removesuffix("-v0")


def readme_parts(path: Path) -> tuple[str, str]:
    """The text of ``path`` before its table (through ``README_BEGIN``) and after it (from ``README_END``)."""
    text = path.read_text()
    begin, end = text.find(README_BEGIN), text.find(README_END)
    if text.count(README_BEGIN) != 1 or text.count(README_END) != 1 or begin > end:
        raise SystemExit(
            f"{path}: --readme replaces the table between the lines\n  {README_BEGIN}\n  {README_END}\n"
            "which must each appear once, in that order; add them where the table goes, or leave out --readme."
        )
    return text[: begin + len(README_BEGIN)] + "\n", text[end:]
