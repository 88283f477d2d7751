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
    _register_bag(plants)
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


# ------------------------------------------------------------------------------------------
# identify bag: a multi-model from recorded fault-free bags (fdi_monitor.workflow.identify)
# ------------------------------------------------------------------------------------------
_BAG_HELP = """Identify a multi-model from fault-free rosbag2 bags.

Signals are TOPIC.FIELD (e.g. /im/input.vector.x).  Inputs and outputs are aligned on the
header stamps of the first output topic (other rates: inputs zero-order hold, outputs
linear interpolation).  Validation data: --validation-bags, else the last bag, else (one
bag) its last --validation-fraction.  A YAML --config file may give every option:
  bags: [...]            validation_bags: [...]      validation_fraction: 0.3
  inputs: [/t.vector.x]  outputs: [{topic: /m, field: vector.x, name: speed, unit: rad/s}]
  out: MODEL.yaml  report: REPORT.json  plots: DIR
  options: {target_clusters: 8, coupling: aic, ...}   (IdentificationOptions)
"""


def _register_bag(plants) -> None:
    b = plants.add_parser("bag", help="identify a multi-model from fault-free rosbag2 bags",
                          description=_BAG_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("bags", nargs="*", metavar="BAG", help="fault-free bags (directories or .mcap files)")
    b.add_argument("--config", default=None, help="YAML file with the settings (command-line flags override it)")
    b.add_argument("--inputs", nargs="+", default=None, metavar="TOPIC.FIELD", help="model inputs u")
    b.add_argument("--outputs", nargs="+", default=None, metavar="TOPIC.FIELD", help="model outputs y")
    b.add_argument("--input-names", nargs="+", default=None, help="names of the inputs (default TOPIC.FIELD)")
    b.add_argument("--output-names", nargs="+", default=None, help="names of the outputs (channels)")
    b.add_argument("--input-units", nargs="+", default=None,
                   help="unit of each input on its topic, e.g. Hz (default: dimensionless)")
    b.add_argument("--output-units", nargs="+", default=None,
                   help="unit of each output on its topic, e.g. rad/s A A (default: dimensionless)")
    b.add_argument("--validation-bags", nargs="+", default=None, metavar="BAG", help="held-out bags")
    b.add_argument("--validation-fraction", type=float, default=None, help="time split of a single bag (0.3)")
    b.add_argument("--out", default=None, help="model file to write (YAML)")
    b.add_argument("--report", default=None, help="JSON report to write")
    b.add_argument("--plots", default=None, help="directory for PNG figures")
    b.add_argument("--radius", type=float, default=None, help="Chiu radius r_a (0.15)")
    b.add_argument("--target-clusters", type=int, default=None, help="tune r_a to get this many clusters")
    b.add_argument("--coupling", choices=("none", "aic"), default=None, help="cross-output terms (aic)")
    b.add_argument("--order-method", choices=("rdi", "aic", "fixed"), default=None,
                   help="how the local model orders are chosen (rdi)")
    b.add_argument("--fixed-order", type=int, nargs="+", default=None,
                   help="with --order-method fixed: the order of each output")
    b.add_argument("--m-max", type=int, default=None, help="largest order tested (4)")
    b.add_argument("--skip", type=int, default=None, help="warm-up samples excluded from the fit (1000)")
    b.add_argument("--eval-skip", type=float, default=None, help="seconds excluded at the start of validation (1)")
    b.set_defaults(func=_run_bag)


def _bag_settings(a) -> dict:
    from fdi_monitor.yamlsafe import safe_load_yaml

    cfg: dict = {}
    if a.config:
        cfg = safe_load_yaml(a.config, "--config") or {}
        if not isinstance(cfg, dict):
            raise ValueError(f"--config {a.config}: expected a mapping")
    flag = {"bags": a.bags or None, "inputs": a.inputs, "outputs": a.outputs, "input_names": a.input_names,
            "output_names": a.output_names, "input_units": a.input_units, "output_units": a.output_units,
            "validation_bags": a.validation_bags, "validation_fraction": a.validation_fraction,
            "out": a.out, "report": a.report, "plots": a.plots, "eval_skip": a.eval_skip}
    cfg.update({k: v for k, v in flag.items() if v is not None})
    opts = dict(cfg.get("options") or {"coupling": "aic", "weight_radius": 2.0})
    for k in ("radius", "target_clusters", "coupling", "order_method", "m_max", "skip"):
        if getattr(a, k) is not None:
            opts[k] = getattr(a, k)
    if a.fixed_order:
        opts["fixed_order"] = a.fixed_order[0] if len(a.fixed_order) == 1 else list(a.fixed_order)
    cfg["options"] = opts
    for key in ("bags", "inputs", "outputs", "out", "report"):
        if not cfg.get(key):
            raise ValueError(f"`{key}` is required (flag --{key.replace('_', '-')} or key in --config)")
    return cfg


def _run_bag(a) -> int:
    import sys

    from fdi_monitor.identification import IdentificationOptions
    from fdi_monitor.workflow.identify import WorkflowError, identify_from_bags, make_plots, write_report
    from fdi_monitor.workflow.records import signals_from_spec

    try:
        cfg = _bag_settings(a)
        inputs = signals_from_spec(cfg["inputs"], cfg.get("input_names") or (), cfg.get("input_units") or ())
        outputs = signals_from_spec(cfg["outputs"], cfg.get("output_names") or (), cfg.get("output_units") or ())
        opts = IdentificationOptions(**cfg["options"])
    except (ValueError, TypeError, OSError) as exc:
        print(f"fdi-monitor identify bag: {exc}", file=sys.stderr)
        return 2
    command = shlex.join(["fdi-monitor", *sys.argv[1:]]) if sys.argv and "identify" in sys.argv else ""
    try:
        out = identify_from_bags(cfg["bags"], inputs, outputs, opts, validation_bags=cfg.get("validation_bags") or (),
                                 validation_fraction=float(cfg.get("validation_fraction", 0.3)),
                                 eval_skip_s=float(cfg.get("eval_skip", 1.0)),
                                 progress=lambda m: print(f"  {m}", file=sys.stderr))
    except WorkflowError as exc:
        print(f"fdi-monitor identify bag: {exc}", file=sys.stderr)
        return 2
    out.report["command"] = command
    if cfg.get("plots"):
        out.report["plots"] = [str(p) for p in make_plots(out, cfg["plots"])]
    n = out.report["nrmse"]
    header = (f"Multi-model identified from bags {', '.join(map(str, cfg['bags']))} by fdi-monitor identify bag.\n"
              f"Command: {command}\nValidation NRMSE one-step {n['one_step']['multimodel']}, "
              f"free run {n['free_run']['multimodel']}")
    out.model.provenance["command"] = command
    out.model.save(cfg["out"], header=header)
    write_report(out.report, cfg["report"])
    print(f"model: {cfg['out']} ({out.model.n_models} local models, state dims {out.model.state_dims})")
    for kind in ("one_step", "free_run"):
        for which in ("multimodel", "global"):
            print(f"  NRMSE {kind:8s} {which:10s} " + "  ".join(f"{k}={_fmt(v)}" for k, v in n[kind][which].items()))
    print(f"report: {cfg['report']}")
    return 0
