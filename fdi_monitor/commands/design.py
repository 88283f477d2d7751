"""``fdi-monitor design``: LMI gain synthesis for the PI multiobserver (docs/method.md §4.2).

::

    fdi-monitor design pi --model MODEL.yaml --method h2|decay --out GAINS.yaml
                          [--w-v 10] [--alpha max|A|A1,A2,A3] [--alpha-fraction F]
                          [--per-channel auto|yes|no] [--certificate CERT.yaml]
    fdi-monitor design pi-check --model MODEL.yaml --gains GAINS.yaml [--alpha A]
                          [--out CERT.yaml] [--write-into-gains]

The gains file (format ``fdi_monitor/pi_gains``) carries the certificate: solver, status,
α reached, and the largest eigenvalue of every vertex LMI recomputed with numpy from the
returned gains.  Infeasible requests exit with status 2 and print the necessary bound
``α < (1 − max_j ρ(A_j)²)/2`` for the model.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("design", help="LMI gain synthesis (PI multiobserver)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="design_kind", metavar="KIND")
    pi = sub.add_parser("pi", help="design PI multiobserver gains (H2 by default, or LMI (17) decay rate)")
    pi.add_argument("--model", required=True, type=Path, help="decoupled multi-model YAML")
    pi.add_argument("--method", choices=("h2", "decay"), default="h2",
                    help="h2: minimise the H2 bound from [Δf; w_v v] to the fault error (default); "
                         "decay: feasibility of LMI (17) with decay rate α")
    pi.add_argument("--out", required=True, type=Path, help="gains YAML to write")
    pi.add_argument("--w-v", type=float, default=10.0, dest="w_v",
                    help="H2: σ_v/σ_Δf, sensor-noise over fault-increment std (default 10)")
    pi.add_argument("--alpha", default=None,
                    help="decay: 'max' (bisection, default), a number, or one number per channel "
                         "(comma-separated); h2: decay rate imposed as well (default 0)")
    pi.add_argument("--alpha-fraction", type=float, default=None,
                    help="decay: use this fraction of the bisected maximum α (e.g. 0.5)")
    pi.add_argument("--per-channel", choices=("auto", "yes", "no"), default="auto",
                    help="solve one problem per output channel when the model decouples (default auto)")
    pi.add_argument("--certificate", type=Path, default=None, help="also write the certificate alone here")
    pi.set_defaults(func=_run_pi)
    ck = sub.add_parser("pi-check", help="certify given PI gains (largest α with a common P)")
    ck.add_argument("--model", required=True, type=Path,
                    help="decoupled multi-model YAML the gains were designed for")
    ck.add_argument("--gains", required=True, type=Path,
                    help="PI gains YAML to certify (as written by `fdi-monitor design pi`)")
    ck.add_argument("--alpha", type=float, default=None, help="check this α (default: bisect the largest)")
    ck.add_argument("--out", type=Path, default=None, help="certificate YAML to write")
    ck.add_argument("--write-into-gains", action="store_true",
                    help="store the certificate in the gains file")
    ck.set_defaults(func=_run_check)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def _per_channel(value: str):
    return {"auto": "auto", "yes": True, "no": False}[value]


def _dump(obj, path: Path, header: str = "") -> None:
    import yaml

    text = yaml.safe_dump(obj, sort_keys=False, default_flow_style=None, width=120)
    path.write_text("".join(f"# {line}\n" for line in header.splitlines()) + text)


def _run_pi(args) -> int:
    import numpy as np

    from fdi_monitor.multimodel import DecoupledMultiModel
    from fdi_monitor.synthesis.certificate import SynthesisError
    from fdi_monitor.synthesis.pi_lmi import design_decay, design_h2

    model = DecoupledMultiModel.load(args.model)
    try:
        if args.method == "h2":
            alpha = float(args.alpha) if args.alpha not in (None, "max") else 0.0
            gains, cert = design_h2(model, w_v=args.w_v, alpha=alpha, per_channel=_per_channel(args.per_channel))
        else:
            alpha = args.alpha or "max"
            if alpha != "max":
                vals = [float(v) for v in str(alpha).split(",")]
                alpha = vals[0] if len(vals) == 1 else vals
            gains, cert = design_decay(model, alpha=alpha, alpha_fraction=args.alpha_fraction,
                                       per_channel=_per_channel(args.per_channel))
    except SynthesisError as exc:
        print(f"fdi-monitor design pi: {exc}", file=sys.stderr)
        return 2
    gains.provenance = {"model": str(args.model), "method": args.method, "w_v": args.w_v,
                        "alpha": args.alpha, "alpha_fraction": args.alpha_fraction,
                        "command": "fdi-monitor design pi " + " ".join(sys.argv[3:]) if len(sys.argv) > 3 else ""}
    header = (f"PI multiobserver gains ({args.method}) for {args.model.name}; written by fdi-monitor design pi.\n"
              f"certificate: feasible={cert.feasible}, alpha={cert.alpha:.6g}, margin={cert.margin:.3g}")
    gains.save(args.out, header=header)
    if args.certificate:
        _dump(cert.to_dict(), args.certificate)
    print(f"wrote {args.out}: feasible={cert.feasible} status={cert.status} α={cert.alpha:.6g} "
          f"max vertex eig={max(cert.vertex_max_eig):.3g}")
    print("K_I diag:", np.round(np.diag(gains.K_I), 6).tolist() if gains.K_I.shape[0] == gains.K_I.shape[1]
          else gains.K_I.tolist())
    return 0 if cert.feasible else 1


def _run_check(args) -> int:
    from fdi_monitor.multimodel import DecoupledMultiModel
    from fdi_monitor.gains import PIGains
    from fdi_monitor.synthesis.pi_lmi import check_gains

    model = DecoupledMultiModel.load(args.model)
    gains = PIGains.load(args.gains)
    cert = check_gains(model, gains, alpha=args.alpha)
    if args.out:
        _dump(cert.to_dict(), args.out)
    if args.write_into_gains:
        header = "\n".join(line[2:] if line.startswith("# ") else line[1:]
                           for line in args.gains.read_text().splitlines() if line.startswith("#"))
        gains.certificate = cert.to_dict()
        gains.save(args.gains, header=header)
    alpha = f"{cert.alpha:.6g}" if cert.alpha is not None else "none"
    print(f"{args.gains}: feasible={cert.feasible} α={alpha} "
          f"channel α={cert.extra.get('channel_alpha')} status={cert.status}")
    return 0 if cert.feasible else 1
