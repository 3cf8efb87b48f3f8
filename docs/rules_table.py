"""Write docs/RULES.md: every rule of the workflow, its script and the stage function it calls.

    python docs/rules_table.py          # rewrite docs/RULES.md
    python docs/rules_table.py --check  # exit 1 where docs/RULES.md is not what it would write

The table is read off the rule files and the scripts, never written by hand, so it stays true;
tests/test_workflow.py checks that it is current and that each row holds.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RULE = re.compile(r"^rule (\w+):\n(.*?)(?=^rule |\Z)", re.M | re.S)
SCRIPT = re.compile(r'script:\s*\n\s*"\.\./scripts/([\w/]+\.py)"')
CALL = re.compile(r"^from (poseidon(?:\.\w+)+) import run$", re.M)


def rules() -> list[tuple[str, str, str | None, str | None]]:
    """(rule, rule file, script, ``module.run``) of every rule, in file and rule order."""
    rows = []
    for smk in sorted((REPO / "workflow" / "rules").glob("*.smk")):
        for name, body in RULE.findall(smk.read_text()):
            m = SCRIPT.search(body)
            script = f"workflow/scripts/{m.group(1)}" if m else None
            call = None
            if script:
                found = CALL.search((REPO / script).read_text())
                call = f"{found.group(1)}.run" if found else None
            rows.append((name, f"workflow/rules/{smk.name}", script, call))
    return rows


def table() -> str:
    lines = [
        "# Rules, scripts and stage functions",
        "",
        "Written by `python docs/rules_table.py` from the rule files and the scripts; do not",
        "edit. Each rule `X` runs `workflow/scripts/X.py`, which calls `poseidon.<phase>.X.run`",
        "with the rule's named inputs, outputs and params (`poseidon.core.snake.run_rule`).",
        "",
        "| rule | rule file | script | stage function |",
        "| --- | --- | --- | --- |",
    ]
    for name, smk, script, call in rules():
        lines.append(f"| `{name}` | `{smk}` | `{script or '-'}` | `{call or '-'}` |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    out = REPO / "docs" / "RULES.md"
    if args.check:
        current = out.read_text() if out.exists() else ""
        if current != table():
            print(f"{out} is not current: run python docs/rules_table.py", file=sys.stderr)
            return 1
        return 0
    out.write_text(table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
