#!/usr/bin/env python3
"""The figure table of docs/THESIS.md from a `rmap compare --thesis` report.md.

    python3 docs/thesis_table.py thesis/report.md

One row per figure: the claims as checked, what was measured (each predicate's values, cut to
200 characters) with the declared cause where it did not hold, and the verdict.
"""
import re
import sys

CUT = 200


def cut(s):
    return s if len(s) <= CUT else s[:CUT].rstrip() + "…"


def main(path):
    text = open(path, encoding="utf-8").read()
    sections = re.split(r"^## ", text, flags=re.M)[1:]
    print("| figure | thesis's claim (as checked) | ours | verdict |")
    print("|---|---|---|---|")
    for sec in sections:
        fig = sec.split(" — ", 1)[0].strip()
        verdict = re.search(r"^\*\*Verdict: ([^*]+)\*\*(.*)$", sec, flags=re.M)
        if not verdict:
            continue
        checks = re.findall(
            r"^- \*(.+?)\* — (holds|does not hold)\. Checked: .+? — (.+?)(?:\. Likely why: (.+?)\.)?$",
            sec,
            flags=re.M,
        )
        if not checks:
            reason = verdict.group(2).strip(" —:.")
            print(f"| {fig} | — | {reason} | {verdict.group(1)} |")
            continue
        claims = "; ".join(c[0] for c in checks)
        ours = "<br>".join(
            f"{c[1]}: {cut(c[2].rstrip('.'))}" + (f" (why: {c[3]})" if c[1] != "holds" and c[3] else "")
            for c in checks
        )
        print(f"| {fig} | {claims} | {ours} | {verdict.group(1)} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "thesis/report.md")
