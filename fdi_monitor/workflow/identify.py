"""Multi-model identification from fault-free bags (paper [DFIM] sections 3 and 6).

:func:`identify_from_bags` reads the mapped signals of every bag (:mod:`.records`), splits
identification from validation data -- **by bag** (the validation bags are never used to
fit) or, with a single bag, **by time** (the last ``validation_fraction`` of it) --, checks
that the identification data are long enough and excite the plant, runs the generic
pipeline :func:`fdi_monitor.identification.identify_multimodel` (subtractive clustering,
order test, membership-weighted least squares, validities, output coupling), fits a single
global model of the same structure, and reports one-step-ahead and free-run NRMSE of both on
the validation data.

Several identification records are concatenated; the one sample where two records meet
gives one wrong regressor per junction, negligible against thousands of samples.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from fdi_monitor.identification import (IdentificationOptions, OutputStructure, identify_global,
                                        identify_multimodel, nrmse_report)
from fdi_monitor.multimodel import DecoupledMultiModel

from .records import Record, RecordError, Signal, read_record

__all__ = ["WorkflowError", "IdentifyOutput", "identify_from_bags", "identify_records", "check_excitation",
           "split_records", "make_plots", "write_report"]


class WorkflowError(ValueError):
    """The data cannot support the requested step (the message says what is missing)."""


@dataclass
class IdentifyOutput:
    model: DecoupledMultiModel
    global_model: DecoupledMultiModel
    report: dict
    identification: list[Record]
    validation: list[Record]
    evaluations: list[dict] = field(default_factory=list)
    global_evaluations: list[dict] = field(default_factory=list)


def split_records(records: Sequence[Record], validation: Sequence[Record] | None, fraction: float
                  ) -> tuple[list[Record], list[Record], dict]:
    """Identification and validation records: explicit validation records, else the last
    ``fraction`` of each record when there is one record, else the last record."""
    records = list(records)
    if validation:
        return records, list(validation), {"by": "bag", "validation": [r.bag for r in validation]}
    if not 0 < fraction < 1:
        raise WorkflowError(f"`validation_fraction` = {fraction}: must be in (0, 1)")
    if len(records) == 1:
        r = records[0]
        cut = int(round(len(r) * (1 - fraction)))
        return [r.slice(0, cut)], [r.slice(cut, len(r))], {"by": "time", "fraction": fraction,
                                                            "cut_s": float(cut * r.sample_time)}
    return records[:-1], records[-1:], {"by": "bag", "validation": [records[-1].bag]}


def check_excitation(u: np.ndarray, y: np.ndarray, input_names: Sequence[str], output_names: Sequence[str],
                     order: int, condition_max: float = 1e8) -> dict:
    """Raise :class:`WorkflowError` when an input or output is constant, or an input is not
    persistently exciting of order ``order + 1`` (the Hankel matrix of its centred lags is
    numerically rank deficient: ``cond > condition_max``).  Returns the figures checked."""
    info = {"inputs": {}, "outputs": {}}
    for j, name in enumerate(output_names):
        s = float(np.std(y[:, j]))
        info["outputs"][name] = {"std": s}
        if not s > 1e-12 * (1 + abs(float(np.mean(y[:, j])))):
            raise WorkflowError(f"output {name}: constant over the identification data (std {s:.3g}); "
                                "record it while the plant moves")
    for q, name in enumerate(input_names):
        x = u[:, q] - np.mean(u[:, q])
        s = float(np.std(x))
        if not s > 1e-12 * (1 + abs(float(np.mean(u[:, q])))):
            raise WorkflowError(f"too little excitation: input {name} is constant over the identification "
                                f"data (std {s:.3g}); vary it (steps of different sizes and durations)")
        n = order + 1
        H = np.column_stack([x[n - 1 - i: len(x) - i] for i in range(n)]) / s
        sv = np.linalg.svd(H, compute_uv=False)
        cond = float(sv[0] / max(sv[-1], 1e-300))
        levels = int(np.unique(np.round(u[:, q], 9)).size)
        info["inputs"][name] = {"std": s, "lag_condition_number": cond, "distinct_levels": levels}
        if cond > condition_max:
            raise WorkflowError(f"too little excitation: input {name} is not persistently exciting of order "
                                f"{n} (condition number {cond:.3g} of its lag matrix, {levels} distinct levels); "
                                "it needs more changes of level")
    return info


def _r(v: Mapping) -> dict:
    return {k: (float(f"{x:.5g}") if math.isfinite(x) else None) for k, x in v.items()}


def _mean_nrmse(evals: Sequence[Mapping], key: str, names: Sequence[str], weights: Sequence[float]) -> dict:
    out = {}
    for n in names:
        vals = np.array([e[key][n] for e in evals], dtype=float)
        out[n] = float(np.sum(vals * np.asarray(weights)) / np.sum(weights)) if np.all(np.isfinite(vals)) \
            else float("inf")
    return out


def identify_records(ident: Sequence[Record], val: Sequence[Record], inputs: Sequence[Signal],
                     outputs: Sequence[Signal], options: IdentificationOptions | None = None, *,
                     eval_skip_s: float = 1.0, provenance: Mapping | None = None,
                     progress: Callable[[str], None] | None = None) -> IdentifyOutput:
    """Identify on ``ident`` records, evaluate on ``val`` records (see module docstring)."""
    opts = options or IdentificationOptions(coupling="aic", weight_radius=2.0)
    say = progress or (lambda s: None)
    ts = ident[0].sample_time
    for r in list(ident) + list(val):
        if abs(r.sample_time - ts) > 1e-6 * ts:
            raise WorkflowError(f"bag {r.bag}: sample time {r.sample_time:g} s, the first bag's is {ts:g} s; "
                                "resample the recordings to one rate")
    u = np.vstack([r.u for r in ident])
    y = np.vstack([r.y for r in ident])
    in_names = [s.label for s in inputs]
    out_names = [s.label for s in outputs]
    need = opts.skip + 50 * (2 * opts.m_max + 2)
    if len(u) < need:
        raise WorkflowError(f"too little data: {len(u)} identification samples ({len(u) * ts:.3g} s at {ts:g} s) "
                            f"after alignment; at least {need} needed (skip {opts.skip} + 50 per parameter of "
                            f"order {opts.m_max})")
    if sum(len(r) for r in val) <= int(round(eval_skip_s / ts)) + 10:
        raise WorkflowError(f"too little data: {sum(len(r) for r in val)} validation samples; need more than "
                            f"{int(round(eval_skip_s / ts)) + 10} (eval skip {eval_skip_s} s)")
    excitation = check_excitation(u[opts.skip:], y[opts.skip:], in_names, out_names, opts.m_max)
    units = [s.unit for s in outputs]
    prov = {"data": {"identification": [r.bag for r in ident], "validation": [r.bag for r in val]},
            "io": {"inputs": [s.to_dict() for s in inputs], "outputs": [s.to_dict() for s in outputs]},
            **dict(provenance or {})}
    say("identifying the multi-model")
    res = identify_multimodel(u, y, ts, opts, output_names=out_names, output_units=units, input_names=in_names,
                              provenance=prov, progress=say)
    p = len(outputs)
    g_orders = [max(row[j].order for row in res.structures) for j in range(p)]
    coupled = [sorted({c for row in res.structures for c in row[j].coupled}) for j in range(p)]
    say(f"global model, orders {g_orders}")
    glob = identify_global(u, y, ts, [OutputStructure(o, tuple(c)) for o, c in zip(g_orders, coupled)], opts,
                           output_names=out_names, output_units=units, input_names=in_names,
                           provenance={"data": prov["data"], "io": prov["io"]})
    skip = int(round(eval_skip_s / ts))
    say("evaluating on the validation data")
    evs = [nrmse_report(res.model, r.u, r.y, skip) for r in val]
    gevs = [nrmse_report(glob.model, r.u, r.y, skip, free_run_sources=("own",)) for r in val]
    w = [len(r) - skip for r in val]
    nrmse = {kind: {"multimodel": _r(_mean_nrmse(evs, kind, out_names, w)),
                    "global": _r(_mean_nrmse(gevs, kind, out_names, w))}
             for kind in ("one_step", "free_run")}
    report = {
        "sample_time": ts,
        "inputs": [s.to_dict() for s in inputs], "outputs": [s.to_dict() for s in outputs],
        "identification": {"bags": [r.bag for r in ident], "samples": int(len(u)),
                           "duration_s": float(len(u) * ts), "alignment": [r.notes for r in ident]},
        "validation": {"bags": [r.bag for r in val], "samples": int(sum(len(r) for r in val)),
                       "eval_skip_s": eval_skip_s, "alignment": [r.notes for r in val]},
        "excitation": excitation,
        "model": {"n_models": res.model.n_models, "clusters_found": int(res.clustering.n_clusters),
                  "radius": float(res.model.validity.radius), "state_dims": list(res.model.state_dims),
                  "structures": [[s.to_dict() for s in row] for row in res.structures],
                  "spectral_radius": [float(lm.spectral_radius()) for lm in res.model.models],
                  "rejected": res.rejected},
        "global_model": {"orders": g_orders, "coupled": coupled},
        "nrmse": nrmse,
        "nrmse_per_validation_bag": [{"bag": r.bag, "multimodel": {k: _r(e[k]) for k in ("one_step", "free_run")},
                                      "global": {k: _r(g[k]) for k in ("one_step", "free_run")}}
                                     for r, e, g in zip(val, evs, gevs)],
        "options": opts.to_dict(),
    }
    return IdentifyOutput(res.model, glob.model, report, list(ident), list(val), evs, gevs)


def identify_from_bags(bags: Sequence[str | Path], inputs: Sequence[Signal], outputs: Sequence[Signal],
                       options: IdentificationOptions | None = None, *,
                       validation_bags: Sequence[str | Path] = (), validation_fraction: float = 0.3,
                       eval_skip_s: float = 1.0, progress: Callable[[str], None] | None = None) -> IdentifyOutput:
    """Read the bags, split, identify, evaluate (module docstring).

    Raises
    ------
    WorkflowError
        A topic is missing, a field is not numeric, too little data or too little excitation.
    """
    if not bags:
        raise WorkflowError("no bags given")
    say = progress or (lambda s: None)
    try:
        recs = []
        for b in bags:
            say(f"reading {b}")
            recs.append(read_record(b, inputs, outputs))
        vals = [read_record(b, inputs, outputs) for b in validation_bags]
    except RecordError as exc:
        raise WorkflowError(str(exc)) from None
    ident, val, split = split_records(recs, vals, validation_fraction)
    out = identify_records(ident, val, inputs, outputs, options, eval_skip_s=eval_skip_s, progress=progress)
    out.report["split"] = split
    out.model.provenance["split"] = split
    return out


def write_report(report: Mapping, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, default=float))
    return path


def make_plots(out: IdentifyOutput, directory: str | Path) -> list[Path]:
    """Validation figures: measured output against the free-run multi-model and global
    model (first validation record), and the validities along it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    r = out.validation[0]
    ev, gev = out.evaluations[0], out.global_evaluations[0]
    names = out.model.output_names
    p = len(names)
    fig, axes = plt.subplots(p + 1, 1, figsize=(10, 2.4 * (p + 1)), sharex=True)
    for j in range(p):
        ax = axes[j]
        ax.plot(r.t, r.y[:, j], lw=0.6, color="0.4", label="measured")
        ax.plot(r.t, ev["predictions"]["free_run"][:, j], lw=0.8, label="multi-model, free run")
        ax.plot(r.t, gev["predictions"]["free_run"][:, j], lw=0.8, ls="--", label="global model, free run")
        unit = out.model.output_units[j] if out.model.output_units else ""
        ax.set_ylabel(f"{names[j]} [{unit}]" if unit else names[j], fontsize=8)
        if j == 0:
            ax.legend(fontsize=7, loc="upper right")
    V = ev["predictions"]["free_run_V"]
    axes[-1].plot(r.t, V, lw=0.6)
    axes[-1].set_ylabel("validities")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"validation: {Path(r.bag).name} ({out.model.n_models} local models)", fontsize=9)
    fig.tight_layout()
    path = directory / "identification_validation.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
