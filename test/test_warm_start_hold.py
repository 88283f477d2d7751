"""The hold-off after a warm start mid-run (docs/reliability.md, "Hold-off after a
re-initialisation"): ERROR held past ``settle_s`` until the statistic is back at its release
level, at most ``settle_max_s``; a real fault is still reported."""
import numpy as np
import pytest

from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline.status import ERROR

# two of the 1 750 warm starts of the scoring seeds 2100-2109 (bench/design_warm_start.py,
# never used for the choice) whose i_rd transient still exceeds its threshold 0.305-0.308 s
# after the warm start: past settle_s alone
CASES = [(2101, 10_300), (2107, 8_700)]


def _rows(seed, faults=None, n=12_000):
    from dfim_fdi.registration import DfimAdapter

    b = DfimAdapter(seed, "monitoring", faults or {}, None).next_block(n)
    return np.round(b["t"] * 1e9).astype(np.int64), b["u"], b["y"]


def _errors(settle_max_s, t, U, Y, one_by_one):
    app = ObserverApp(ObserverConfig.from_params(dict(preset_parameters("dfim"), settle_max_s=settle_max_s)))
    U, Y = U * app.u_map.scales, Y * app.y_map.scales
    core = app.core
    if one_by_one:
        outs = [core.offer(int(tk), u, y) for tk, u, y in zip(t, U, Y)]
    else:
        outs = core.process_batch(t.tolist(), U, Y)
    return [(o.stamp_ns, j) for o in outs for j, r in enumerate(o.statuses or ()) if r.level == ERROR]


@pytest.mark.parametrize("one_by_one", [True, False], ids=["offer", "batch"])
@pytest.mark.parametrize("seed, k0", CASES)
def test_a_warm_start_transient_longer_than_settle_s_raises_no_error(seed, k0, one_by_one):
    t, U, Y = _rows(seed)
    sel = slice(k0, k0 + 1500)             # a fresh core warm-starts from sample k0
    assert _errors(0.3, t[sel], U[sel], Y[sel], one_by_one), "settle_s alone: the case lost its point"
    assert _errors(0.5, t[sel], U[sel], Y[sel], one_by_one) == []


@pytest.mark.parametrize("one_by_one", [True, False], ids=["offer", "batch"])
def test_a_fault_present_at_the_warm_start_is_reported_by_settle_max_s(one_by_one):
    """A 10 rpm speed-sensor bias already present when the monitor warm-starts keeps the
    statistic above its release level: the hold ends at settle_max_s and the fault is
    reported then (fresh evidence: the statistic above its threshold)."""
    seed, k0 = 2101, 10_300
    t, U, Y = _rows(seed, {"speed": {"type": "step", "amplitude": 10.0, "start": k0 * 1e-3 - 1.0}})
    sel = slice(k0, k0 + 1500)
    errs = [st for st, j in _errors(0.5, t[sel], U[sel], Y[sel], one_by_one) if j == 0]
    assert errs, "the fault was not reported"
    delay = (errs[0] - int(t[k0])) * 1e-9
    assert 0.3 <= delay <= 0.6, delay
