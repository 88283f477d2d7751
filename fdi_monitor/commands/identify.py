"""``fdi-monitor identify dfim --out MODEL.yaml --report REPORT.json [--plots DIR]``.

Runs the multi-model identification pipeline on simulated DFIM data (docs/method.md §3, §3.6)
with a progress bar, writes the model (YAML, with the reproducing command in its header),
the JSON report (NRMSE one-step / free run, multi-model / global, per output) and optionally
the Figures 2–5 plots.
"""
from __future__ import annotations

import argparse
import shlex


def register(subparsers) -> None:
    p = subparsers.add_parser("identify", help="identify a decoupled multi-model from data",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    plants = p.add_subparsers(dest="plant", metavar="PLANT")
    d = plants.add_parser("dfim", help="DFIM V/Hz drive ([DFIM]): simulate, identify, validate")
    d.add_argument("--out", required=True, help="model file to write (YAML)")
    d.add_argument("--report", required=True, help="JSON report to write")
    d.add_argument("--plots", default=None, help="directory for the PNG figures (Figures 2-5)")
    d.add_argument("--duration", type=float, default=120.0, help="run length of each data set, s (120)")
    d.add_argument("--seed", type=int, default=0, help="identification realisation (0)")
    d.add_argument("--validation-seed", type=int, default=1, help="held-out validation realisation (1)")
    d.add_argument("--radius", type=float, default=0.15, help="Chiu radius r_a (0.15 -> N = 6)")
    d.add_argument("--target-clusters", type=int, default=None, help="tune r_a to get this many clusters")
    d.add_argument("--order-method", choices=("rdi", "aic", "fixed"), default="rdi",
                   help="order test: rdi (determinant ratio, AIC fallback), aic, fixed")
    d.add_argument("--fixed-order", type=int, nargs="+", default=None,
                   help="orders with --order-method fixed: one, or one per output")
    d.add_argument("--m-max", type=int, default=4, help="largest order tested (4)")
    d.add_argument("--kappa", type=float, default=10.0, help="RDI jump factor (10)")
    d.add_argument("--rdi-form", choices=("raw", "canonical"), default="raw",
                   help="determinant ratio as docs/method.md §3.2 (raw) or scale-free (canonical correlations)")
    d.add_argument("--order-policy", choices=("per_cluster", "common"), default="per_cluster",
                   help="keep per-cluster orders or use the largest per output everywhere")
    d.add_argument("--coupling", choices=("none", "aic"), default="aic",
                   help="cross-output terms: aic (forward selection, default) or none (decoupled, as the paper)")
    d.add_argument("--weighting", choices=("membership", "validity", "hard"), default="membership",
                   help="RLS weights (membership mu_i as docs/method.md §3.3)")
    d.add_argument("--weight-radius", type=float, default=2.0,
                   help="estimation weights are memberships for radius WEIGHT_RADIUS * r_a (2)")
    d.add_argument("--lam", type=float, default=1.0, help="RLS forgetting factor (1 = batch WLS)")
    d.add_argument("--rho-max", type=float, default=0.999, help="reject local models with rho >= this")
    d.set_defaults(func=_run_dfim, _parser=d)
    p.set_defaults(func=lambda a: (p.print_help(), 0)[1])


def _command_line(a) -> str:
    parts = ["fdi-monitor", "identify", "dfim", "--out", a.out, "--report", a.report]
    if a.plots:
        parts += ["--plots", a.plots]
    parts += ["--duration", f"{a.duration:g}", "--seed", str(a.seed), "--validation-seed", str(a.validation_seed)]
    if a.target_clusters is not None:
        parts += ["--target-clusters", str(a.target_clusters)]
    else:
        parts += ["--radius", f"{a.radius:g}"]
    parts += ["--order-method", a.order_method]
    if a.fixed_order:
        parts += ["--fixed-order", *map(str, a.fixed_order)]
    parts += ["--m-max", str(a.m_max), "--kappa", f"{a.kappa:g}", "--rdi-form", a.rdi_form,
              "--order-policy", a.order_policy,
              "--coupling", a.coupling, "--weighting", a.weighting, "--weight-radius", f"{a.weight_radius:g}",
              "--lam", f"{a.lam:g}",
              "--rho-max", f"{a.rho_max:g}"]
    return shlex.join(parts)


def _fmt(v) -> str:
    """NRMSE for printing; ``None`` marks a diverged free run."""
    return "diverged" if v is None else f"{v:.4g}"


def _run_dfim(a) -> int:
    import sys

    from tqdm import tqdm

    from dfim_fdi.identify import DfimIdentificationConfig, identify_dfim, make_plots, write_report
    from fdi_monitor.identification import IdentificationOptions

    fixed = None
    if a.fixed_order:
        fixed = a.fixed_order[0] if len(a.fixed_order) == 1 else list(a.fixed_order)
    try:
        opts = IdentificationOptions(radius=a.radius, target_clusters=a.target_clusters,
                                     order_method=a.order_method, fixed_order=fixed, m_max=a.m_max,
                                     kappa=a.kappa, rdi_form=a.rdi_form, order_policy=a.order_policy,
                                     coupling=a.coupling,
                                     weighting=a.weighting, weight_radius=a.weight_radius, lam=a.lam,
                                     rho_max=a.rho_max)
        cfg = DfimIdentificationConfig(duration=a.duration, seed=a.seed, validation_seed=a.validation_seed,
                                       options=opts)
    except ValueError as exc:
        print(f"fdi-monitor identify dfim: {exc}", file=sys.stderr)
        return 2
    command = _command_line(a)
    bar = tqdm(total=8, desc="identify dfim", unit=" step", file=sys.stderr, dynamic_ncols=True)

    def progress(msg: str) -> None:
        if msg.startswith("clustering:") and "N = " in msg:
            # stages: 2 simulations, clustering, N order tests, N local fits, global, evaluation, plots
            n = int(msg.rsplit("N = ", 1)[1].split()[0])
            bar.total = 5 + 2 * n + (1 if a.plots else 0)
            bar.refresh()
        bar.set_postfix_str(msg[:70])
        bar.update(1)

    out = identify_dfim(cfg, progress=progress)
    out.report["command"] = command
    paths = []
    if a.plots:
        progress("writing plots")
        paths = make_plots(out, a.plots)
        out.report["plots"] = [str(p) for p in paths]
    bar.close()
    header = (f"Decoupled multi-model (local models with their own states, Orjuela et al.) of the DFIM\n"
              f"V/Hz drive, identified from simulated data "
              f"(docs/method.md §3, §3.5; dfim_fdi.identify). Reproduce with:\n  {command}\n"
              f"Validation NRMSE (held-out seed {a.validation_seed}): one-step "
              + ", ".join(f"{k} {_fmt(v)}" for k, v in out.report["nrmse"]["one_step"]["multimodel"].items())
              + "; free run "
              + ", ".join(f"{k} {_fmt(v)}" for k, v in out.report["nrmse"]["free_run"]["multimodel"].items())
              + f"\nLocal structures, per model for (speed, i_rd, i_rq): order+coupled outputs "
              + "(outputs 0 speed, 1 i_rd, 2 i_rq; 1+12 = first order with lags of outputs 1 and 2):\n  "
              + "; ".join(",".join(f"{s['order']}{'+' + ''.join(map(str, s['coupled'])) if s['coupled'] else ''}"
                                   for s in row) for row in out.report["model"]["structures"])
              + f"\nOutput units: rpm, A, A; input f_r in Hz; sample time 1 ms; M = 0.2 I.")
    out.model.provenance["command"] = command
    out.model.save(a.out, header=header)
    write_report(out.report, a.report)
    n = out.report["nrmse"]
    print(f"model: {a.out} ({out.model.n_models} local models, state dims {out.model.state_dims})")
    for kind in ("one_step", "free_run"):
        for which in ("multimodel", "global"):
            print(f"  NRMSE {kind:8s} {which:10s} " + "  ".join(f"{k}={_fmt(v)}" for k, v in n[kind][which].items()))
    print(f"report: {a.report}" + (f"; plots: {a.plots}" if paths else ""))
    return 0
