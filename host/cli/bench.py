"""`myoarm bench NAME`: dispatch to a benchmark module of the `bench` package.

A benchmark module provides:
    DESCRIPTION: str                                   one line for --help
    add_arguments(parser: argparse.ArgumentParser)     its options (light imports only)
    run(args, console) -> dict                         prints a human summary on `console`,
                                                       returns the JSON-able result
The result is printed as ONE JSON object on the last line of stdout (keys: docs/formats.md).
To add a benchmark, add its module to BENCHES.
"""

from __future__ import annotations

import argparse
import json
import sys
from types import ModuleType

from myoarm.bench import bus, estimator, identify, latency, render, sim
from myoarm.host.cli.common import HelpFormatter

# NAME → the module implementing it (each imports its heavy parts inside run())
BENCHES: dict[str, ModuleType] = {
    "estimator": estimator, "sim": sim, "bus": bus, "render": render, "latency": latency,
    "identify": identify,
}


def load_bench(name: str) -> ModuleType:
    return BENCHES[name]


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "bench",
        help="run a benchmark: " + ", ".join(BENCHES),
        description=(
            "Run a benchmark; a human summary comes first, the last line of stdout is one "
            "JSON object with the measured figures. Known benchmarks: " + ", ".join(BENCHES)
        ),
    )
    names = parser.add_subparsers(dest="bench_name", metavar="NAME", required=True)
    for name in BENCHES:
        module = load_bench(name)
        child = names.add_parser(
            name,
            help=module.DESCRIPTION,
            description=module.DESCRIPTION,
            formatter_class=HelpFormatter,
            epilog=getattr(module, "EPILOG", None),
        )
        module.add_arguments(child)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    module = load_bench(args.bench_name)
    console = Console(file=sys.stdout, soft_wrap=False)
    result = module.run(args, console)
    sys.stdout.flush()
    print(json.dumps(result, allow_nan=False, separators=(", ", ": ")), flush=True)
    return 0
