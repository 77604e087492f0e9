"""Fuzz the readers and the pipeline: N examples, every outcome counted, each distinct failure
reduced to a minimal reproduction.

Usage:
    python tools/fuzz.py --examples 500 [--values-only] [--random] [--save DIR] [--report FILE]

Draws the examples of ``tests/fuzz_strategies.py`` (a seed folder, one to three mutations of its
cells, rows, columns, header keys and bytes, or measurement values only, and CLI flags), runs each
through ``fgslam run`` in-process (``fgslam.cli.main.main``) with a time limit, and counts the
outcomes: exit 0 with finite outputs, exit 2 with a one-line message naming a file, and the
failures by kind (traceback, hang, non-finite output, message not one line, message names no
file). Unlike ``tests/test_fuzz.py`` it does not stop at the first failure: it runs all N, groups
the failures by signature (exception and innermost fgslam frame, or the message's shape),
reduces the first example of each by dropping mutations while the signature stays, and prints a
Markdown report; ``--save DIR`` writes each reduced folder so that the printed command
reproduces it. The same N examples every time (hypothesis seed ``--seed``, default 20) unless
``--random``.
``FGSLAM_FUZZ_EXAMPLES=500 pytest tests/test_fuzz.py`` runs the same examples as a test, which
stops (and shrinks) at the first failure instead.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import shutil
import sys
import tempfile
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import fuzz_property as P  # noqa: E402
import fuzz_strategies as F  # noqa: E402
from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402


def _reduce(seeds, example: F.Example, signature: str, **kw) -> F.Example:
    """Drop mutations, measurement edits and flags while the failure's signature stays."""

    def same(ex: F.Example) -> bool:
        return P.run_in_temp(seeds[ex.seed], ex, **kw)[0].signature() == signature

    changed = True
    while changed:
        changed = False
        muts = list(example.mutations)
        for i in range(len(muts)):
            if len(muts) > 1:
                cand = replace(example, mutations=tuple(muts[:i] + muts[i + 1 :]))
                if same(cand):
                    example, changed = cand, True
                    break
            m = muts[i]
            if isinstance(m, F.MeasurementValues) and len(m.edits) > 1:
                for j in range(len(m.edits)):
                    edits = m.edits[:j] + m.edits[j + 1 :]
                    cand = replace(
                        example,
                        mutations=(*muts[:i], F.MeasurementValues(edits), *muts[i + 1 :]),
                    )
                    if same(cand):
                        example, changed = cand, True
                        break
            if changed:
                break
        if not changed and example.flags and same(replace(example, flags=())):
            example, changed = replace(example, flags=()), True
    return example


