"""The verdicts as a Markdown table (for the README and pull-request comments): one row per
requirement — ID, statement (source), threshold, measured, verdict — written from verdicts.json
only."""

from __future__ import annotations

from .verdicts import Verdicts, validate_verdicts


def _cell(x) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _flown_by(extra) -> str:
    cf = extra.get("controller_fmu")
    if isinstance(cf, dict):  # jetcub verify --controller-fmu
        return (f"by the controller FMU under test {cf.get('file')} (GUID {cf.get('guid')}, sha256 "
                f"{str(cf.get('sha256'))[:12]}…)")
    return "through the controller FMU" if extra.get("tasks_via_fmu") else "by the direct call"


#: the longest "measured" cell of a brief table [characters]
BRIEF_MEASURED_CHARS = 260


def _shorten(text: str, limit: int) -> str:
    """``text`` cut at the last "; " or ", " before ``limit`` characters, with an ellipsis."""
    if len(text) <= limit:
        return text
    cut = max(text.rfind("; ", 0, limit), text.rfind(", ", 0, limit))
    return text[: cut if cut > limit // 2 else limit].rstrip() + " …"


def verdicts_table(verdicts: Verdicts | dict, brief: bool = False) -> str:
    """The Markdown table of ``verdicts`` (a :class:`~reports.verdicts.Verdicts` or its dict).
    ``brief``: ID, title, the measured text cut to :data:`BRIEF_MEASURED_CHARS` and the verdict
    (for a README; the thresholds and the full text stay in verdicts.json and the report)."""
    v = validate_verdicts(verdicts)
    if brief:
        lines = ["| ID | requirement | measured | verdict |", "|---|---|---|---|"]
    else:
        lines = ["| ID | requirement (source) | threshold | measured | verdict |", "|---|---|---|---|---|"]
    for r in v.requirements:
        status = f"**{r.status}**" if r.status in ("fail", "error") else r.status
        measured = r.measured if not r.reason or r.reason in str(r.measured) else f"{r.measured} — {r.reason}"
        if brief:
            lines.append(f"| {r.id} | {_cell(r.title)} | {_cell(_shorten(str(measured), BRIEF_MEASURED_CHARS))} "
                         f"| {status} |")
            continue
        lines.append(f"| {r.id} | {_cell(r.title)} ({_cell(r.source)}) | {_cell(r.threshold)} | {_cell(measured)} "
                     f"| {status} |")
    p = v.provenance
    head = (f"`jetcub verify` {'--quick ' if p.extra.get('quick') else ''}at commit {p.git_commit[:12]}, seed "
            f"{p.seed}, {p.duration_s:.0f} s on {p.extra.get('workers', '?')} worker(s), tasks flown "
            f"{_flown_by(p.extra)}; exit code "
            f"{v.exit_code}.")
    return head + "\n\n" + "\n".join(lines) + "\n"
