"""``capri bench``: speed of every path through the simulation, side by side in one run."""

from __future__ import annotations

import argparse
import time

from capri_gym.commands.checks import writable_file

HELP = "benchmark the naive baseline, the env, one compiled episode and the batched evaluator"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``capri bench``."""
    parser.add_argument("--quick", action="store_true",
                        help="short episodes and few lanes: proves it runs (CI), not for judging speed")
    parser.add_argument("--json", default=None, metavar="FILE",
                        help="JSON output (default: results/bench.json, or results/bench-quick.json)")
    parser.add_argument("--md", default=None, metavar="FILE",
                        help="markdown report (default: results/bench.md, or results/bench-quick.md)")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the report, write it as markdown and JSON."""
    from capri_gym.bench import format_markdown, run_bench
    from capri_gym.provenance import provenance, write_json

    stem = "bench-quick" if args.quick else "bench"
    json_path = writable_file(args.json or f"results/{stem}.json", "--json", ".json")
    md_path = writable_file(args.md or f"results/{stem}.md", "--md", ".md")
    t0 = time.perf_counter()
    res = run_bench(quick=args.quick, log=lambda s: print(s, flush=True))
    prov = provenance(command="capri bench" + (" --quick" if args.quick else ""),
                      wall_s=round(time.perf_counter() - t0, 1))
    write_json(json_path, {**res, "provenance": prov})
    md = format_markdown(res, prov)
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text(md)
    print(md)
    print(f"wrote {md_path} and {json_path}")
    return 0