def _group(sig: str) -> str:
    """Where a failure happens: the module of a traceback, or the failure's kind."""
    if sig.startswith("traceback") or sig.startswith("hang"):
        where = sig.rsplit(" at ", 1)[-1]
        return where.split(":")[0]
    return sig.split(":")[0].split(" trajectory")[0].split(" metrics")[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--examples", type=int, default=500)
    p.add_argument("--values-only", action="store_true", help="only measurement-value mutations")
    p.add_argument(
        "--folders", default=",".join(P.SEED_NAMES), help="comma-separated seed folder names"
    )
    p.add_argument(
        "--seed", type=int, default=20, help="hypothesis seed: the same examples every time"
    )
    p.add_argument("--random", action="store_true", help="new random examples (ignore --seed)")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds per example (a hang)")
    p.add_argument("--plots", action="store_true", help="draw the report figures too (slower)")
    p.add_argument("--save", type=Path, help="write each reduced failing folder here")
    p.add_argument("--report", type=Path, help="write the Markdown report here too")
    p.add_argument("--json", type=Path, help="write the counts and signatures as JSON")
    args = p.parse_args(argv)

    names = args.folders.split(",")
    if args.save:  # the reduced folders of an earlier run would be taken for this run's
        for old in args.save.glob("[0-9][0-9]-*"):
            shutil.rmtree(old)
    tmp = Path(tempfile.mkdtemp(prefix="fgslam-fuzz-seeds-"))
    seeds = {n: P.build_seed(n, tmp / n) for n in names}
    shutil.rmtree(tmp)
    records: list[tuple[F.Example, P.Outcome, list[str]]] = []
    t0 = time.perf_counter()

    @settings(
        max_examples=args.examples,
        derandomize=False,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(F.examples(names, args.values_only))
    def one(example: F.Example) -> None:
        # A hang inside compiled code never returns to the SIGALRM handler: dump and exit.
        faulthandler.dump_traceback_later(3 * args.timeout, exit=True)
        outcome, steps = P.run_in_temp(
            seeds[example.seed], example, timeout_s=args.timeout, plots=args.plots
        )
        faulthandler.cancel_dump_traceback_later()
        records.append((example, outcome, steps))
        if len(records) % 25 == 0:
            kinds = Counter(o.kind for _, o, _ in records)
            el = time.perf_counter() - t0
            print(f"  {len(records)} examples, {el:.0f} s: {dict(kinds)}", file=sys.stderr)

    (one if args.random else seed(args.seed)(one))()
    elapsed = time.perf_counter() - t0
    kinds = Counter(o.kind for _, o, _ in records)
    failures: dict[str, list[tuple[F.Example, P.Outcome, list[str]]]] = {}
    for rec in records:
        if rec[1].failed:
            failures.setdefault(rec[1].signature(), []).append(rec)
    warned = Counter(w for _, o, _ in records for w in o.warnings)

    lines = [
        f"## Fuzz run: {len(records)} examples ({'values only' if args.values_only else 'all'} "
        f"mutations, seeds {', '.join(names)}; "
        f"{'random' if args.random else f'hypothesis seed {args.seed}'})",
        "",
        f"`python tools/fuzz.py {' '.join(sys.argv[1:] if argv is None else argv)}"
        + f"`: {elapsed:.0f} s, mean {elapsed / max(len(records), 1):.2f} s per example, "
        f"slowest {max((o.seconds for _, o, _ in records), default=0.0):.2f} s.",
        "",
        "| outcome | examples |",
        "| --- | --- |",
        *(f"| {k} | {n} |" for k, n in kinds.most_common()),
        f"| **failures** | **{sum(n for k, n in kinds.items() if k not in P.OK_KINDS)}** "
        f"({len(failures)} distinct) |",
        "",
    ]
    by_group: dict[str, list[str]] = {}
    for sig in failures:
        by_group.setdefault(_group(sig), []).append(sig)
    n = 0
    for group in sorted(by_group):
        lines += [f"### {group}", ""]
        for sig in by_group[group]:
            n += 1
            recs = failures[sig]
            kw = {"timeout_s": args.timeout, "plots": args.plots}
            example = _reduce(seeds, recs[0][0], sig, **kw)
            mutated, steps = example.mutate(seeds[example.seed])
            outcome, _ = P.run_in_temp(seeds[example.seed], example, **kw)
            folder = "DIR"
            if args.save:
                folder_path = args.save / f"{n:02d}-{example.seed}" / "data"
                shutil.rmtree(folder_path.parent, ignore_errors=True)
                for rel, raw in mutated.items():
                    (folder_path / rel).parent.mkdir(parents=True, exist_ok=True)
                    (folder_path / rel).write_bytes(raw)
                folder_path.mkdir(parents=True, exist_ok=True)
                folder = str(folder_path)
            lines += [
                f"**F{n}. {sig}** ({len(recs)} of {len(records)} examples)",
                "",
                f"- seed `{example.seed}` ({P.SEEDS[example.seed][0]} "
                f"`{' '.join('--set ' + o for o in P.SEEDS[example.seed][1])}`)",
                *(f"- mutation: {s}" for s in steps),
                f"- command: `fgslam run {folder} --out /tmp/o --quiet"
                + ("" if args.plots else " --no-plots")
                + "".join(f" {f}" for f in example.flags)
                + "`",
                f"- result: {outcome.kind}: {outcome.message[:300]}",
            ]
            if outcome.detail:
                lines += ["", "```", outcome.detail.strip()[-1500:], "```"]
            lines.append("")
    if warned:
        lines += ["### Python warnings seen (not failures)", ""]
        lines += [f"- {n}× {w}" for w, n in warned.most_common(12)]
        lines.append("")
    report = "\n".join(lines)
    print(report)
    if args.report:
        args.report.write_text(report + "\n")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "examples": len(records),
                    "outcomes": dict(kinds),
                    "failures": {s: len(r) for s, r in failures.items()},
                    "seconds": elapsed,
                },
                indent=2,
            )
            + "\n"
        )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
