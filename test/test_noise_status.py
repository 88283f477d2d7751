"""/diagnostics says when the opt-in Kalman speed monitor's noise-adaptive threshold acts
(docs/speed_channel.md): WARN "noise above calibration" with the ratio in ``noise_ratio``,
instead of speed-sensor ERRORs, with the sensor noise doubled; nothing of it at the nominal
noise; the same statuses through the live path and the batch path."""
import numpy as np

from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline.status import ERROR, NOISE_MESSAGE, WARN

NOMINAL_NOISE = (0.5, 0.05, 0.1)   # rpm, A, A: the monitoring class (docs/seed000.md)


def _block(n, noise_factor, seed=2141):
    from dfim_fdi.registration import DfimAdapter

    return DfimAdapter(seed, "monitoring", {}, [noise_factor * v for v in NOMINAL_NOISE]).next_block(n)


def _feed(block, live):
    params = dict(preset_parameters("dfim"), monitor_file="dfim_monitor_speed_kf.yaml")
    app = ObserverApp(ObserverConfig.from_params(params))
    ts = np.round(block["t"] * 1e9).astype(np.int64) - int(round(block["t"][0] * 1e9))
    U = np.array([app.mapping(1).convert(u).values for u in block["u"]], float)
    Y = np.array([app.mapping(0).convert(y).values for y in block["y"]], float)
    if not live:
        return app.core.process_batch(ts.tolist(), U, Y)
    return [app.core.offer(int(t), u, y) for t, u, y in zip(ts, U, Y)]


def _statuses(outs):
    return [(o.stamp_ns, o.statuses) for o in outs if o.statuses]


def test_doubled_noise_is_reported_as_noise_not_as_a_speed_fault():
    noisy = _statuses(_feed(_block(5000, 2.0), live=True))
    late = [recs[0] for t, recs in noisy if t >= 1.5e9]
    assert late and all(r.level == WARN and NOISE_MESSAGE in r.message for r in late)
    assert all(float(r.value("noise_ratio")) > 1.4 for r in late)
    assert not any(r.level >= ERROR for _, recs in noisy for r in recs)
    assert all(r.value("noise_ratio") is None for _, recs in noisy for r in recs[1:])   # currents: not adapted
    assert _statuses(_feed(_block(5000, 2.0), live=False)) == noisy


def test_nominal_noise_says_nothing_about_noise():
    st = _statuses(_feed(_block(5000, 1.0), live=False))
    speed = [recs[0] for t, recs in st if t >= 0.5e9]
    assert speed and all(NOISE_MESSAGE not in r.message and float(r.value("noise_ratio")) < 1.4 for r in speed)
    assert not any(r.level >= ERROR for _, recs in st for r in recs)
