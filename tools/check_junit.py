#!/usr/bin/env python3
"""Reads a campaign's junit.xml with junitparser (a JUnit reader that is not ours) and checks
it against the campaign's campaign.json, case for case: one testsuite per scenario, one
testcase per case named by its controller (and what it varies), a failure for each failed case whose message
names its first failed check, an error for a case that could not run, skipped for one not
run, and the suites' counts.

Usage: check_junit.py CAMPAIGN_DIR
"""

import json
import sys
from pathlib import Path

from junitparser import Error, Failure, JUnitXml, Skipped


def main(folder: Path) -> int:
    campaign = json.loads((folder / "campaign.json").read_text())
    xml = JUnitXml.fromfile(str(folder / "junit.xml"))
    suites = {suite.name: suite for suite in xml}
    problems = []
    names = [s["name"] for s in campaign["scenarios"]]
    if sorted(suites) != sorted(names):
        problems.append(f"suites {sorted(suites)} != scenarios {sorted(names)}")
    for case in campaign["cases"]:
        suite = suites.get(case["scenario"])
        label = case.get("label", "")
        name = f"{case['controller']} [{label}]" if label else case["controller"]
        found = [t for t in (suite or []) if t.name == name]
        if len(found) != 1:
            problems.append(f"{case['id']}: {len(found)} testcases")
            continue
        results = found[0].result
        kinds = {type(r) for r in results}
        status = case["status"]
        if status == "passed" and results:
            problems.append(f"{case['id']}: passed, but JUnit says {kinds}")
        elif status == "failed":
            first = next(v for v in case["verdicts"] if not v["passed"])
            messages = [r.message or "" for r in results if isinstance(r, Failure)]
            if not messages or first["check"] not in messages[0]:
                problems.append(f"{case['id']}: failure message {messages} lacks {first['check']!r}")
        elif status == "error" and Error not in kinds:
            problems.append(f"{case['id']}: error, but JUnit says {kinds}")
        elif status == "not_run" and Skipped not in kinds:
            problems.append(f"{case['id']}: not run, but JUnit says {kinds}")
    summary = campaign["summary"]
    if xml.tests != summary["cases"] or xml.failures != summary["failed"]:
        problems.append(
            f"totals: {xml.tests} tests / {xml.failures} failures, campaign.json "
            f"{summary['cases']} / {summary['failed']}"
        )
    for p in problems:
        print("junit.xml:", p, file=sys.stderr)
    print(
        f"junit.xml read by junitparser: {len(suites)} suites, {xml.tests} tests, "
        f"{xml.failures} failures, {xml.errors} errors, {xml.skipped} skipped; "
        f"{'agrees' if not problems else 'DISAGREES'} with campaign.json"
    )
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
