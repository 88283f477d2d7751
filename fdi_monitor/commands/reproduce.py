"""``fdi-monitor reproduce {seed000,seed001} --out DIR [--quick]``: regenerate a seed paper's
tables (JSON) and figures (PNG).

``seed000`` → :func:`dfim_fdi.reproduce.main` (DFIM, docs/seed000.md);
``seed001`` → :func:`satellite_fdi.reproduce.main` (satellite, docs/seed001.md).
The target modules are imported only when run, so ``fdi-monitor --help`` stays fast.
"""
from __future__ import annotations

import importlib
import inspect
import sys

TARGETS = {"seed000": "dfim_fdi.reproduce", "seed001": "satellite_fdi.reproduce"}


def register(subparsers) -> None:
    p = subparsers.add_parser("reproduce", help="regenerate a seed paper's tables (JSON) and figures (PNG)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("target", choices=sorted(TARGETS), help="which seed paper")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if needed)")
    p.add_argument("--quick", action="store_true", help="short runs for smoke tests (numbers are not the reported ones)")
    p.add_argument("--processes", type=int, default=None, metavar="N",
                   help="worker processes for simulations (default: min(2, CPUs))")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="seed000 only: multi-model file to use instead of config/dfim_multimodel.yaml")
    p.set_defaults(func=run)


def run(args) -> int:
    module_name = TARGETS[args.target]
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        print(f"fdi-monitor reproduce {args.target}: {module_name} is not available ({exc})", file=sys.stderr)
        return 2
    entry = getattr(module, "main", None)
    if entry is None:
        print(f"fdi-monitor reproduce {args.target}: {module_name} has no main(out_dir)", file=sys.stderr)
        return 2
    if args.processes is not None and args.processes < 1:
        print(f"fdi-monitor reproduce: `--processes` = {args.processes}: expected >= 1", file=sys.stderr)
        return 2
    kwargs = {}
    params = inspect.signature(entry).parameters
    for name in ("quick", "processes", "model"):
        value = getattr(args, name)
        if name in params:
            kwargs[name] = value
        elif value not in (None, False):
            print(f"fdi-monitor reproduce {args.target}: option --{name} is not supported by {module_name}",
                  file=sys.stderr)
            return 2
    try:
        rc = entry(args.out, **kwargs)
    except FileNotFoundError as exc:
        print(f"fdi-monitor reproduce {args.target}: {exc}", file=sys.stderr)
        return 2
    # an entry point may return an exit code or its results (anything else = success)
    if isinstance(rc, dict):
        print(result_line(args.target, args.out, rc), flush=True)
    return rc if isinstance(rc, int) and not isinstance(rc, bool) else 0


def result_line(target: str, out, result: dict) -> str:
    """One closing line: where the results are, and which of the checked claims hold."""
    line = f"reproduce {target}: results in {out}"
    claims = result.get("claims")
    if isinstance(claims, dict) and claims:
        failed = [k for k, v in claims.items() if not v]
        line += f"; claims checked: {len(claims) - len(failed)} of {len(claims)} hold"
        if failed:
            line += " (not: " + ", ".join(failed) + ")"
    if isinstance(result.get("runtime_s"), (int, float)):
        line += f"; {result['runtime_s']:.0f} s"
    return line
